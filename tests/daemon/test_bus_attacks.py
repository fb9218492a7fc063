"""A bus that lies (real time, the real daemon and simulator in a private network namespace):
first fragments claiming 4 MB and 128 MB, a junk flood on the sample channel, and one forged
sample at a time. Each time the rod stays up, the loop keeps its periods, and what was refused
is counted. The figures are printed (pytest -s) and asserted."""
import json
import math
import os
import subprocess
import sys
import time

import lcm
import numpy as np
import pytest
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import ctrl_status_t, plant_truth_t, q8_sample_t

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

MODE = hil.MODES
# The rates of the two floods; only to reproduce the figures on an older build
# (e.g. PENDULUM_OVERSIZED_RATE=10, PENDULUM_JUNK_RATE=10000), never to pass a test.
OVERSIZED_RATE = float(os.environ.get("PENDULUM_OVERSIZED_RATE", "1000"))
JUNK_RATE = float(os.environ.get("PENDULUM_JUNK_RATE", "20000"))
FLOOD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib", "lcm_flood.py")


class LightRecorder:
    """PENDULUM_TRUTH and PENDULUM_CTRL only (and PENDULUM_Q8 when asked): the test's own
    liblcm must not spend the cores on the flood it measures."""

    def __init__(self, lc, q8=False):
        self.lc = lc
        self.truth, self.ctrl, self.q8 = [], [], []
        self.subs = [lc.subscribe("PENDULUM_TRUTH", self._truth),
                     lc.subscribe("PENDULUM_CTRL", self._ctrl)]
        if q8:
            self.subs.append(lc.subscribe("PENDULUM_Q8", self._q8))
        for s in self.subs:
            s.set_queue_capacity(100000)

    def _truth(self, ch, data):
        self.truth.append((time.monotonic(), plant_truth_t.decode(data)))

    def _ctrl(self, ch, data):
        self.ctrl.append(ctrl_status_t.decode(data))

    def _q8(self, ch, data):
        try:
            self.q8.append(q8_sample_t.decode(data))
        except Exception:
            pass

    def pump(self, seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.lc.handle_timeout(20)

    def wait_until(self, cond, timeout, step=0.05):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if cond():
                return True
            self.pump(step)
        return cond()

    def drain(self, quiet=0.2, limit=5.0):
        self.pump(min(quiet * 2, limit))

    def close(self):
        for s in self.subs:
            self.lc.unsubscribe(s)

    def max_angle(self, t_from, t_to=None):
        a = [abs(hil.wrap(m.x[1])) for t, m in self.truth
             if t >= t_from and (t_to is None or t <= t_to)]
        return float(max(a)) if a else math.nan

    def balanced_for(self, seconds):
        if not self.truth:
            return False
        t_last = self.truth[-1][1].t
        recent = [m for _, m in self.truth[-3000:] if m.t >= t_last - seconds]
        return (len(recent) > 10 and recent[0].t <= t_last - seconds + 0.01 and
                all(abs(hil.wrap(m.x[1])) < 0.1 for m in recent))


def start_balanced(tmp_path, q8=False):
    r = hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0)
    r.rec.close()
    r.rec = LightRecorder(r.lc, q8=q8)
    r.start()
    assert r.rec.wait_until(lambda: r.rec.balanced_for(2.0), 30), r.daemon.output()[-2000:]
    return r


def flood(kind, channels, rate, seconds, claims=None, fast=False):
    """A flood from another process: the Python sender (tests/lib/lcm_flood.py), or with
    `fast` its C twin for junk (pendulum-lcm-flood, sendmmsg), which reaches several times
    the rate."""
    if fast:
        assert kind == "junk" and len(channels) == 1
        args = [tl.binary("pendulum-lcm-flood"), "--channel", channels[0], "--rate", str(rate),
                "--seconds", str(seconds)]
    else:
        args = [sys.executable, FLOOD, "--kind", kind, "--channel", ",".join(channels),
                "--rate", str(rate), "--seconds", str(seconds)]
    if claims:
        args += ["--claim", ",".join(str(c) for c in claims)]
    return subprocess.Popen(args, stdout=subprocess.PIPE, text=True)


def vm_rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def during(r, proc, pid):
    """Pumps the bus while `proc` floods; @return the daemon's largest VmRSS meanwhile, kB."""
    rss = 0
    while proc.poll() is None:
        r.rec.pump(0.1)
        if r.daemon.alive():
            rss = max(rss, vm_rss_kb(pid))
    return rss, json.loads(proc.stdout.read())


def counters(c):
    return {k: int(getattr(c, k)) for k in ("periods", "overruns", "samples_received",
                                           "samples_lost", "msgs_malformed", "swingups")}


def delta(a, b):
    return {k: b[k] - a[k] for k in a}


def test_oversized_fragments_cost_nothing(tmp_path):
    """First fragments of 4 MB and 128 MB messages on PENDULUM_Q8, PENDULUM_FORCE and
    PENDULUM_DRIVE in turn, at 1000 a second for 8 s. Before (liblcm): each is allocated and,
    under mlockall, made resident; at 10 a second 292 overruns, at full rate the rod falls."""
    with start_balanced(tmp_path) as r:
        pid = r.daemon.pid
        rss0 = vm_rss_kb(pid)
        c0 = counters(r.rec.ctrl[-1])
        t0 = time.monotonic()
        rss, sent = during(r, flood("oversized", ["PENDULUM_Q8", "PENDULUM_FORCE",
                                                  "PENDULUM_DRIVE"], OVERSIZED_RATE, 8,
                                    claims=[4 << 20, 128 << 20]), pid)
        r.rec.pump(1.0)
        d = delta(c0, counters(r.rec.ctrl[-1]))
        angle = r.rec.max_angle(t0)
        print(f"\noversized: {sent['sent']} sent at {sent['rate']:.0f}/s; overruns "
              f"{d['overruns']} of {d['periods']} periods; RSS {rss0} -> {rss} kB; "
              f"max |angle| {angle:.4f} rad; malformed +{d['msgs_malformed']}")
        assert r.daemon.alive() and r.sim.alive()
        rc = r.stop()
        s = r.summaries()
    assert rc["pendulumd"] == 0
    daemon, sim = s["pendulumd"], s["pendulum-sim"]
    # The expectation: at most 1 % of the periods overrun.
    assert d["overruns"] <= 0.01 * d["periods"], d
    # Nothing is allocated for a claim: the resident set grows by less than one claim of 4 MB
    # (measured: 0 kB; before, 16.7 MB -> 293 MB and the rod fell).
    assert rss - rss0 < 4096, (rss0, rss)
    # The rod stays up: within 0.05 rad (measured 0.006-0.018 rad; the balance region the
    # supervisor leaves at is 0.3 rad).
    assert angle < 0.05, angle
    print("daemon rx:", daemon["rx_loop"], daemon["rx_status"])
    # Every datagram was seen and refused by size on the socket of the channel's reader.
    per = sent["per_channel"]
    assert daemon["rx_loop"]["oversized"] == per["PENDULUM_Q8"] + per["PENDULUM_FORCE"]
    assert daemon["rx_status"]["oversized"] == per["PENDULUM_DRIVE"]
    assert sim["rx_oversized"] == per["PENDULUM_FORCE"]
    assert hil.allocations_ok(daemon)


def junk_window(r, rate, seconds, fast=False):
    c0 = counters(r.rec.ctrl[-1])
    t0 = time.monotonic()
    _, sent = during(r, flood("junk", ["PENDULUM_Q8"], rate, seconds, fast=fast), r.daemon.pid)
    r.rec.pump(0.3)
    d = delta(c0, counters(r.rec.ctrl[-1]))
    lost = d["samples_lost"] / max(1, d["samples_received"] + d["samples_lost"])
    return {"asked": rate, "reached": sent["rate"], "sent": sent["sent"], "lost": lost,
            "overruns": d["overruns"], "periods": d["periods"],
            "malformed": d["msgs_malformed"], "angle": r.rec.max_angle(t0)}


def test_junk_flood_on_the_sample_channel(tmp_path):
    """Undecodable LCM messages on PENDULUM_Q8 at 20k a second for 10 s: at most 1 % of the
    real samples lost, at most 1 % overruns, the rod up. Before (liblcm's queue of 30, 64
    messages a period): 39 % of the samples lost at 10k a second. Then the rate is raised to
    find where losses begin, up to what this host's C sender reaches flat out (printed; the
    Python one reached about 95k a second)."""
    with start_balanced(tmp_path) as r:
        w = junk_window(r, JUNK_RATE, 10)
        print(f"\njunk at {w['reached']:.0f}/s: {100 * w['lost']:.2f} % samples lost, "
              f"{w['overruns']} overruns of {w['periods']}, max |angle| {w['angle']:.4f} rad")
        # The expectations, as stated there.
        assert w["lost"] <= 0.01, w
        assert w["overruns"] <= 0.01 * w["periods"], w
        assert w["angle"] < 0.05, w
        assert w["malformed"] >= 0.99 * w["sent"], w
        sweep = []
        for rate in (50000, 100000, 200000, 0):
            if not r.rec.balanced_for(0.5):
                break
            sweep.append(junk_window(r, rate, 3, fast=True))
        for s in sweep:
            print(f"junk asked {s['asked'] or 'flat out'}, reached {s['reached']:.0f}/s: "
                  f"{100 * s['lost']:.2f} % lost, {s['overruns']} overruns of {s['periods']}, "
                  f"max |angle| {s['angle']:.4f} rad")
        assert r.daemon.alive()
        rc = r.stop()
        daemon = r.summaries()["pendulumd"]
        sim = r.summaries()["pendulum-sim"]
    print("daemon rx:", daemon["rx_loop"])
    # The simulator reads the same group (every socket on it gets each datagram): near the
    # sender's ceiling it falls behind first (measured at 191k/s flat out: 1950 overruns of its
    # 1 kHz loop, lateness up to 11 ms, the rod fell, while the daemon lost 5.8 % of the samples
    # to its socket's overflow, and none at 185k/s).
    print(f"simulator: {sim['overruns']} overruns, lateness max {sim['lateness_us']['max']:.0f} "
          f"us, rx drains cut {sim['rx_drains_cut']}, kernel drops {sim['rx_kernel_drops']}")
    assert rc["pendulumd"] == 0


FORGERIES = {
    # a sequence number a million ahead, the card time one period on
    "seq_ahead": lambda seq, t: (seq + 1000000, t + 0.001),
    # a replayed early sample: the card's first second
    "replayed_early": lambda seq, t: (500, 0.5),
    # the next sequence number with a card time that is not a number
    "t_card_nan": lambda seq, t: (seq + 2, math.nan),
}


@pytest.mark.parametrize("kind", list(FORGERIES))
def test_one_forged_sample_changes_nothing(tmp_path, kind):
    """One valid q8_sample_t from the card's source, forged, counts all zero (the rod hanging, the cart centred).
    Before: +1,000,000 made every real sample after it 'out of order' (the rod falls); a
    replayed early one was taken for a plant restart (zero force, the rod falls); a NaN card
    time made the loop's time NaN for good."""
    with start_balanced(tmp_path, q8=True) as r:
        r.rec.pump(0.2)
        c0 = counters(r.rec.ctrl[-1])
        last = r.rec.q8[-1]
        seq, t_card = FORGERIES[kind](last.seq, last.t_card)
        m = q8_sample_t()
        m.utime = int(time.time() * 1e6)
        m.seq = seq
        m.t_card = t_card
        # As the card signs it: its source id and power-on (the bus tells anyone), and the
        # all-zero MAC of an unauthenticated bus. Without them it would be dropped as
        # malformed (a short MAC) or as another source, before the plausibility check.
        m.source_id, m.source_start = last.source_id, last.source_start
        m.mac = bytes(32)
        t0 = time.monotonic()
        r.lc.publish("PENDULUM_Q8", m.encode())
        r.rec.pump(2.0)
        c = r.rec.ctrl[-1]
        d = delta(c0, counters(c))
        angle = r.rec.max_angle(t0)
        print(f"\n{kind}: max |angle| {angle:.4f} rad, mode {hil.mode_name(c.mode)}, "
              f"swing-ups +{d['swingups']}, t_ref {c.t_ref:.3f}, samples lost +{d['samples_lost']}")
        assert angle < 0.05, angle
        assert c.mode == MODE["BALANCE"] and d["swingups"] == 0, r.rec.ctrl[-1].reason
        assert math.isfinite(c.t_ref) and math.isfinite(c.t_sample)
        # No real sample lost or taken out of order because of it.
        assert d["samples_lost"] <= 2, d
        rc = r.stop()
        daemon = r.summaries()["pendulumd"]
    assert rc["pendulumd"] == 0
    assert daemon["msgs_malformed"] == 0, daemon["msgs_malformed"]
    assert daemon["samples_implausible"] >= 1


def fragments(channel, payload, seqno, size):
    """LCM's fragmented form ("LC03") of one message, cut into pieces of `size` bytes."""
    import struct
    pieces = [payload[i:i + size] for i in range(0, len(payload), size)]
    out = []
    for no, piece in enumerate(pieces):
        hdr = struct.pack(">IIIIHH", 0x4C433033, seqno, len(payload), no * size, no, len(pieces))
        out.append(hdr + (channel.encode() + b"\0" if no == 0 else b"") + piece)
    return out


def test_fragmented_commands_are_reassembled_within_the_bound(tmp_path):
    """The receive path takes LCM's fragmented form too (no LCM sender fragments messages this
    small, but the format allows it): an operator command in 3 fragments, in order and out of
    order, is obeyed; one whose first fragment claims a byte more than operator_cmd_t can be is
    dropped and counted."""
    import socket
    from pendulum import operator_cmd_t
    host, port = "239.255.76.67", 7667
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)

    def command(c, seqno, order):
        m = operator_cmd_t()
        m.utime = int(time.time() * 1e6)
        m.seq = seqno
        m.command = c
        m.mac = bytes(32)
        data = m.encode()
        frags = fragments("PENDULUM_OPERATOR", data, seqno, -(-len(data) // 3))
        assert len(frags) == 3
        for i in order:
            s.sendto(frags[i], (host, port))

    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.rec.close()
        r.rec = LightRecorder(r.lc)
        r.start_daemon()
        mode = lambda: r.rec.ctrl[-1].mode if r.rec.ctrl else None  # noqa: E731
        command(operator_cmd_t.CMD_STOP, 1, [0, 1, 2])
        assert r.rec.wait_until(lambda: mode() == MODE["STOPPED"], 3), hil.mode_name(mode())
        command(operator_cmd_t.CMD_START, 2, [2, 0, 1])
        assert r.rec.wait_until(lambda: mode() == MODE["WAITING"], 3), hil.mode_name(mode())
        # A claim one byte too long: refused at its first fragment, before any copy.
        import struct
        m = operator_cmd_t()
        m.command = operator_cmd_t.CMD_STOP
        m.mac = bytes(32)
        body = m.encode() + b"\0"
        s.sendto(struct.pack(">IIIIHH", 0x4C433033, 3, len(body), 0, 0, 1) +
                 b"PENDULUM_OPERATOR\0" + body, (host, port))
        r.rec.pump(0.5)
        assert mode() == MODE["WAITING"]
        rc = r.stop()
        d = r.summaries()["pendulumd"]
    assert rc["pendulumd"] == 0
    print("\nstatus rx:", d["rx_status"])
    assert d["rx_status"]["oversized"] == 1 and d["rx_status"]["fragments_bad"] == 0
    assert d["rx_status"]["delivered"] == 2
