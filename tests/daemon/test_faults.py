"""Faults, with the real processes in a private network namespace: the simulator killed
mid-balance and restarted, garbage on every channel, a drive fault, insane encoder counts.
Each time the force goes to zero at once with a reason, and control comes back by itself."""
import random
import signal
import threading
import time

import lcm
import numpy as np
import pytest
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import (ctrl_status_t, drive_status_t, force_cmd_t, operator_cmd_t, plant_truth_t,
                      q8_sample_t)

MODE = hil.MODES  # from the generated ctrl_status_t.MODE_*


from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)


def balanced_since(rec, seconds):
    """True when the truth has been upright for the last `seconds` of simulated time."""
    if not rec.truth:
        return False
    t_last = rec.truth[-1].t
    recent = [m for m in rec.truth[-3000:] if m.t >= t_last - seconds]
    return (len(recent) > 10 and recent[0].t <= t_last - seconds + 0.01 and
            all(abs(hil.wrap(m.x[1])) < 0.1 for m in recent))


def test_simulator_killed_mid_balance_then_restarted(tmp_path):
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start()
        assert r.wait_until(lambda: balanced_since(r.rec, 2.0), 30), r.daemon.output()[-2000:]
        swingups_before = r.rec.ctrl[-1].swingups

        r.sim.kill()  # SIGKILL: no goodbye from the plant
        t_kill = time.monotonic()
        r.rec.pump(0.5)
        t_last_sample = max(t for t, _, _ in r.rec.q8)
        after = [m for t, m in r.rec.force if t > t_last_sample]
        assert after, "no force command after the simulator died"
        live = [m for m in after if m.enable and m.force != 0.0]
        # Zero force within two periods of the last sample.
        assert len(live) <= 2, [(m.force, m.mode) for m in after[:5]]
        assert after[-1].force == 0.0 and after[-1].mode == MODE["WAITING"]
        assert r.wait_until(lambda: r.rec.ctrl and r.rec.ctrl[-1].mode == MODE["WAITING"], 2)
        assert "no Q8 sample" in r.rec.ctrl[-1].reason, r.rec.ctrl[-1].reason

        # A new simulator: power-on again, hanging at rest. The daemon zeroes again, swings up
        # and balances without a restart of its own.
        n_truth = len(r.rec.truth)
        r.start_sim()
        assert r.wait_until(lambda: len(r.rec.truth) > n_truth + 100 and
                          r.rec.truth[-1].t > 8.0 and balanced_since(r.rec, 2.0), 40), \
            r.daemon.output()[-2000:]
        assert r.wait_until(lambda: r.rec.ctrl[-1].mode == MODE["BALANCE"], 2)
        c = r.rec.ctrl[-1]
        # One new swing-up from the new zero; a second is allowed, for a host stall longer than
        # the daemon can carry its estimate across (test_stalled_daemon_keeps_to_its_reference).
        assert swingups_before + 1 <= c.swingups <= swingups_before + 2, r.rec.mode_history()
        assert all(m.mode != MODE["FAULT"] for m in r.rec.ctrl), r.rec.mode_history()
        assert hil.allocations_ok({"loop_allocations": c.loop_allocations})
        assert r.daemon.alive()
        r.stop()


def garbage(rng, valid):
    """Random bytes, truncations and corruptions of a valid message."""
    kind = rng.randrange(3)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
    if kind == 1:
        return valid[:rng.randrange(1, len(valid))]
    b = bytearray(valid)
    for _ in range(3):
        b[rng.randrange(len(b))] ^= 0xFF
    b[0] ^= 0x01  # always break the fingerprint: a corrupted body may still decode
    return bytes(b)


def unsigned(m):
    """The message with its MAC field as an unsigned sender has it (32 zero bytes): the
    generated default is empty and would encode 32 bytes short."""
    m.mac = bytes(32)
    return m


def test_garbage_on_every_channel_is_counted_and_survived(tmp_path):
    rng = random.Random(7)
    valid = {"PENDULUM_Q8": unsigned(q8_sample_t()).encode(),
             "PENDULUM_FORCE": unsigned(force_cmd_t()).encode(),
             "PENDULUM_TRUTH": plant_truth_t().encode(), "PENDULUM_CTRL": ctrl_status_t().encode(),
             "PENDULUM_DRIVE": unsigned(drive_status_t()).encode(),
             "PENDULUM_OPERATOR": unsigned(operator_cmd_t()).encode()}
    # Foreign: a well-formed message of another type on each channel.
    q8 = unsigned(q8_sample_t()).encode()
    foreign = {"PENDULUM_Q8": unsigned(force_cmd_t()).encode(), "PENDULUM_FORCE": q8,
               "PENDULUM_DRIVE": q8, "PENDULUM_TRUTH": q8, "PENDULUM_CTRL": q8,
               "PENDULUM_OPERATOR": q8}
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start()
        assert r.wait_until(lambda: balanced_since(r.rec, 1.0), 30)
        before = r.rec.ctrl[-1].msgs_malformed
        pub = lcm.LCM(hil.LCM_URL)
        sent_to_daemon = 0
        for i in range(300):
            ch = rng.choice(list(valid))
            data = foreign[ch] if i % 5 == 0 else garbage(rng, valid[ch])
            pub.publish(ch, data)
            if ch in ("PENDULUM_Q8", "PENDULUM_FORCE", "PENDULUM_DRIVE", "PENDULUM_OPERATOR"):
                sent_to_daemon += 1
            r.rec.pump(0.003)
        assert r.wait_until(lambda: balanced_since(r.rec, 2.0), 10)
        r.rec.pump(0.5)
        # A host stall of over 0.1 s in this busy phase makes the daemon start again from where
        # the rod is; from near upright that swing-up still takes about 2.4 s to hand over.
        r.wait_until(lambda: r.rec.ctrl[-1].mode == MODE["BALANCE"], 5)
        c = r.rec.ctrl[-1]
        assert r.daemon.alive() and r.sim.alive()
        assert c.mode == MODE["BALANCE"], r.rec.mode_history()
        assert c.msgs_malformed - before == sent_to_daemon, (c.msgs_malformed, before, sent_to_daemon)
        r.stop()
        assert r.daemon.returncode == 0


def test_drive_fault_cuts_the_force_and_recovers(tmp_path):
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start()
        assert r.wait_until(lambda: balanced_since(r.rec, 1.0), 30)
        pub = lcm.LCM(hil.LCM_URL)
        m = unsigned(drive_status_t())
        m.state = drive_status_t.STATE_FAULT
        m.state_name = "FAULT"
        m.error_code = 0x2310  # CiA 402: continuous over-current
        pub.publish("PENDULUM_DRIVE", m.encode())
        t_fault = time.monotonic()
        r.rec.pump(0.1)
        after = [f for t, f in r.rec.force if t > t_fault + 0.002]
        assert after and all(f.force == 0.0 for f in after[1:]), [f.force for f in after[:4]]
        assert after[1].mode == MODE["SAFE"]
        assert r.wait_until(lambda: r.rec.ctrl[-1].mode == MODE["SAFE"], 1)
        assert "drive reports a fault (error code 0x2310)" in r.rec.ctrl[-1].reason
        r.rec.pump(1.0)
        m.state = drive_status_t.STATE_OPERATION_ENABLED
        m.state_name = "OPERATION_ENABLED"
        m.error_code = 0
        m.seq += 1
        pub.publish("PENDULUM_DRIVE", m.encode())
        # The rod fell while the force was off; it is swung up again from where it is, or
        # caught where its swing brings it back into the balance region: one recovery either way.
        assert r.wait_until(lambda: r.rec.ctrl[-1].mode == MODE["BALANCE"] and
                          balanced_since(r.rec, 1.0), 30), r.rec.ctrl[-1].reason
        c = r.rec.ctrl[-1]
        assert c.faults >= 1 and c.retries_left == 4, (c.swingups, c.faults, c.retries_left)
        r.stop()


def caught(ctrl):
    """The supervisor caught the rod in its balance region (a start without a swing-up)."""
    return any(c.reason.startswith("caught in the balance region") for c in ctrl)


def test_long_gap_in_the_samples_starts_again_from_where_the_rod_is(tmp_path):
    # 0.3 s without samples while balancing (the plant runs on): longer than resume_window, so
    # the daemon does not carry on along the old reference, nor wait for a rest that a lightly
    # damped rod reaches only after minutes: SAFE, then a new start from where the rod is (a
    # balanced rod falls slowly: after the gap and settle_time it may still be in the balance
    # region and be caught, else it is swung up again).
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0,
                    sim_sets=["loss.burst_start=8", "loss.burst_duration=0.3"]) as r:
        r.start()
        assert r.wait_until(lambda: r.rec.truth and r.rec.truth[-1].t > 11.0 and
                          balanced_since(r.rec, 2.0), 40), r.rec.mode_history()
        assert r.wait_until(lambda: r.rec.ctrl[-1].mode == MODE["BALANCE"], 2), r.rec.mode_history()
        back = [c for c in r.rec.ctrl if "starting again from here" in c.reason]
        assert back and back[0].mode == MODE["SAFE"], r.rec.mode_history()
        assert r.rec.ctrl[-1].swingups >= 2 or caught(r.rec.ctrl), r.rec.mode_history()
        r.stop()


def test_insane_encoder_counts_make_safe_then_recover(tmp_path):
    # A counter jumping by half a revolution for 50 ms while balancing (a broken encoder
    # line): the estimate becomes impossible, the force is cut, then control recovers.
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=True, duration=25.0,
                    sim_sets=["glitch.mode=jump", "glitch.channel=pend", "glitch.start=9",
                              "glitch.duration=0.05", "glitch.jump_counts=2048"]) as r:
        assert r.run(wall_timeout=120)
        r.stop()
        safe = [m for _, m in r.rec.force if m.mode == MODE["SAFE"]]
        assert safe, "the jump did not make the supervisor cut the force"
        assert all(m.force == 0.0 and m.enable == 0 for m in safe)
        assert any("impossible state estimate" in c.reason for c in r.rec.ctrl)
        f = r.figures()
        assert f["upright_at_end"] and r.daemon.returncode == 0, f
        assert f["swingups"] >= 2 or caught(r.rec.ctrl), f
        assert [m.mode for _, m in r.rec.force][-3] == MODE["BALANCE"]


@pytest.mark.parametrize("who,stall", [("daemon", 0.08), ("both", 0.13)])
def test_stalled_daemon_keeps_to_its_reference(tmp_path, who, stall):
    # Stalls of a host that is not real-time, three times in the swing-up. "daemon": the daemon
    # alone stopped for 80 ms while the plant runs on; before the loop kept to the plant's
    # clock, each such stall left the reference 80 ms behind the plant, the rod 0.4-0.7 rad off
    # it, and often a new swing-up or the cart at the track limit. "both": the simulator
    # stopped too, for longer than it catches up on (0.1 s), so its plant stands still; a loop
    # that only counted its skipped periods ran 130 ms ahead of the plant and planned again.
    procs = [r for r in ("daemon", "sim") if who in (r, "both")]
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start()
        assert r.wait_until(lambda: r.rec.ctrl and r.rec.ctrl[-1].mode == MODE["SWINGUP"], 10)
        t_swingup = time.monotonic()
        stopped_at = []  # wall clock, as the status messages' utime
        for at in (1.0, 2.0, 3.0):
            while time.monotonic() < t_swingup + at:
                r.rec.pump(0.01)
            stopped_at.append(time.time())
            for p in procs:
                getattr(r, p).signal(signal.SIGSTOP)

            def resume():
                for p in reversed(procs):
                    getattr(r, p).signal(signal.SIGCONT)
                done.set()
            # Keep the recorder's queues drained while they are stopped.
            done = threading.Event()
            timer = threading.Timer(stall, resume)
            timer.start()
            while not done.is_set():
                r.rec.pump(0.005)
            timer.join()
        assert r.wait_until(lambda: balanced_since(r.rec, 2.0), 30), r.rec.mode_history()
        r.rec.pump(0.3)
        c = r.rec.ctrl[-1]
        swing = [m for m in r.rec.ctrl if m.mode == MODE["SWINGUP"] and m.t_ref > 0.0]
        # The card's time of the sample in use, less the time along the reference: constant
        # while the loop keeps pace with the plant, 80 ms more after each stall if it does not.
        before = [m.t_sample - m.t_ref for m in swing if m.utime * 1e-6 < stopped_at[0]]
        after = [m.t_sample - m.t_ref for m in swing
                 if m.utime * 1e-6 > stopped_at[-1] + stall + 0.2]
        assert len(before) > 3 and len(after) > 3, r.rec.mode_history()
        shift = float(np.median(after) - np.median(before))
        off = max(abs(m.dx[1]) for m in swing)
        print(f"{who} stalled 3 x {stall * 1e3:.0f} ms: {c.overruns} overruns, the reference "
              f"{shift * 1e3:.1f} ms behind the plant after them, largest angle off the "
              f"reference {off:.3f} rad, {c.swingups} swing-up(s)")
        assert c.overruns >= 3 * (stall / 0.005 - 2), c.overruns
        assert abs(shift) < 0.015, shift
        assert c.swingups == 1 and c.mode == MODE["BALANCE"], r.rec.mode_history()
        # 0.01-0.05 rad here (0.6 and 0.9 before); loose, as where in the swing a stall falls
        # decides how far 80 ms of a held force, then none, carries the rod.
        assert off < 0.25, off
        r.stop()
