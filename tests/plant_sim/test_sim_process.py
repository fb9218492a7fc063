"""pendulum-sim started as a user would, in a network namespace of this test's own: real-time
sample rate and jitter, force commands, lockstep determinism, every scenario, bad input."""
import math
import os
import signal
import struct
import subprocess
import time

import numpy as np
import pytest

import pendulum_testlib as tl
import simlib as sl
from pendulum import force_cmd_t, plant_truth_t, q8_sample_t

# The flags as the message types define them.
FLAG_ENDSTOP_RIGHT = plant_truth_t.FLAG_ENDSTOP_RIGHT
FLAG_FAULT = plant_truth_t.FLAG_FAULT
FLAG_FORCE_TIMEOUT = plant_truth_t.FLAG_FORCE_TIMEOUT
FLAG_PUSH = plant_truth_t.FLAG_PUSH
DAC_SATURATED = q8_sample_t.FLAG_DAC_SATURATED


from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)


def run_cli(*args):
    return subprocess.run([sl.sim_binary()] + [str(a) for a in args], capture_output=True,
                          text=True, timeout=10)


# ---- configuration and command line ----

def test_help_lists_every_key_with_unit_and_default():
    r = run_cli("--help")
    assert r.returncode == 0
    for opt in ("--config", "--set", "--drive", "--lockstep", "--duration", "--check-config"):
        assert opt in r.stdout
    for key in ("m0", "m1", "ls", "theta", "fr", "fc", "coulomb", "counter_bits",
                "cart_m_per_count", "amp_newton_per_volt", "force_timeout", "percent",
                "burst_start", "jitter", "tip_mass", "republish"):
        assert f"\n  {key} " in r.stdout, key
    assert "default 0.001; [1e-05, 0.01] s" in r.stdout


def test_check_config_round_trips_and_the_example_file_is_valid(tmp_path):
    r = run_cli("--check-config", "--set", "plant.m1=0.5", "--lockstep")
    assert r.returncode == 0, r.stderr
    assert "m1 = 0.5" in r.stdout and "mode = lockstep" in r.stdout
    p = tmp_path / "effective.ini"
    p.write_text(r.stdout)
    r2 = run_cli("--check-config", "--config", p)
    assert r2.returncode == 0, r2.stderr
    example = os.path.join(tl.source_dir(), "plant_sim", "pendulum-sim.ini")
    r3 = run_cli("--check-config", "--config", example)
    assert r3.returncode == 0, r3.stderr


@pytest.mark.parametrize("text,line,reason", [
    ("[plant]\nm1 = 0.4\nmass = 1\n", 3, "plant.mass: unknown key"),
    ("[sim]\nstep = fast\n", 2, "not a finite number"),
    ("[loss]\npercent = 120\n", 2, "outside [0, 100]"),
    ("[nonsense]\na = 1\n", 2, "unknown section"),
    ("[sim]\nsample_period = 0.0015\n", 2, "not a multiple of the step"),
    ("[delay]\nmean = 0.001\njitter = 0.002\n", 3, "more than the mean"),
    # The judge's window of the last 3000 s, at every 1 ms step: 3 million samples.
    ("[sim]\ntruth = step\n[judge]\nlast = 3000\n", 4, "at most 2097152"),
])
def test_bad_config_stops_with_file_line_and_78(tmp_path, text, line, reason):
    p = tmp_path / "bad.ini"
    p.write_text(text)
    r = run_cli("--config", p)
    assert r.returncode == 78
    assert f"{p}:{line}:" in r.stderr and reason in r.stderr, r.stderr


def test_bad_set_can_drive_and_bad_options():
    r = run_cli("--set", "plant.g=-1")
    assert r.returncode == 78 and "plant.g" in r.stderr
    # The CAN drive on an interface that exists nowhere (here, or any host without SocketCAN):
    # a run-time failure, not a configuration error.
    r = run_cli("--drive", "can", "--set", "can.interface=nocan7", "--duration", "0.1")
    assert r.returncode == 1, r.stderr
    r = run_cli("--drive", "can", "--set", "can.max_torque=0")
    assert r.returncode == 78 and "can.max_torque" in r.stderr
    r = run_cli("--drive", "serial")
    assert r.returncode == 78
    r = run_cli("--frobnicate")
    assert r.returncode == 64


# ---- real time ----

def test_realtime_sample_rate_and_jitter():
    bus = sl.Bus()
    cmd = [sl.sim_binary()] + sl.summary_args()
    with tl.Proc(cmd) as p:
        bus.spin(0.5)  # start-up transients are not the steady rate
        n0 = len(bus.q8)
        bus.spin(3.0)
        arrivals = np.array(bus.q8_arrival[n0:])
        msgs = bus.q8[n0:]
        assert p.alive()
        assert p.stop() == 0
    seqs = [m.seq for m in msgs]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "samples lost on loopback"
    d = np.diff(arrivals) * 1e3
    u = np.diff([m.utime for m in msgs]) * 1e-3
    tc = np.diff([m.t_card for m in msgs]) * 1e3
    # A host that is not real-time stops every process now and then (100+ ms has been seen):
    # such gaps are counted and shown, and the rate is that of the time between them.
    stalled = u > 20.0  # the simulator held up
    late = d > 20.0     # the simulator or this subscriber held up
    rate = np.count_nonzero(~late) / (d[~late].sum() * 1e-3)
    print(f"\nQ8 at the subscriber over {arrivals[-1] - arrivals[0]:.2f} s: {len(msgs)} samples, "
          f"{rate:.1f} Hz; interval mean {d.mean():.4f} ms std {d.std():.4f} ms "
          f"p99 {np.percentile(d, 99):.4f} ms max {d.max():.4f} ms")
    print(f"Q8 publish times (utime): mean {u.mean():.4f} ms std {u.std():.4f} ms "
          f"p99 {np.percentile(u, 99):.4f} ms max {u.max():.4f} ms; "
          f"{np.count_nonzero(stalled)} gap(s) over 20 ms, left out of the rate")
    c = sl.counters(cmd)
    print(f"simulator's wake-up lateness: mean {c['late_mean_us']} us, p99 <= {c['late_p99_us']} us, "
          f"max {c['late_max_us']} us; overruns {c['overruns']} slips {c['slips']} of "
          f"{c['samples']} steps")
    assert c["send_errors"] == 0, c
    assert np.allclose(tc, 1.0)
    # The rate as published (wall-clock utime): the subscriber's own scheduling is not the
    # simulator's, and a descheduled test process would bias its arrival times.
    assert np.count_nonzero(stalled) <= 2, np.count_nonzero(stalled)
    # Each gap is one the simulator saw itself: a step that overran.
    assert c["overruns"] >= np.count_nonzero(stalled), c
    assert abs(u[~stalled].mean() - 1.0) < 0.01, u[~stalled].mean()
    assert abs(rate - 1000.0) < 50.0, rate
    # The host is not real-time (see notes/environment.md): loose bounds, numbers printed.
    assert np.percentile(d, 99) < 10.0
    assert d.max() < 200.0


def test_realtime_answers_force_commands_and_times_out():
    bus = sl.Bus()
    cmd = [sl.sim_binary(), "--set", "drive.force_timeout=0.05"] + sl.summary_args()
    with tl.Proc(cmd) as p:
        bus.spin(0.3)
        assert all(m.flags & FLAG_FORCE_TIMEOUT for m in bus.truth[-10:])
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            bus.send(7.3)
            bus.spin(0.005)
        pushed = [m for m in bus.truth if m.force != 0.0]
        bus.spin(0.3)  # no more commands: held 50 ms, then zero
        last = bus.truth[-1]
        assert p.stop() == 0
    assert pushed, "the commanded force never reached the plant"
    assert pushed[-1].force == sl.force_path(7.3)
    assert pushed[-1].force_cmd == 7.3
    assert not pushed[-1].flags & FLAG_FORCE_TIMEOUT
    assert last.force == 0.0 and last.flags & FLAG_FORCE_TIMEOUT
    # The cart moved right, and the encoder says so.
    assert last.x[0] > 0.05
    q = bus.q8[-1]
    assert abs(sl.cart_m(q.enc_cart) - last.x[0]) < 0.01
    c = sl.counters(cmd)
    assert c["commands"] > 50 and c["force_timeouts"] >= 1


def test_stop_signals_end_it_cleanly():
    for sig in (signal.SIGINT, signal.SIGTERM):
        cmd = [sl.sim_binary()] + sl.summary_args()
        with tl.Proc(cmd) as p:
            time.sleep(0.2)
            p.signal(signal.SIGUSR1)  # counters on demand for a person, and it carries on
            time.sleep(0.2)
            assert p.alive() and "counters:" in p.output()
            p.signal(sig)
            assert p.wait(3) == 0
        # The summary is written on the way out, as after a run to its duration.
        c = sl.counters(cmd)
        assert c["exit_status"] == 0 and c["samples"] > 100, c


def test_bad_messages_are_counted_and_survived():
    bus = sl.Bus()
    good = sl.make_cmd(1, -1, 5.0).encode()
    q8 = q8_sample_t()
    q8.mac = bytes(32)
    cmd = [sl.sim_binary(), "--set", "drive.force_timeout=1"] + sl.summary_args()
    with tl.Proc(cmd) as p:
        bus.spin(0.2)
        bus.raw("PENDULUM_FORCE", b"")                         # malformed
        bus.raw("PENDULUM_FORCE", os.urandom(37))             # malformed
        bus.raw("PENDULUM_FORCE", good[:len(good) - 3])       # truncated: malformed
        bus.raw("PENDULUM_FORCE", good + b"\0\0")             # trailing bytes: malformed
        bus.raw("PENDULUM_FORCE", q8.encode())                # foreign type
        for f in (math.nan, math.inf, -math.inf):
            bus.send(f)                                      # non-finite
        bus.spin(0.1)
        bus.send(1e9)                                        # clamped at the amplifier
        bus.spin(0.1)
        clipped = bus.truth[-1]
        q8_clipped = bus.q8[-1]
        bus.send(-1e9)
        bus.spin(0.1)
        for _ in range(300):                                 # a flood of garbage
            bus.raw("PENDULUM_FORCE", os.urandom(20))
        bus.send(3.0)
        bus.spin(0.3)
        assert p.alive()
        n = len(bus.q8)
        assert bus.spin(3.0, until=lambda: len(bus.q8) > n + 150), "stopped publishing"
        last = bus.truth[-1]
        assert p.stop() == 0
        c = sl.counters(cmd)
    assert clipped.force == 45.0 and clipped.force_cmd == 1e9
    assert q8_clipped.flags & DAC_SATURATED
    assert last.force == sl.force_path(3.0)
    assert c["malformed"] == 4 + 300
    assert c["foreign"] == 1
    assert c["non_finite"] == 3
    assert c["clamped"] == 2
    assert c["commands"] == 3


# ---- lockstep ----

def scripted(m):
    # A script plus a little feedback on the counts, so that the trajectory depends on them.
    return 12.0 * math.sin(0.04 * m.seq) - 2000.0 * sl.cart_m(m.enc_cart) ** 3


def test_lockstep_is_deterministic_and_republishes():
    args = ["--set", "noise.pend_std=0.002", "--set", "loss.percent=5", "--set", "plant.fc=0.5"]
    runs = []
    for answer_after in (0.0, 0.35):
        t0 = time.monotonic()
        bus, out, rc, c = sl.run_lockstep(args, scripted, 2.0, answer_after=answer_after)
        elapsed = time.monotonic() - t0
        assert rc == 0, out
        runs.append((bus, c, elapsed))
    (a, ca, ea), (b, cb, eb) = runs
    assert len(a.truth) == 401
    assert [sl.truth_key(m) for m in a.truth] == [sl.truth_key(m) for m in b.truth]
    qa = [(m.seq, m.t_card, m.enc_cart, m.enc_pend) for m in a.q8]
    qb = [(m.seq, m.t_card, m.enc_cart, m.enc_pend) for m in b.q8]
    assert sorted(set(qa)) == sorted(set(qb))
    assert ca["samples_lost"] == cb["samples_lost"] > 5
    # Only the late controller needed repeats of sample 0, and it got going.
    assert ca["republished"] == 0 and cb["republished"] >= 2
    assert [m.seq for m in b.q8[:3]] == [0, 0, 0]
    # (Lockstep speed is measured by the daemon's lockstep tests; a Python peer sets the pace here.)
    print(f"lockstep, 2 s simulated: {ea:.2f} s and {eb:.2f} s of wall time")
    assert ca["stale"] == 0
    assert max(abs(m.x[0]) for m in a.truth) > 0.05


def test_lockstep_stale_answers_are_ignored():
    bus = sl.Bus()
    answered = set()

    def on_sample(m):
        if m.seq in answered:
            return
        answered.add(m.seq)
        bus.send(99.0, sample_seq=m.seq - 1)   # an answer to the previous sample: stale
        bus.send(2.0, sample_seq=m.seq)
    bus.on_sample = on_sample
    cmd = [sl.sim_binary(), "--lockstep", "--duration", "0.5"] + sl.summary_args()
    with tl.Proc(cmd) as p:
        bus.spin_until_exit(p, 10)
        assert p.wait(5) == 0
        c = sl.counters(cmd)
    assert c["stale"] >= 99
    assert all(m.force in (0.0, sl.force_path(2.0)) for m in bus.truth)


def lockstep_const(force, duration, *args):
    bus, out, rc, c = sl.run_lockstep(list(args), lambda m: force, duration)
    assert rc == 0, out
    return bus, c


def test_end_stops_hold_in_the_process():
    bus, c = lockstep_const(40.0, 2.0)
    assert max(m.x[0] for m in bus.truth) == 0.55
    assert bus.truth[-1].flags & FLAG_ENDSTOP_RIGHT
    assert c["endstop_hits"] == 1
    assert abs(sl.cart_m(bus.q8[-1].enc_cart) - 0.55) < 1e-4


def test_noise_changes_counts():
    quiet, _ = lockstep_const(0.0, 0.5)
    noisy, _ = lockstep_const(0.0, 0.5, "--set", "noise.pend_std=0.005",
                              "--set", "noise.cart_std=0.0002")
    assert {m.enc_pend for m in quiet.q8} == {0} and {m.enc_cart for m in quiet.q8} == {0}
    pend = np.array([sl.signed_counts(m.enc_pend) for m in noisy.q8])
    assert 2.0 < pend.std() < 5.0  # 0.005 rad is 3.3 counts
    # Noise is on the measurement only: the plant is as still as before.
    assert [m.x for m in noisy.truth] == [m.x for m in quiet.truth]


def test_stuck_and_jumping_counts():
    stuck, _ = lockstep_const(5.0, 1.5, "--set", "glitch.mode=stuck", "--set",
                              "glitch.channel=cart", "--set", "glitch.start=0.5",
                              "--set", "glitch.duration=0.5")
    held = [m.enc_cart for m in stuck.q8 if 0.5 <= m.t_card < 1.0 - 1e-9]
    assert len(held) == 100 and len(set(held)) == 1
    after = [m.enc_cart for m in stuck.q8 if m.t_card >= 1.0 - 1e-9]
    assert len(set(after)) > 50
    assert any(m.flags & FLAG_FAULT for m in stuck.truth if 0.5 <= m.t < 1.0)
    assert not any(m.flags & FLAG_FAULT for m in stuck.truth if m.t < 0.5 - 1e-9)

    jump, _ = lockstep_const(0.0, 1.0, "--set", "glitch.mode=jump", "--set", "glitch.start=0.3",
                             "--set", "glitch.duration=0.2", "--set", "glitch.jump_counts=1000")
    for m in jump.q8:
        want = 1000 if 0.3 - 1e-9 <= m.t_card < 0.5 - 1e-9 else 0
        assert sl.signed_counts(m.enc_pend) == want, m.t_card


def test_loss_percent_and_burst_are_seq_gaps():
    bus = sl.Bus()
    cmd = [sl.sim_binary(), "--set", "loss.percent=20", "--set", "loss.burst_start=1.0",
           "--set", "loss.burst_duration=0.2", "--duration", "2"] + sl.summary_args()
    with tl.Proc(cmd) as p:
        bus.spin_until_exit(p, 8)
        assert p.wait(5) == 0
        c = sl.counters(cmd)
    seqs = [m.seq for m in bus.q8]
    assert seqs == sorted(seqs)
    got = set(seqs)
    total = 2000
    assert c["send_errors"] == 0, c
    assert c["samples"] == len(seqs) and c["samples_lost"] == total - len(seqs), c
    in_burst = [s for s in range(1000, 1200) if s in got]
    assert in_burst == []
    outside = [s for s in range(total) if not 1000 <= s < 1200]
    lost_outside = sum(1 for s in outside if s not in got) / len(outside)
    assert 0.16 < lost_outside < 0.24
    # The truth keeps coming for every sample, lost or not.
    assert len(bus.truth) == total


def delay_run(*args):
    bus = sl.Bus()
    cmd = [sl.sim_binary(), "--set", "delay.mean=0.02", "--set", "delay.jitter=0.005",
           "--duration", "1.5"] + sl.summary_args() + list(args)
    with tl.Proc(cmd) as p:
        bus.spin_until_exit(p, 8)
        assert p.wait(5) == 0
        c = sl.counters(cmd)
    # Latch to publish: from the wall-clock time of the step that latched the sample to the
    # sample's own publication. The step's time is the card's time on the wall clock as the
    # least-late truth within 50 ms shows it: a truth is published at once, but while the
    # simulator catches up after the host stalled it, a burst of steps is late, and after a
    # slip (more than 0.1 s behind) the card's clock has moved on against the wall's.
    t = np.array([m.t for m in bus.truth])
    w = np.array([m.utime - m.t * 1e6 for m in bus.truth])
    order = np.argsort(t)
    t, w = t[order], w[order]
    lo = np.searchsorted(t, [m.t_card - 0.05 for m in bus.q8])
    hi = np.searchsorted(t, [m.t_card + 0.05 for m in bus.q8])
    assert np.all(hi > lo), "no truth near a sample"
    lag = np.array([(m.utime - w[a:b].min() - m.t_card * 1e6) * 1e-3
                    for m, a, b in zip(bus.q8, lo, hi)])
    p = np.percentile(lag, [5, 50, 95])
    print(f"\nlatch-to-publish delay {args}: mean {lag.mean():.3f} ms std {lag.std():.3f} ms "
          f"p5 {p[0]:.3f} median {p[1]:.3f} p95 {p[2]:.3f} min {lag.min():.3f} "
          f"max {lag.max():.3f}; overruns {c['overruns']} slips {c['slips']}")
    assert len(lag) > 1450
    return bus, p, lag


def test_delay_and_jitter_shift_sample_times():
    # Percentiles, not extremes: the host is not real-time and other builds share its cores.
    # A network: delays as drawn (uniform 15..25 ms), order not kept.
    bus, p, lag = delay_run("--set", "delay.reorder=true")
    assert 15.0 < p[0] < 18.0 and 19.0 < p[1] < 23.0
    assert np.mean((lag > 14.9) & (lag < 26.0)) > 0.85
    seqs = [m.seq for m in bus.q8]
    assert seqs != sorted(seqs)
    # A serial link: the order is kept, at the price of longer delays.
    bus, p, lag = delay_run()
    assert p[0] > 15.0 and p[1] > 20.0 and np.mean(lag < 27.0) > 0.85
    assert [m.seq for m in bus.q8] == sorted(m.seq for m in bus.q8)

    # Lockstep: the sample shows the encoders of 10 ms (two periods) before.
    base, _ = lockstep_const(20.0, 0.5)
    late, _ = lockstep_const(20.0, 0.5, "--set", "delay.mean=0.01")
    b = {m.seq: m for m in base.q8}
    for m in late.q8:
        if m.seq >= 2:
            assert abs(m.t_card - (m.seq * 0.005 - 0.01)) < 1e-9
            assert m.enc_cart == b[m.seq - 2].enc_cart


def test_push_shows_in_truth():
    bus, _ = lockstep_const(0.0, 1.0, "--set", "push.time=0.5", "--set", "push.force=20",
                            "--set", "push.duration=0.05")
    pushed = [m for m in bus.truth if m.flags & FLAG_PUSH]
    assert len(pushed) == 10 and abs(pushed[0].t - 0.5) < 1e-9
    assert all(abs(m.x[0]) < 1e-9 for m in bus.truth if m.t < 0.5)
    assert bus.truth[-1].x[0] > 0.005
    assert all(m.force == 0.0 for m in bus.truth)


def test_mass_change_and_parameter_mismatch_change_the_dynamics():
    swing = ["--set", "sim.x0_q2=2.8"]
    nominal, _ = lockstep_const(0.0, 2.0, *swing)
    changed, _ = lockstep_const(0.0, 2.0, *swing, "--set", "change.time=1.0",
                                "--set", "change.tip_mass=0.3")
    before = [m.x for m in nominal.truth if m.t < 1.0]
    assert before == [m.x for m in changed.truth if m.t < 1.0]
    diff = max(abs(a.x[1] - b.x[1]) for a, b in zip(nominal.truth, changed.truth))
    assert diff > 0.05
    assert all(m.flags & FLAG_FAULT for m in changed.truth if m.t >= 1.0)
    heavy, _ = lockstep_const(0.0, 2.0, *swing, "--set", "plant.m1=0.5", "--set", "plant.ls=0.3")
    assert max(abs(a.x[1] - b.x[1]) for a, b in zip(nominal.truth, heavy.truth)) > 0.05


def test_coulomb_friction_holds_the_cart():
    held, _ = lockstep_const(2.5, 1.0, "--set", "plant.fc=3")
    assert {m.enc_cart for m in held.q8} == {0}
    slides, _ = lockstep_const(6.0, 1.0, "--set", "plant.fc=3")
    assert slides.truth[-1].x[0] > 0.05


def test_truth_every_step_in_lockstep():
    bus, _ = lockstep_const(3.0, 0.1, "--set", "sim.truth=step")
    t = [m.t for m in bus.truth]
    assert len(t) == 101 and np.allclose(np.diff(t), 0.001)
    assert [m.seq for m in bus.truth] == list(range(101))
    assert len(bus.q8) == 20


def test_the_summary_judges_the_true_state_with_or_without_truth_messages():
    """The summary's "judge" figures are a recorder's figures of PENDULUM_TRUTH
    (pendulum_hil.figures), and the same when no truth message is sent (sim.truth = none)."""
    import types
    import pendulum_bus
    import pendulum_hil as hil

    def shake(m):  # the cart shaken to and fro, the rod swinging, an end stop reached
        return 40.0 if m.t_card < 0.6 else -30.0 * math.sin(4.0 * m.t_card)

    bus, out, rc, c = sl.run_lockstep(["--set", "judge.last=1.5"], shake, 4.0)
    assert rc == 0, out
    rec = types.SimpleNamespace(truth=bus.truth, ctrl=[])
    rec.arrays = lambda: pendulum_bus.Recorder.arrays(rec)
    f = hil.figures(rec, {"pendulum-sim": c}, build_dir=tl.build_dir())
    assert c["judge"]["samples_truth"] == c["truth_sent"] == len(bus.truth) == 801, c
    assert c["judge"]["last"] == 1.5 and f["endstop_hits"] > 0, (c["judge"], f)
    assert not hil.judge_disagreements(f, c), (hil.judge_disagreements(f, c), c["judge"])

    quiet, out, rc, c2 = sl.run_lockstep(["--set", "judge.last=1.5", "--set", "sim.truth=none"],
                                         shake, 4.0)
    assert rc == 0, out
    assert not quiet.truth and c2["truth_sent"] == 0, c2
    assert c2["judge"] == c["judge"], (c2["judge"], c["judge"])


def test_lockstep_gives_up_when_told_to():
    bus = sl.Bus()
    cmd = [sl.sim_binary(), "--lockstep", "--set", "lockstep.give_up=0.35"] + sl.summary_args()
    with tl.Proc(cmd) as p:
        bus.spin_until_exit(p, 5)
        assert p.wait(5) == 1
    c = sl.counters(cmd)
    # Given up on sample 0: no command ever came, and the summary says it failed.
    assert c["exit_status"] == 1 and c["commands"] == 0 and c["samples"] == 1, c
    n = c["republished"]
    assert 2 <= n <= 4  # every 0.1 s: 3, give or take a late wake-up
    assert [m.seq for m in bus.q8] == [0] * (n + 1)
