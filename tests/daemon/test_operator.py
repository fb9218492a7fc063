"""Operator control over real LCM, in lockstep: the real daemon and simulator, commands sent by
tools/ctl (PENDULUM_OPERATOR), and the daemon's events (PENDULUM_EVENT) and the simulator's true
state as the record. No motion until armed; DISARM and STOP cut the force at once and ARM and
START go on from where the rod is; a FAULT (retries used up) is cleared by FAULT_RESET without a
restart of the daemon; every mode change is an event."""
import os
import subprocess
import time

import numpy as np
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import ctrl_event_t, ctrl_status_t, operator_cmd_t

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

MODE = {k[5:]: getattr(ctrl_status_t, k) for k in dir(ctrl_status_t) if k.startswith("MODE_")}
# The force reaches the plant one period after the command that carries it: 10 ms after an
# event the simulator's applied force is the supervisor's. Truth comes once a period (200 Hz).
SETTLE = 0.010
TRUTH_HZ = 200


class Events:
    def __init__(self, run):
        self.run = run
        self.all = []
        sub = run.lc.subscribe("PENDULUM_EVENT",
                               lambda ch, d: self.all.append(ctrl_event_t.decode(d)))
        sub.set_queue_capacity(10000)

    def wait(self, pred, wall=60.0, what="an event"):
        end = time.monotonic() + wall
        while time.monotonic() < end:
            for e in self.all:
                if pred(e):
                    return e
            self.run.rec.pump(0.05)
        raise AssertionError("no %s in %s" % (what, [(e.t, e.to_mode, e.reason) for e in self.all]))

    def to(self, mode, wall=60.0):
        return self.wait(lambda e: e.to_mode == MODE[mode], wall, "event to " + mode)


def ctl(command, wait=10.0):
    """tools/ctl as a person runs it; its exit status says an event answered the command."""
    r = subprocess.run([os.path.join(tl.source_dir(), "tools", "ctl"), command, "--wait", str(wait),
                        "--lcm-url", tl.LCM_URL], capture_output=True, text=True, timeout=wait + 30,
                       env=dict(os.environ, PENDULUM_BUILD_DIR=tl.build_dir()))
    assert r.returncode == 0, (command, r.returncode, r.stdout, r.stderr)
    return r.stdout


def truth_forces(run, t0, t1):
    a = run.rec.arrays()
    sel = (a["t"] >= t0) & (a["t"] <= t1)
    return a["force"][sel]


# Simulated seconds the plant may run at most: lockstep outpaces the wall clock many times
# over (most of all while a command's tools/ctl starts up), and a simulator that reaches its
# duration sends no more samples, so that the daemon runs no period to obey a command in.
RUN_LIMIT = 3600.0


def start(tmp_path, duration, sim_sets=(), ctl_sets=()):
    r = hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=True, duration=duration,
                   sim_sets=sim_sets, ctl_sets=list(ctl_sets))
    ev = Events(r)
    r.start_daemon()
    time.sleep(0.3)
    r.start_sim()
    return r, ev


def test_no_motion_until_armed_then_disarm_stop_start(tmp_path):
    r, ev = start(tmp_path, RUN_LIMIT, ctl_sets=["supervisor.arm_at_start=false"])
    with r:
        e = ev.wait(lambda e: e.reason.startswith("not armed"), what="'not armed'")
        r.rec.pump(0.5)
        assert r.sim_time() > e.t + 0.2
        f = truth_forces(r, 0.0, r.sim_time())
        assert len(f) > 0.2 * TRUTH_HZ and np.all(f == 0.0), "force before ARM"
        assert MODE["WAITING"] == r.rec.ctrl[-1].mode

        print(ctl("arm"))
        ev.to("BALANCE")
        arm = [e for e in ev.all if e.command == operator_cmd_t.CMD_ARM]
        # Past supervisor.start_delay already: the swing-up is planned in the period of the ARM.
        assert arm and arm[0].to_mode == MODE["SWINGUP"], [e.__dict__ for e in arm]

        print(ctl("disarm"))
        d = ev.wait(lambda e: e.command == operator_cmd_t.CMD_DISARM)
        assert d.from_mode == MODE["BALANCE"] and d.to_mode == MODE["WAITING"], d
        while r.sim_time() < d.t + 1.0:
            r.rec.pump(0.05)
        f = truth_forces(r, d.t + SETTLE, d.t + 1.0)
        assert len(f) > 0.95 * TRUTH_HZ and np.all(f == 0.0), "force after DISARM"

        # Disarmed while it balanced, the rod now swings: ARM goes on from SAFE, from where it is.
        print(ctl("arm"))
        a = ev.wait(lambda e: e.command == operator_cmd_t.CMD_ARM and e.t > d.t)
        assert a.to_mode == MODE["SAFE"] and a.fault_code == 0, a
        ev.wait(lambda e: e.to_mode == MODE["BALANCE"] and e.t > a.t, what="BALANCE after ARM")

        print(ctl("stop"))
        s = ev.wait(lambda e: e.command == operator_cmd_t.CMD_STOP)
        assert s.to_mode == MODE["STOPPED"], s
        while r.sim_time() < s.t + 1.0:
            r.rec.pump(0.05)
        f = truth_forces(r, s.t + SETTLE, s.t + 1.0)
        assert len(f) > 0.95 * TRUTH_HZ and np.all(f == 0.0), "force after STOP"
        print(ctl("start"))
        st = ev.wait(lambda e: e.command == operator_cmd_t.CMD_START)
        assert st.from_mode == MODE["STOPPED"] and st.to_mode == MODE["SAFE"], st
        ev.wait(lambda e: e.to_mode == MODE["BALANCE"] and e.t > st.t, what="BALANCE after START")

        rc = r.stop()
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, rc
        # Through the backlog of a lockstep run's messages to the daemon's last event.
        ev.wait(lambda e: e.reason == "stopped by signal", 20.0, "the final STOPPED")
        check_events_match_status(r, ev)


def check_events_match_status(r, ev):
    """Events are numbered without a gap, each starts where the last ended, and every mode the
    10 Hz status showed was announced by an event first."""
    seqs = [e.seq for e in ev.all]
    assert seqs == list(range(len(seqs))), seqs
    for a, b in zip(ev.all, ev.all[1:]):
        assert b.from_mode == a.to_mode and b.t >= a.t, (a.__dict__, b.__dict__)
    assert all(e.lost == 0 for e in ev.all)
    announced = {e.to_mode for e in ev.all} | {MODE["WAITING"]}
    assert {c.mode for c in r.rec.ctrl} <= announced
    assert ev.all[-1].to_mode == MODE["STOPPED"] and ev.all[-1].reason == "stopped by signal"


def test_fault_is_cleared_by_fault_reset(tmp_path):
    # No automatic retry: a push that knocks the rod over and throws the cart towards an end
    # (300 N for 50 ms; the controller catches 120 N) ends in FAULT, through a track-limit cut
    # or a cart too near the end for any swing-up reference.
    r, ev = start(tmp_path, RUN_LIMIT, ["push.time=8", "push.force=300", "push.duration=0.05"],
                  ["supervisor.max_retries=0"])
    with r:
        safe = ev.to("SAFE")
        assert safe.fault_code in (ctrl_status_t.FAULT_TRACK_LIMIT,
                                   ctrl_status_t.FAULT_REFERENCE), safe
        fault = ev.to("FAULT")
        while r.sim_time() < fault.t + 2.0:
            r.rec.pump(0.05)
        assert not [e for e in ev.all if e.t > fault.t], "FAULT did not hold"
        f = truth_forces(r, fault.t + SETTLE, fault.t + 2.0)
        assert len(f) > 1.9 * TRUTH_HZ and np.all(f == 0.0), "force in FAULT"

        # Each reset is one attempt from where the rod is (max_retries 0: no automatic one);
        # from a rod left swinging in FAULT a plan may not fit the track and end in FAULT
        # again, as an operator would see and reset once more.
        for attempt in range(5):
            print(ctl("fault-reset"))
            reset = ev.wait(lambda e: e.command == operator_cmd_t.CMD_FAULT_RESET and
                            e.t > fault.t)
            assert reset.from_mode == MODE["FAULT"] and reset.to_mode == MODE["SAFE"], reset
            end = ev.wait(lambda e: e.t > reset.t and e.to_mode in (MODE["BALANCE"], MODE["FAULT"]),
                          what="BALANCE or FAULT after the reset")
            if end.to_mode == MODE["BALANCE"]:
                break
            fault = end
        assert end.to_mode == MODE["BALANCE"], [(e.t, e.to_mode, e.reason) for e in ev.all]
        resets = attempt + 1
        rc = r.stop()
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, rc
        # Through the backlog of a lockstep run's messages to the daemon's last event.
        ev.wait(lambda e: e.reason == "stopped by signal", 20.0, "the final STOPPED")
        check_events_match_status(r, ev)
        # Each SAFE and each FAULT entered is a fault; a reset's SAFE is not another.
        entered = [e for e in ev.all if e.to_mode in (MODE["SAFE"], MODE["FAULT"]) and
                   e.from_mode != e.to_mode and e.command != operator_cmd_t.CMD_FAULT_RESET]
        assert r.rec.ctrl[-1].faults == len(entered) >= 2 + (resets - 1), r.rec.ctrl[-1].faults
