"""The one LCM bus module of the tools and the tests: the URL, the private network namespace with
multicast on loopback, the mode names of the generated types, and a recorder of every message
with `wait_until` (and, for the demo, an LCM log written from what it records).

No traffic ever leaves loopback: a tool or test enters a network namespace of its own first
(`enter_private_netns`, or `unshare --net` around the process) and sets up `lo` there.
"""
import ctypes
import os
import select
import subprocess
import time

import lcm
import numpy as np
from pendulum import ctrl_status_t, drive_status_t, force_cmd_t, plant_truth_t, q8_sample_t

# ttl=0: loopback only. The receive buffer is asked for (liblcm leaves the kernel's default,
# about 200 kB, otherwise): a lockstep run sends bursts faster than Python takes them.
LCM_URL = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=8388608"

# The controller's modes as the generated type defines them: value -> name and name -> value.
MODES = {name[len("MODE_"):]: getattr(ctrl_status_t, name)
         for name in dir(ctrl_status_t) if name.startswith("MODE_")}
MODE_NAMES = {v: k for k, v in MODES.items()}


def mode_name(mode):
    return MODE_NAMES.get(mode, str(mode))


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def setup_loopback_multicast():
    """lo up with multicast and 239.0.0.0/8 routed to it, from 127.0.0.1 (without a source,
    datagrams leave as 0.0.0.0 and a unit with IPAddressAllow=localhost drops them)."""
    for cmd in (["ip", "link", "set", "lo", "up"],
                ["ip", "link", "set", "lo", "multicast", "on"],
                ["ip", "route", "replace", "239.0.0.0/8", "dev", "lo", "src", "127.0.0.1"]):
        subprocess.run(cmd, check=True)


_in_private_netns = False
_CLONE_NEWNET = 0x40000000


def enter_private_netns():
    """Moves this process (and every process it starts after) into a network namespace of its
    own, which goes away with it, and sets up loopback multicast there.

    unshare(2) in place rather than a re-exec under `unshare --net`: pytest has redirected the
    output descriptors by the time a test runs, and a re-executed pytest would report into them
    unseen.
    """
    global _in_private_netns
    if _in_private_netns:
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.unshare(_CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise RuntimeError("unshare(CLONE_NEWNET) failed: " + os.strerror(err))
    setup_loopback_multicast()
    _in_private_netns = True


class Bus:
    """An LCM instance that owns its subscriptions and gives them back at close().

    The Python binding keeps every handler inside the LCM object, whose references the garbage
    collector cannot see: a handler that refers to its owner (a bound method, a lambda over
    self) keeps the instance alive for ever, and with it liblcm's receive thread, which reads
    every datagram of the bus. In a guest kernel, where each system call is slow, a few such
    leftovers of earlier tests starved the programs of a later one. close() unsubscribes every
    handler and drops the instance, so that liblcm destroys it (and joins its thread) at once.
    """

    def __init__(self, url=LCM_URL):
        self.lc = lcm.LCM(url) if url else lcm.LCM()
        self.subs = []

    def subscribe(self, channel, handler):
        sub = self.lc.subscribe(channel, handler)
        self.subs.append(sub)
        return sub

    def unsubscribe(self, sub):
        if sub in self.subs:
            self.subs.remove(sub)
            self.lc.unsubscribe(sub)

    def publish(self, channel, data):
        self.lc.publish(channel, data)

    def handle(self):
        return self.lc.handle()

    def handle_timeout(self, ms):
        return self.lc.handle_timeout(ms)

    def fileno(self):
        return self.lc.fileno()

    def close(self):
        if self.lc is None:
            return
        for sub in self.subs:
            self.lc.unsubscribe(sub)
        self.subs = []
        self.lc = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def lcm_sockets(port=7667):
    """Inodes of this process's UDP sockets bound to LCM's port (in its network namespace):
    each open LCM receiver holds one."""
    with open("/proc/net/udp") as f:
        bound = {line.split()[9] for line in f.read().splitlines()[1:]
                 if line.split()[1].endswith(":%04X" % port)}
    mine = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink("/proc/self/fd/" + fd)
        except OSError:
            continue
        if link.startswith("socket:[") and link[8:-1] in bound:
            mine.add(link[8:-1])
    return mine


# The channels the recorder decodes, and into which list.
_TYPES = {"PENDULUM_TRUTH": plant_truth_t, "PENDULUM_CTRL": ctrl_status_t,
          "PENDULUM_FORCE": force_cmd_t, "PENDULUM_Q8": q8_sample_t,
          "PENDULUM_DRIVE": drive_status_t}


class Recorder:
    """Every message on the bus, decoded, with its arrival time (CLOCK_MONOTONIC).

    One subscription to every channel; `counts[channel]` counts what arrived, `bad[channel]`
    what did not decode. With `log_path`, every message is also written to an LCM log there
    (what lcm-logger would record, but from the subscription that keeps everything: liblcm's
    default of 30 queued messages per subscription, which lcm-logger keeps, drops bursts).
    """

    def __init__(self, lc, log_path=None):
        self.lc = lc
        self.truth = []
        self.ctrl = []
        self.force = []       # (arrival, msg)
        self.q8 = []          # (arrival, seq, t_card)
        self.drive = []
        self.counts = {}
        self.bad = {}
        self.log = lcm.EventLog(log_path, "w", overwrite=True) if log_path else None
        self.sub = lc.subscribe(".*", self._on)
        # A lockstep run outpaces Python for moments: a figure must not be made of a thinned
        # record.
        self.sub.set_queue_capacity(1000000)

    def _on(self, ch, data):
        self.counts[ch] = self.counts.get(ch, 0) + 1
        if self.log:
            self.log.write_event(int(time.time() * 1e6), ch, data)
        typ = _TYPES.get(ch)
        if typ is None:
            return
        try:
            m = typ.decode(data)
        except Exception:  # truncated or foreign: struct.error or ValueError
            self.bad[ch] = self.bad.get(ch, 0) + 1
            return
        if ch == "PENDULUM_TRUTH":
            self.truth.append(m)
        elif ch == "PENDULUM_CTRL":
            self.ctrl.append(m)
        elif ch == "PENDULUM_FORCE":
            self.force.append((time.monotonic(), m))
        elif ch == "PENDULUM_Q8":
            self.q8.append((time.monotonic(), m.seq, m.t_card))
        else:
            self.drive.append(m)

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

    def drain(self, quiet=0.2, limit=5.0):
        """Handles messages until none has come for `quiet` seconds (at most `limit`): what was
        sent before a process exited is still in the socket."""
        fd = self.lc.fileno()
        t_end = time.monotonic() + limit
        while time.monotonic() < t_end:
            r, _, _ = select.select([fd], [], [], quiet)
            if not r:
                return
            self.lc.handle()

    def wait_until(self, cond, timeout, step=0.05):
        """Pumps messages until `cond()` is true (True) or `timeout` seconds pass (False)."""
        t_end = time.monotonic() + timeout
        while True:
            if cond():
                return True
            if time.monotonic() >= t_end:
                return False
            self.pump(step)

    def mode(self):
        """The daemon's mode as its latest status says, or None before the first."""
        return self.ctrl[-1].mode if self.ctrl else None

    def mode_history(self):
        """The daemon's mode changes as its status messages saw them: what to read when a count
        is not what a test expected."""
        out, last = [], None
        for c in self.ctrl:
            key = (c.mode, c.swingups)
            if key != last:
                out.append(f"{mode_name(c.mode)} swingups={c.swingups} {c.reason!r}")
                last = key
        return "\n".join(out)

    def close(self):
        if self.sub is not None:
            self.lc.unsubscribe(self.sub)
            self.sub = None
        if self.log:
            self.log.close()
            self.log = None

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
