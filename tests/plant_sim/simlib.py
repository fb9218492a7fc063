"""Helpers of the pendulum-sim process tests: run the simulator in real time or lockstep, play
the controller's side of the bus, read the counters of its --summary."""
import itertools
import json
import math
import os
import time

import pendulum_testlib as tl
from pendulum import force_cmd_t, plant_truth_t, q8_sample_t

COUNTS = 1 << 24
CART_M_PER_COUNT = 22.75e-6
PEND_CPR = 4096


def sim_binary():
    return tl.binary("pendulum-sim")


def signed_counts(raw, bits=24):
    """A single reading as counts since zero (valid within half the counter range)."""
    raw &= (1 << bits) - 1
    return raw - (1 << bits) if raw >= 1 << (bits - 1) else raw


def cart_m(raw):
    return signed_counts(raw) * CART_M_PER_COUNT


def pend_rad(raw):
    return math.pi + signed_counts(raw) * 2 * math.pi / PEND_CPR


def force_path(force, gain=5.0, vmax=10.0, bits=16, fmax=45.0):
    """The card and amplifier as q8.c models them, for checking the truth's force."""
    lsb = 2 * vmax / (1 << bits)
    hi = (1 << (bits - 1)) - 1
    code = max(-hi - 1, min(hi, round(force / gain / lsb)))
    return max(-fmax, min(fmax, code * lsb * gain))


_summaries = itertools.count()


def summary_args():
    """`--summary PATH` for a new simulator process, a fresh path in the build folder."""
    path = os.path.join(tl.build_dir(), "pendulum-sim-%d-%d.summary.json"
                        % (os.getpid(), next(_summaries)))
    if os.path.exists(path):
        os.unlink(path)
    return ["--summary", path]


def counters(args):
    """The simulator's counters from the --summary it wrote at exit (`args` holds the
    --summary PATH it was started with)."""
    path = args[list(args).index("--summary") + 1]
    with open(path) as fh:
        s = json.load(fh)
    assert s["schema"] == 1 and s["program"] == "pendulum-sim", s
    c = dict(s["pendulum-sim"])
    late = c.pop("lateness_us")
    c.update({"late_mean_us": late["mean"], "late_p99_us": late["p99"],
              "late_max_us": late["max"]})
    return c


def make_cmd(seq, sample_seq, force, enable=1):
    c = force_cmd_t()
    c.mac = bytes(32)  # the unsigned MAC: the generated default encodes 32 bytes short
    c.utime = int(time.time() * 1e6)
    c.seq = seq
    c.sample_seq = sample_seq
    c.force = force
    c.mode = 1
    c.enable = enable
    return c


class Bus:
    """The test's LCM instance with Q8 and truth recorded (and arrival times of Q8)."""

    def __init__(self):
        self.lc = tl.lcm_instance()
        self.q8 = []
        self.q8_arrival = []
        self.truth = []
        self.on_sample = None
        # liblcm drops beyond 30 queued messages per subscription: a Python subscriber that the
        # scheduler holds up for 30 ms would lose samples that the simulator did send.
        for ch, fn in (("PENDULUM_Q8", self._q8), ("PENDULUM_TRUTH", self._truth)):
            self.lc.subscribe(ch, fn).set_queue_capacity(100000)
        self.cmd_seq = 0

    def _q8(self, ch, data):
        self.q8_arrival.append(time.monotonic())
        m = q8_sample_t.decode(data)
        self.q8.append(m)
        if self.on_sample:
            self.on_sample(m)

    def _truth(self, ch, data):
        self.truth.append(plant_truth_t.decode(data))

    def send(self, force, sample_seq=-1, enable=1):
        self.cmd_seq += 1
        self.lc.publish("PENDULUM_FORCE", make_cmd(self.cmd_seq, sample_seq, force, enable).encode())

    def raw(self, channel, data):
        self.lc.publish(channel, data)

    def spin(self, seconds, until=None):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.lc.handle_timeout(10)
            if until is not None and until():
                return True
        return False

    def spin_until_exit(self, proc, seconds):
        """Records until `proc` has exited, then what it sent last: datagrams still queued in
        the socket when the process ended are part of its output."""
        exited = self.spin(seconds, until=lambda: not proc.alive())
        t_end = time.monotonic() + 0.5
        while exited and time.monotonic() < t_end and self.lc.handle_timeout(50) > 0:
            pass
        return exited


def run_lockstep(args, force_fn, duration, timeout=30.0, answer_after=0.0):
    """Runs pendulum-sim in lockstep, answering every new sample with force_fn(sample).

    Returns (bus, proc output, exit status, counters of its summary). Waits answer_after seconds
    before answering.
    """
    bus = Bus()
    answered = set()
    t_answer = [None]

    def on_sample(m):
        if not m.lockstep or m.seq in answered:
            return
        if t_answer[0] is None or time.monotonic() < t_answer[0]:
            return
        answered.add(m.seq)
        bus.send(force_fn(m), sample_seq=m.seq)

    bus.on_sample = on_sample
    cmd = [sim_binary(), "--lockstep", "--duration", duration] + summary_args() + list(args)
    with tl.Proc(cmd) as p:
        t_answer[0] = time.monotonic() + answer_after
        bus.spin_until_exit(p, timeout)
        rc = p.wait(5)
        return bus, p.output(), rc, counters(cmd)


def truth_key(m):
    return (m.seq, m.t, tuple(m.x), m.force, m.force_cmd, m.flags)
