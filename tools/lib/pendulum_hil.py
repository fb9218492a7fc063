"""The hardware-in-the-loop run: pendulum-sim and pendulumd as separate processes on one LCM bus,
what tools/demo runs and what the process-level tests assert on.

The processes run inside the caller's network namespace (tools/demo and the tests enter one of
their own first), with LCM on loopback. The run records every PENDULUM_* message it sees and
computes the figures a user asks for: swing-up time, balance errors, timing, counters.
"""
import math
import os
import select
import signal
import subprocess
import sys
import time

import lcm
import numpy as np
from pendulum import ctrl_status_t, force_cmd_t, plant_truth_t, q8_sample_t

LCM_URL = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608"

MODE_NAMES = ["WAITING", "SWINGUP", "BALANCE", "SAFE", "FAULT", "STOPPED"]


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def setup_loopback_multicast():
    """lo up with multicast and 239.0.0.0/8 routed to it from 127.0.0.1 (in a namespace of the
    caller's own)."""
    for cmd in (["ip", "link", "set", "lo", "up"],
                ["ip", "link", "set", "lo", "multicast", "on"]):
        subprocess.run(cmd, check=True)
    # src: else LCM's datagrams leave from 0.0.0.0, which a unit's IPAddressAllow=localhost drops.
    subprocess.run(["ip", "route", "replace", "239.0.0.0/8", "dev", "lo", "src", "127.0.0.1"],
                   check=True)


class Process:
    """A child process started by a run or a test, stopped by its own PID, its output kept in
    `log_dir`/`name`.log."""

    def __init__(self, name, args, log_dir, env):
        self.name = name
        self.args = [str(a) for a in args]
        self.log_path = os.path.join(log_dir, name + ".log")
        self.log = open(self.log_path, "ab")
        self.log.write(("$ " + " ".join(self.args) + "\n").encode())
        self.log.flush()
        self.p = subprocess.Popen(self.args, stdout=self.log, stderr=subprocess.STDOUT, env=env)
        self.returncode = None

    @property
    def pid(self):
        return self.p.pid

    def alive(self):
        return self.p.poll() is None

    def signal(self, sig):
        if self.alive():
            self.p.send_signal(sig)

    def wait(self, timeout):
        self.returncode = self.p.wait(timeout=timeout)
        return self.returncode

    def stop(self, timeout=5.0):
        """SIGTERM, then SIGKILL after `timeout`; returns the exit status."""
        if self.alive():
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.returncode = self.p.returncode
        if not self.log.closed:
            self.log.close()
        return self.returncode

    def kill(self):
        if self.alive():
            self.p.kill()
            self.p.wait()
        self.returncode = self.p.returncode

    def output(self):
        if not self.log.closed:
            self.log.flush()
        with open(self.log_path, "rb") as f:
            return f.read().decode(errors="replace")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class Recorder:
    """Every message of the run, decoded, with its arrival time (CLOCK_MONOTONIC)."""

    def __init__(self, lc):
        self.lc = lc
        self.truth = []
        self.ctrl = []
        self.force = []       # (arrival, msg)
        self.q8 = []          # (arrival, seq, t_card)
        self.bad = 0          # messages that did not decode
        self.subs = [
            lc.subscribe("PENDULUM_TRUTH", self._on_truth),
            lc.subscribe("PENDULUM_CTRL", self._on_ctrl),
            lc.subscribe("PENDULUM_FORCE", self._on_force),
            lc.subscribe("PENDULUM_Q8", self._on_q8),
        ]
        # liblcm keeps 30 messages per subscription by default and drops the rest: a lockstep
        # run outpaces Python for moments, and a figure must not be made of a thinned record.
        for s in self.subs:
            s.set_queue_capacity(200000)

    def _on_truth(self, ch, data):
        try:
            self.truth.append(plant_truth_t.decode(data))
        except Exception:  # truncated or foreign: struct.error or ValueError
            self.bad += 1

    def _on_ctrl(self, ch, data):
        try:
            self.ctrl.append(ctrl_status_t.decode(data))
        except Exception:  # truncated or foreign: struct.error or ValueError
            self.bad += 1

    def _on_force(self, ch, data):
        try:
            self.force.append((time.monotonic(), force_cmd_t.decode(data)))
        except Exception:  # truncated or foreign: struct.error or ValueError
            self.bad += 1

    def _on_q8(self, ch, data):
        try:
            m = q8_sample_t.decode(data)
            self.q8.append((time.monotonic(), m.seq, m.t_card))
        except Exception:  # truncated or foreign: struct.error or ValueError
            self.bad += 1

    def pump(self, seconds):
        """Handles messages for `seconds` of wall time."""
        fd = self.lc.fileno()
        t_end = time.monotonic() + seconds
        while True:
            left = t_end - time.monotonic()
            if left <= 0:
                return
            r, _, _ = select.select([fd], [], [], min(left, 0.05))
            if r:
                self.lc.handle()

    def close(self):
        for s in self.subs:
            self.lc.unsubscribe(s)

    # Arrays of the truth, for figures and plots.
    def arrays(self):
        if not self.truth:
            return {k: np.zeros(0) for k in ("t", "q1", "q2", "q1dot", "q2dot", "force", "flags")}
        t = np.array([m.t for m in self.truth])
        x = np.array([m.x for m in self.truth])
        order = np.argsort(t, kind="stable")
        return {"t": t[order], "q1": x[order, 0], "q2": x[order, 1], "q1dot": x[order, 2],
                "q2dot": x[order, 3], "force": np.array([m.force for m in self.truth])[order],
                "flags": np.array([m.flags for m in self.truth])[order]}


def allocations_ok(f):
    """The loop made no heap allocation; -1 (not counted) passes only in a sanitizer build."""
    n = f.get("loop_allocations")
    return n == 0 or (n == -1 and os.environ.get("PENDULUM_SANITIZE") == "ON")


def figures(rec, last=5.0, upright=0.1):
    """Swing-up time, balance errors over the last `last` seconds, limits, counters, timing."""
    a = rec.arrays()
    f = {"samples_truth": int(len(a["t"]))}
    if len(a["t"]) == 0:
        return f
    ang = np.abs(wrap(a["q2"]))
    t = a["t"]
    up = np.nonzero(ang < upright)[0]
    f["t_end"] = float(t[-1])
    f["swingup_time"] = float(t[up[0]] - t[0]) if len(up) else None
    tail = t >= t[-1] - last
    f["rms_angle_last"] = float(np.sqrt(np.mean(wrap(a["q2"][tail]) ** 2)))
    f["max_angle_last"] = float(np.max(ang[tail]))
    f["rms_cart_last"] = float(np.sqrt(np.mean(a["q1"][tail] ** 2)))
    f["max_abs_cart"] = float(np.max(np.abs(a["q1"])))
    f["max_abs_force"] = float(np.max(np.abs(a["force"])))
    f["endstop_hits"] = int(np.count_nonzero(a["flags"] & 3))
    f["upright_at_end"] = bool(f["max_angle_last"] < 0.2)
    if rec.ctrl:
        c = rec.ctrl[-1]
        f["mode"] = c.mode_name
        f["reason"] = c.reason
        for k in ("periods", "overruns", "samples_received", "samples_stale", "samples_lost",
                  "msgs_malformed", "swingups", "faults", "loop_allocations",
                  "loop_page_faults"):
            f[k] = int(getattr(c, k))
        f["reasons"] = sorted({m.reason for m in rec.ctrl if m.reason})
        lat = [m.latency_p99_us for m in rec.ctrl if m.periods > 0]
        if lat:
            f["latency_p99_us_median_window"] = float(np.median(lat))
            f["latency_max_us"] = float(max(m.latency_max_us for m in rec.ctrl))
            f["compute_p99_us_median_window"] = float(
                np.median([m.compute_p99_us for m in rec.ctrl if m.periods > 0]))
            f["compute_max_us"] = float(max(m.compute_max_us for m in rec.ctrl))
    return f


class HilRun:
    """One run of the simulator and the daemon. Use as a context manager."""

    def __init__(self, build_dir, log_dir, lockstep=False, duration=20.0, sim_sets=(),
                 ctl_sets=(), realtime=True, env=None):
        self.build_dir = build_dir
        self.log_dir = log_dir
        os.makedirs(log_dir, exist_ok=True)
        self.lockstep = lockstep
        self.duration = duration
        self.sim_sets = list(sim_sets)
        self.ctl_sets = list(ctl_sets)
        self.realtime = realtime
        self.env = dict(os.environ)
        self.env["LCM_DEFAULT_URL"] = LCM_URL
        if env:
            self.env.update(env)
        self.lc = lcm.LCM(LCM_URL)
        self.rec = Recorder(self.lc)
        self.sim = None
        self.daemon = None

    def bin(self, name):
        return os.path.join(self.build_dir, "bin", name)

    def sim_args(self, extra=()):
        args = [self.bin("pendulum-sim"),
                "--set", "sim.mode=" + ("lockstep" if self.lockstep else "realtime"),
                "--set", "sim.duration=%g" % self.duration]
        for s in self.sim_sets + list(extra):
            args += ["--set", s]
        return args

    def daemon_args(self, extra=()):
        args = [self.bin("pendulumd")]
        if self.lockstep:
            args.append("--lockstep")
        if not self.realtime:
            args += ["--set", "loop.realtime=off"]
        for s in self.ctl_sets + list(extra):
            args += ["--set", s]
        return args

    def start_daemon(self, extra=(), env=None):
        """`env`: variables for the daemon alone (e.g. NOTIFY_SOCKET)."""
        e = dict(self.env)
        e.update(env or {})
        self.daemon = Process("pendulumd", self.daemon_args(extra), self.log_dir, e)
        return self.daemon

    def start_sim(self, extra=()):
        self.sim = Process("pendulum-sim", self.sim_args(extra), self.log_dir, self.env)
        return self.sim

    def sim_time(self):
        return self.rec.truth[-1].t if self.rec.truth else 0.0

    def wait_sim_time(self, t_sim, wall_timeout, progress=None):
        """Pumps messages until the simulation reaches t_sim (or the simulator exits)."""
        t_end = time.monotonic() + wall_timeout
        last_report = 0.0
        while time.monotonic() < t_end:
            self.rec.pump(0.05)
            if progress and time.monotonic() - last_report > 1.0:
                last_report = time.monotonic()
                progress(self)
            # The last truth of a run may stop a sample short of the duration.
            if self.sim_time() >= t_sim - 0.0105:
                return True
            if self.sim and not self.sim.alive():
                self.rec.pump(0.2)
                return self.sim_time() >= t_sim - 0.0105
        return False

    def run(self, progress=None, wall_timeout=None):
        """Starts the daemon, then the simulator, and waits for the simulated duration."""
        self.start_daemon()
        time.sleep(0.3)
        self.start_sim()
        if wall_timeout is None:
            # Lockstep runs faster than real time; real time takes the duration itself.
            wall_timeout = self.duration + 30.0
        ok = self.wait_sim_time(self.duration, wall_timeout, progress)
        self.rec.pump(0.3)
        return ok

    def stop(self):
        rc = {}
        if self.daemon:
            rc["pendulumd"] = self.daemon.stop()
        if self.sim:
            rc["pendulum-sim"] = self.sim.stop()
        self.rec.pump(0.2)
        return rc

    def figures(self, last=5.0):
        return figures(self.rec, last=last)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for p in (self.daemon, self.sim):
            if p and p.alive():
                p.kill()
        self.rec.close()


def progress_line(run):
    """One line for a person watching: time, mode, angle, cart, force."""
    t = run.sim_time()
    c = run.rec.ctrl[-1] if run.rec.ctrl else None
    tr = run.rec.truth[-1] if run.rec.truth else None
    mode = c.mode_name if c else "-"
    if tr:
        sys.stderr.write("  t %5.1f s  %-8s  angle %+6.2f rad  cart %+6.3f m  force %+6.1f N\n"
                         % (t, mode, float(wrap(tr.x[1])), tr.x[0], tr.force))
    else:
        sys.stderr.write("  waiting for the simulator...\n")
    sys.stderr.flush()
