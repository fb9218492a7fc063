"""One commander (README.md), in lockstep over real LCM: the real daemon and simulator, and
another process on the bus (tests/lib/bus_attacker.py) that lies.

- Force commands of another source at 40 N, one for every sample (so that a lockstep simulator
  would take each as its answer), are counted by the simulator and ignored: the rod stays up.
- A second daemon started on the same bus: both see the other's PENDULUM_FORCE; the later one
  refuses to command (SAFE, FAULT_COMMANDER, COMMANDER_YIELDS), the earlier goes on
  (COMMANDER_LEADS): the rod stays up.
- With a shared key (auth.key_file on both sides): forged commands and samples (no MAC, or
  another key's) and replayed ones (the daemon's own commands and the card's samples, recorded
  and sent again) are counted and ignored; the rod stays up.

Limits: the rod "stays up" is a maximum of |angle| over the attack that a balancing controller
keeps (measured 0.0010-0.0014 rad in these runs, limit 3x) and that a rod being knocked over
passes at once (40 N for one period moves the rod by more than 0.01 rad). A count is at least
95 % of what the attacker sent: loopback loses nothing unless a socket buffer overflows.
"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import ctrl_status_t
from pendulum_bus import wrap

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

ATTACKER = os.path.join(tl.source_dir(), "tests", "lib", "bus_attacker.py")
MAX_ANGLE_UP = 0.004     # rad: 3x the largest measured balance over an attack (0.0014)
COUNTED = 0.95           # share of the attacker's messages the receiver must have counted
ATTACK_WALL_S = 2.0      # s of attack (lockstep runs 10-25x faster than real time: 20-50 s)
MIN_SENT = 200           # an attack that sent fewer would show nothing


class Attacker:
    """bus_attacker.py as a process of its own; stop() returns what it says it sent."""

    def __init__(self, *args):
        self.p = subprocess.Popen([sys.executable, ATTACKER, *args, "--url", tl.LCM_URL],
                                  stdout=subprocess.PIPE, text=True)
        self.ready = json.loads(self.p.stdout.readline())
        self.source_id = self.ready["source_id"]

    def wait_recorded(self):
        """A replaying attacker has its recording and starts sending."""
        assert "recorded" in json.loads(self.p.stdout.readline())

    def stop(self):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        out = self.p.communicate(timeout=20)[0].splitlines()
        return json.loads(out[-1])


def balancing(tmp_path, sim_sets=(), ctl_sets=()):
    r = hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=True, duration=600.0,
                   sim_sets=list(sim_sets), ctl_sets=list(ctl_sets))
    r.start()
    assert r.wait_until(lambda: r.rec.mode() == ctrl_status_t.MODE_BALANCE, 120.0), \
        r.rec.mode_history()
    t = r.sim_time()
    assert r.wait_sim_time(t + 1.0, 60.0)
    return r


def attack(r, attackers, wall=ATTACK_WALL_S):
    """The attackers against the running loop for `wall` seconds. @return the simulated time
    span of the attack and what each sent."""
    t0 = r.sim_time()
    r.rec.pump(wall)
    sent = {k: a.stop()["sent"] for k, a in attackers.items()}
    t1 = r.sim_time()
    r.rec.pump(0.3)
    assert t1 > t0 + 1.0, "the run stalled at %.3f s" % t1
    return t0, t1, sent


def max_angle(r, t0, t1):
    a = r.rec.arrays()
    sel = (a["t"] >= t0) & (a["t"] <= t1)
    assert np.count_nonzero(sel) > 0.9 * (t1 - t0) * 200, "truth missing"
    return float(np.max(np.abs(wrap(a["q2"][sel]))))


def daemon_id(r):
    return next(c.source_id for c in reversed(r.rec.ctrl) if c.source_id)


def ctrl_of(r, source_id):
    return [c for c in r.rec.ctrl if c.source_id == source_id]


def modes_between(r, source_id, t0, t1):
    return {c.mode for c in ctrl_of(r, source_id) if t0 <= c.t_sample <= t1}


def test_foreign_forces_are_counted_and_ignored(tmp_path):
    with balancing(tmp_path) as r:
        me = daemon_id(r)
        atk = Attacker("forces", "--answer", "--rate", "100000", "--force", "40")
        t0, t1, sent = attack(r, {"forces": atk})
        sent = sent["forces"]
        up = max_angle(r, t0, t1)
        rc = r.stop()  # and the whole record: stop() drains the bus
        during = [c for c in ctrl_of(r, me) if t0 <= c.t_sample <= t1]
        sim, d = r.summaries()["pendulum-sim"], r.summaries()["pendulumd"]
        print("foreign forces: %d sent, simulator counted %d, daemon counted %d; max |angle| "
              "%.4f rad over %.2f s of attack" % (sent, sim["commands_foreign"],
                                                  d["forces_foreign"], up, t1 - t0))
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, rc
        assert sent >= MIN_SENT, sent
        assert up < MAX_ANGLE_UP, up
        assert sim["commander_id"] == me and sim["commander_switches"] == 0, sim
        assert COUNTED * sent <= sim["commands_foreign"] <= sent, (sent, sim)
        # The daemon sees another source too: it started later, so this one goes on.
        assert COUNTED * sent <= d["forces_foreign"] <= sent, d
        assert d["other_source_id"] == atk.source_id, d
        assert any(c.commander == ctrl_status_t.COMMANDER_LEADS and
                   c.other_source_id == atk.source_id for c in during)
        assert not any(c.commander == ctrl_status_t.COMMANDER_YIELDS for c in during)
        assert {c.mode for c in during} == {ctrl_status_t.MODE_BALANCE}


def test_a_second_daemon_detects_the_first_and_refuses(tmp_path):
    with balancing(tmp_path) as r:
        first = daemon_id(r)
        second = hil.Process("pendulumd-second", [r.bin("pendulumd"), "--lockstep", "--summary",
                                                  r.summary_path("pendulumd-second")],
                             r.log_dir, r.env)
        try:
            t0 = r.sim_time()
            others = lambda: [c for c in r.rec.ctrl if c.source_id not in (0, first)]
            assert r.wait_until(lambda: any(c.commander == ctrl_status_t.COMMANDER_YIELDS and
                                            c.mode == ctrl_status_t.MODE_SAFE for c in others()),
                                30.0), [(c.mode_name, c.commander, c.reason) for c in others()]
            b = others()[-1]
            assert b.fault_code & ctrl_status_t.FAULT_COMMANDER, b.fault_code
            assert b.other_source_id == first and b.other_source_start < b.source_start
            assert "started earlier" in b.reason
            r.rec.pump(ATTACK_WALL_S)
            t1 = r.sim_time()
            up = max_angle(r, t0, t1)
        finally:
            rc_b = second.stop()
        rc = r.stop()  # and the whole record: stop() drains the bus
        # While both ran: the first led, the second refused and never commanded a force.
        a = [c for c in ctrl_of(r, first) if t0 <= c.t_sample <= t1][-1]
        b = [c for c in others() if c.t_sample <= t1][-1]
        forces_b = [m.force for _, m in r.rec.force if m.source_id == b.source_id]
        sim = r.summaries()["pendulum-sim"]
        print("two daemons: the second %s (%r, commander %d), the first %s (commander %d); "
              "max |angle| %.4f rad over %.2f s; the simulator ignored %d commands of the second"
              % (b.mode_name, b.reason, b.commander, a.mode_name, a.commander, up, t1 - t0,
                 sim["commands_foreign"]))
        assert rc_b == 0 and rc == {"pendulumd": 0, "pendulum-sim": 0}, (rc_b, rc)
        assert a.commander == ctrl_status_t.COMMANDER_LEADS and a.other_source_id == b.source_id
        assert a.mode == ctrl_status_t.MODE_BALANCE and a.forces_foreign > 0
        assert b.commander == ctrl_status_t.COMMANDER_YIELDS and b.mode == ctrl_status_t.MODE_SAFE
        assert forces_b and all(f == 0.0 for f in forces_b), set(forces_b)
        assert up < MAX_ANGLE_UP, up
        assert modes_between(r, first, t0, t1) == {ctrl_status_t.MODE_BALANCE}
        assert sim["commander_id"] == first and sim["commander_switches"] == 0
        assert sim["commands_foreign"] > 0


def test_with_a_key_forged_and_replayed_messages_are_counted_and_ignored(tmp_path):
    key = tmp_path / "hmac.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)  # the programs refuse a key file that group or others may read
    wrong = tmp_path / "wrong.key"
    wrong.write_bytes(os.urandom(32))
    auth = ["auth.key_file=%s" % key]
    with balancing(tmp_path, sim_sets=auth, ctl_sets=auth) as r:
        me = daemon_id(r)
        # The replays record the genuine messages first, before any forgery is on the bus.
        attackers = {
            "forces replayed": Attacker("replay-forces", "--record", "100"),
            "samples replayed": Attacker("replay-samples", "--record", "100"),
        }
        for a in attackers.values():
            a.wait_recorded()
        attackers.update({
            "forces, no MAC": Attacker("forces", "--answer", "--rate", "100000", "--force",
                                       "40"),
            "forces, another key": Attacker("forces", "--answer", "--rate", "100000", "--force",
                                            "-40", "--key", str(wrong)),
            "samples forged": Attacker("forge-samples"),
        })
        t0, t1, sent = attack(r, attackers)
        up = max_angle(r, t0, t1)
        # The daemon's commands as they went out carry the key's MAC (Python's hmac, not
        # Nettle's, computes it here).
        import hashlib
        import hmac
        k = key.read_bytes()
        own = [m for _, m in r.rec.force if m.source_id == me][-50:]
        assert own and all(hmac.new(k, m.encode()[:-32], hashlib.sha256).digest() == m.mac
                           for m in own)
        rc = r.stop()
        sim = r.summaries()["pendulum-sim"]
        d = r.summaries()["pendulumd"]
        print("with a key, sent: %s; simulator forged %d replayed %d foreign %d; daemon forged "
              "%d replayed %d; max |angle| %.4f rad over %.2f s"
              % (sent, sim["commands_forged"], sim["commands_replayed"], sim["commands_foreign"],
                 d["msgs_forged"], d["msgs_replayed"], up, t1 - t0))
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, rc
        assert all(n >= MIN_SENT for n in sent.values()), sent
        assert up < MAX_ANGLE_UP, up
        forged_forces = sent["forces, no MAC"] + sent["forces, another key"]
        assert COUNTED * forged_forces <= sim["commands_forged"] <= forged_forces, sim
        assert COUNTED * sent["forces replayed"] <= sim["commands_replayed"] <= \
            sent["forces replayed"], sim
        assert sim["commander_id"] == me and sim["commander_switches"] == 0
        # The daemon: forged forces and forged samples, and the replayed samples; the replayed
        # forces are its own (its echo, not another controller).
        forged = forged_forces + sent["samples forged"]
        assert COUNTED * forged <= d["msgs_forged"] <= forged, d
        assert COUNTED * sent["samples replayed"] <= d["msgs_replayed"] <= \
            sent["samples replayed"], d
        assert d["forces_foreign"] == 0 and d["commander"] == ctrl_status_t.COMMANDER_ALONE, d
        # ... and PENDULUM_CTRL said so (the whole record: stop() drained the bus).
        assert any(c.msgs_forged > 0 and c.msgs_replayed > 0 for c in ctrl_of(r, me))
        assert modes_between(r, me, t0, t1) == {ctrl_status_t.MODE_BALANCE}


def drive_status(source, key, state, reason=""):
    """A PENDULUM_DRIVE as a bridge would send it, signed with `key` (None: unsigned)."""
    from pendulum import drive_status_t
    import pendulum_auth
    m = drive_status_t()
    source.stamp(m)
    m.state = state
    m.state_name = "FAULT" if state == drive_status_t.STATE_FAULT else "OPERATION_ENABLED"
    m.fault_reason = reason
    m.mac = bytes(32)
    return pendulum_auth.sign(m.encode(), key)


def test_with_a_key_forged_drive_status_and_operator_commands_and_replays_after_a_restart(
        tmp_path):
    """PENDULUM_DRIVE and PENDULUM_OPERATOR with a key (issue 19): a forged drive FAULT or an
    unsigned STOP changes nothing and is counted, a flood of them writes no line each; the
    genuine ones are obeyed, a copy of one is refused; and what was recorded before the
    daemon's restart is refused after it (its utime is older than the new start)."""
    import pendulum_auth
    from pendulum import drive_status_t, operator_cmd_t
    key = tmp_path / "hmac.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    k = key.read_bytes()
    other = os.urandom(32)
    auth = ["auth.key_file=%s" % key]
    pub = tl.lcm_instance()
    FAULT, ENABLED = drive_status_t.STATE_FAULT, drive_status_t.STATE_OPERATION_ENABLED
    STOP, START = operator_cmd_t.CMD_STOP, operator_cmd_t.CMD_START
    mode = lambda r: r.rec.mode()  # noqa: E731
    with balancing(tmp_path, sim_sets=auth, ctl_sets=auth) as r:
        bridge = pendulum_auth.Source()
        pub.publish("PENDULUM_DRIVE", drive_status(bridge, k, ENABLED))  # the bridge followed
        forger = pendulum_auth.Source()
        sent = 0
        for i in range(300):
            pub.publish("PENDULUM_DRIVE", drive_status(forger, None if i % 2 else other, FAULT,
                                                       "forged"))
            pub.publish("PENDULUM_OPERATOR", pendulum_auth.operator_command(STOP, None))
            pub.publish("PENDULUM_OPERATOR", pendulum_auth.operator_command(STOP, other))
            sent += 1
            r.rec.pump(0.002)
        r.rec.pump(0.3)
        assert mode(r) == ctrl_status_t.MODE_BALANCE, r.rec.mode_history()
        # The genuine STOP is obeyed; the same bytes again, after START, are a copy.
        genuine = pendulum_auth.operator_command(STOP, k)
        pub.publish("PENDULUM_OPERATOR", genuine)
        assert r.wait_until(lambda: mode(r) == ctrl_status_t.MODE_STOPPED, 5), r.rec.mode_history()
        pub.publish("PENDULUM_OPERATOR", pendulum_auth.operator_command(START, k))
        assert r.wait_until(lambda: mode(r) != ctrl_status_t.MODE_STOPPED, 5)
        pub.publish("PENDULUM_OPERATOR", genuine)
        r.rec.pump(0.5)
        assert mode(r) != ctrl_status_t.MODE_STOPPED, "a copy of a STOP was obeyed"
        # A genuine drive FAULT from the bridge followed: SAFE, with its words.
        recorded_fault = drive_status(bridge, k, FAULT, "INTRUSION: an RPDO for node 1")
        pub.publish("PENDULUM_DRIVE", recorded_fault)
        assert r.wait_until(lambda: r.rec.ctrl and "the drive link: INTRUSION" in
                            r.rec.ctrl[-1].reason, 5), r.rec.mode_history()
        pub.publish("PENDULUM_DRIVE", drive_status(bridge, k, ENABLED))
        recorded_stop = pendulum_auth.operator_command(STOP, k)  # recorded, never sent
        first = r.summaries() or {}
        r.daemon.stop()
        d1 = r.summaries()["pendulumd"]
        out1 = r.daemon.output()
        # A new daemon: what was recorded before its start is refused, however signed.
        time.sleep(1.2)  # past the 1 s window of the recording's utime
        r.start_daemon()
        for _ in range(20):
            pub.publish("PENDULUM_DRIVE", recorded_fault)
            pub.publish("PENDULUM_OPERATOR", recorded_stop)
            r.rec.pump(0.01)
        r.rec.pump(0.5)
        last = r.rec.ctrl[-1]
        assert last.mode != ctrl_status_t.MODE_STOPPED and "INTRUSION" not in last.reason, \
            r.rec.mode_history()
        rc = r.stop()
        d2 = r.summaries()["pendulumd"]
    del first
    print("forged: drive %d of %d, operator %d of %d; copy of STOP refused: %d; after the "
          "restart: drive replayed %d, operator replayed %d of 20 each"
          % (d1["drive_forged"], sent, d1["commands_forged"], 2 * sent, d1["commands_replayed"],
             d2["drive_replayed"], d2["commands_replayed"]))
    assert rc["pendulumd"] == 0
    assert COUNTED * sent <= d1["drive_forged"] <= sent, d1
    assert COUNTED * 2 * sent <= d1["commands_forged"] <= 2 * sent, d1
    assert d1["commands_replayed"] == 1, d1
    # Counted, and said only as counts: no line per refused command in the journal.
    assert out1.count("operator command STOP") == 1, out1[-3000:]
    assert d2["drive_replayed"] == 20 and d2["commands_replayed"] == 20, d2
