"""The hardware-in-the-loop run: pendulum-sim and pendulumd as separate processes on one LCM bus,
what tools/demo runs and what the process-level tests assert on.

The processes run inside the caller's network namespace (tools/demo and the tests enter one of
their own first), with LCM on loopback. The run records every PENDULUM_* message it sees and
computes the figures a user asks for: swing-up time, balance errors, timing, counters.
"""
import ctypes
import functools
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

import pendulum_bus as bus
from pendulum_bus import LCM_URL, MODES, MODE_NAMES, Bus, Recorder, mode_name, wrap  # noqa: F401

_PR_SET_PDEATHSIG = 1


def _die_with_parent():
    """In the child before exec: SIGTERM when the process that started it goes, however it
    goes (SIGKILL included), so that no tool leaves a process behind."""
    ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def setup_loopback_multicast():
    bus.setup_loopback_multicast()


class Process:
    """A child process started by a run or a test, stopped by its own PID, its output kept in
    `log_dir`/`name`.log."""

    def __init__(self, name, args, log_dir, env, preexec=None):
        """`preexec`: something more for the child to do before exec (after the death signal
        is set), e.g. to enter another network namespace."""
        self.name = name
        self.args = [str(a) for a in args]
        self.log_path = os.path.join(log_dir, name + ".log")
        self.log = open(self.log_path, "ab")
        self.log.write(("$ " + " ".join(self.args) + "\n").encode())
        self.log.flush()

        def child():
            _die_with_parent()
            if preexec:
                preexec()
        self.p = subprocess.Popen(self.args, stdout=self.log, stderr=subprocess.STDOUT, env=env,
                                  preexec_fn=child)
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


def allocations_ok(f):
    """The loop made no heap allocation; -1 (not counted) passes only in a sanitizer build."""
    n = f.get("loop_allocations")
    return n == 0 or (n == -1 and os.environ.get("PENDULUM_SANITIZE") == "ON")


# The daemon's counters, as its summary and PENDULUM_CTRL name them.
# What the daemon's estimator learned of the cart (its summary and PENDULUM_CTRL): N.
DISTURBANCE = ("dist_bias", "dist_friction")
DAEMON_COUNTERS = ("periods", "overruns", "samples_received", "samples_stale", "samples_lost",
                   "msgs_malformed", "swingups", "faults", "loop_allocations", "loop_page_faults")


@functools.lru_cache(maxsize=None)
def judge_defaults(build_dir=None):
    """The simulator's [judge] settings as its table defines them (`pendulum-sim
    --check-config`): the window and the bands the figures are taken with."""
    build_dir = build_dir or os.environ["PENDULUM_BUILD_DIR"]
    out = subprocess.run([os.path.join(build_dir, "bin", "pendulum-sim"), "--check-config"],
                         capture_output=True, text=True, check=True).stdout
    section, judge = None, {}
    for line in out.splitlines():
        line = line.split(";", 1)[0].strip()
        if line.startswith("["):
            section = line.strip("[]")
        elif section == "judge" and "=" in line:
            k, v = (x.strip() for x in line.split("=", 1))
            judge[k] = float(v)
    return judge


# The simulator's summary ("judge") and figures() under the same names: the two must agree.
JUDGED = ("samples_truth", "t_end", "swingup_time", "rms_angle_last", "max_angle_last",
          "rms_cart_last", "rms_force_last", "max_abs_cart", "max_abs_force", "upright_at_end")


def judge_disagreements(f, sim_summary, rel=1e-9):
    """Where the figures of a recording (`f`, figures()) and the simulator's own from its true
    state (its summary's "judge") differ: [(name, recorded, summary)]. The recorder's
    endstop_hits are the judge's endstop_samples (samples against a stop)."""
    j = (sim_summary or {}).get("judge")
    if j is None:
        return [("judge", None, "the simulator's summary has no judge")]
    out = []
    pairs = [(k, k) for k in JUDGED] + [("endstop_hits", "endstop_samples")]
    for fk, jk in pairs:
        a, b = f.get(fk), j.get(jk)
        if a is None or b is None or isinstance(a, bool) or isinstance(b, bool):
            same = a == b
        else:
            # The summary's numbers carry 12 significant digits.
            same = abs(a - b) <= rel * max(abs(a), abs(b)) + 1e-15
        if not same:
            out.append((fk, a, b))
    return out


def figures(rec, summaries=None, last=None, upright=None, build_dir=None):
    """Swing-up time and balance errors over the last `last` seconds from the simulator's true
    state; the daemon's counters, mode and timing from its summary (`summaries["pendulumd"]`)
    once it has exited, else from its latest status.

    The window and the bands are the simulator's [judge] settings: from its summary when it
    wrote one, else its defaults; `last` and `upright` (the up band) override them."""
    judge = ((summaries or {}).get("pendulum-sim") or {}).get("judge") or judge_defaults(build_dir)
    last = judge["last"] if last is None else last
    upright = judge["up_band"] if upright is None else upright
    a = rec.arrays()
    f = {"samples_truth": int(len(a["t"]))}
    if len(a["t"]):
        ang = np.abs(wrap(a["q2"]))
        t = a["t"]
        up = np.nonzero(ang < upright)[0]
        f["t_end"] = float(t[-1])
        f["swingup_time"] = float(t[up[0]] - t[0]) if len(up) else None
        tail = t >= t[-1] - last
        f["rms_angle_last"] = float(np.sqrt(np.mean(wrap(a["q2"][tail]) ** 2)))
        f["max_angle_last"] = float(np.max(ang[tail]))
        f["rms_cart_last"] = float(np.sqrt(np.mean(a["q1"][tail] ** 2)))
        # Where the cart stands on average: an offset a constant force leaves (rms_cart holds
        # it and the motion about it together).
        f["mean_cart_last"] = float(np.mean(a["q1"][tail]))
        # The applied force (truth), rms about zero: the chatter a balancing rod costs.
        f["rms_force_last"] = float(np.sqrt(np.mean(a["force"][tail] ** 2)))
        f["max_abs_cart"] = float(np.max(np.abs(a["q1"])))
        f["max_abs_force"] = float(np.max(np.abs(a["force"])))
        f["endstop_hits"] = int(np.count_nonzero(a["flags"] & 3))
        f["upright_at_end"] = bool(f["max_angle_last"] < judge["end_band"])
    f["reasons"] = sorted({m.reason for m in rec.ctrl if m.reason})
    d = (summaries or {}).get("pendulumd")
    if d:
        f["mode"] = d["mode_name"]
        f["reason"] = d["reason"]
        for k in DAEMON_COUNTERS:
            f[k] = d[k]
        f["latency_us"] = d["latency_us"]
        f["compute_us"] = d["compute_us"]
        for k in DISTURBANCE:
            if k in d:
                f[k] = d[k]
    elif rec.ctrl:
        c = rec.ctrl[-1]
        f["mode"] = c.mode_name
        f["reason"] = c.reason
        for k in DAEMON_COUNTERS:
            f[k] = int(getattr(c, k))
        for k in DISTURBANCE:
            f[k] = float(getattr(c, k))
    return f


def read_summary(path):
    """A program's --summary file, or None when it wrote none (it died before its exit)."""
    try:
        with open(path) as fh:
            return json.load(fh)
    except FileNotFoundError:
        return None


class HilRun:
    """One run of the simulator and the daemon on the bus. Use as a context manager: on the way
    out every process it started is stopped (killed, if it must be), the recorder closed.

    Each program writes its --summary into `log_dir`; `summaries()` reads them once the
    programs have exited, `figures()` combines them with the recorded truth.
    """

    def __init__(self, build_dir, log_dir, lockstep=False, duration=20.0, sim_sets=(),
                 ctl_sets=(), realtime=True, env=None, log_path=None):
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
        # Every subscription made through it, the recorder's and a test's own, goes at exit.
        self.lc = Bus(LCM_URL)
        self.rec = Recorder(self.lc, log_path)
        self.sim = None
        self.daemon = None
        self.n_sim = 0

    @classmethod
    def scenario(cls, build_dir, log_dir, scenario, lockstep=False, duration=None, **kw):
        """A run of one entry of the scenario table (tools/lib/scenarios.py)."""
        return cls(build_dir, log_dir, lockstep=lockstep,
                   duration=scenario.duration if duration is None else duration,
                   sim_sets=scenario.sim_sets + list(kw.pop("sim_sets", ())),
                   ctl_sets=scenario.ctl_sets + list(kw.pop("ctl_sets", ())), **kw)

    def bin(self, name):
        return os.path.join(self.build_dir, "bin", name)

    def summary_path(self, program):
        return os.path.join(self.log_dir, program + ".summary.json")

    def sim_args(self, extra=()):
        args = [self.bin("pendulum-sim"),
                "--set", "sim.mode=" + ("lockstep" if self.lockstep else "realtime"),
                "--set", "sim.duration=%g" % self.duration,
                "--summary", self.summary_path("pendulum-sim")]
        for s in self.sim_sets + list(extra):
            args += ["--set", s]
        return args

    def daemon_args(self, extra=()):
        args = [self.bin("pendulumd"), "--summary", self.summary_path("pendulumd")]
        if self.lockstep:
            args.append("--lockstep")
        if not self.realtime:
            args += ["--set", "loop.realtime=off"]
        for s in self.ctl_sets + list(extra):
            args += ["--set", s]
        return args

    def start_daemon(self, extra=(), env=None, wait=True):
        """Starts pendulumd and waits for its first status (it runs its periods), unless
        `wait` is false. `env`: variables for the daemon alone (e.g. NOTIFY_SOCKET)."""
        e = dict(self.env)
        e.update(env or {})
        n = len(self.rec.ctrl)
        self.daemon = Process("pendulumd", self.daemon_args(extra), self.log_dir, e)
        if wait and not self.rec.wait_until(
                lambda: len(self.rec.ctrl) > n or not self.daemon.alive(), 10.0):
            raise RuntimeError("pendulumd sent no status within 10 s:\n" +
                               self.daemon.output()[-2000:])
        return self.daemon

    def start_sim(self, extra=()):
        """Starts pendulum-sim (again, after a kill: a new plant, powered on at rest)."""
        self.n_sim += 1
        name = "pendulum-sim" if self.n_sim == 1 else "pendulum-sim-%d" % self.n_sim
        self.sim = Process(name, self.sim_args(extra), self.log_dir, self.env)
        return self.sim

    def start(self):
        """The run as a user starts it: the daemon first, waiting for the plant, then the
        simulator."""
        self.start_daemon()
        self.start_sim()
        return self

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
                self.rec.drain(quiet=0.3, limit=20.0)
                return self.sim_time() >= t_sim - 0.0105
        return False

    def wait_until(self, cond, timeout):
        return self.rec.wait_until(cond, timeout)

    def run(self, progress=None, wall_timeout=None):
        """Starts the run and waits for the simulated duration."""
        self.start()
        if wall_timeout is None:
            # Lockstep runs faster than real time; real time takes the duration itself.
            wall_timeout = self.duration + 30.0
        ok = self.wait_sim_time(self.duration, wall_timeout, progress)
        self.rec.pump(0.3)
        return ok

    def stop(self):
        """Stops the daemon, then the simulator (SIGTERM), and records what they sent last.
        @return their exit statuses by name."""
        rc = {}
        if self.daemon:
            rc["pendulumd"] = self.daemon.stop()
        if self.sim:
            rc["pendulum-sim"] = self.sim.stop()
        self.rec.drain()
        return rc

    def summaries(self):
        """The programs' --summary objects by program name (those that wrote one)."""
        out = {}
        for prog in ("pendulumd", "pendulum-sim"):
            s = read_summary(self.summary_path(prog))
            if s:
                out[prog] = s[prog]
        return out

    def figures(self, last=None):
        return figures(self.rec, self.summaries(), last=last, build_dir=self.build_dir)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for p in (self.daemon, self.sim):
            if p and p.alive():
                p.kill()
        self.rec.close()
        self.lc.close()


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
