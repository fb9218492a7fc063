"""Where the daemon starts from, in lockstep, as processes in a private network namespace: a rod
near upright is caught without a swing-up, a swinging or falling rod is swung up without waiting
for rest, and power-on homing finds the cart's zero at an end stop from either side before the
first swing-up. The modes come from the daemon's force commands (one a period, each naming its
sample); the plant's figures from the simulator's true state."""
import numpy as np
import pytest
import pendulum_testlib as tl
import pendulum_hil as hil

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

M = hil.MODES
PEND_NOISE = ["noise.pend_std=0.01"]
# supervisor.start_delay (0.05 s) and the first period after it: when motion must have begun.
START_BY = 0.06


def mode_changes(rec):
    """[(card time, mode)] at each change of the mode the daemon's force commands carry."""
    t_of = {seq: t for _, seq, t in rec.q8}
    out = []
    for _, m in rec.force:
        t = t_of.get(m.sample_seq)
        if t is not None and (not out or out[-1][1] != m.mode):
            out.append((t, m.mode))
    return out


def first(changes, mode):
    return next((t for t, m in changes if m == mode), None)


def run(tmp_path, sim_sets=(), ctl_sets=(), duration=20.0, label=""):
    """One lockstep run; made once more if the Python recorder lost the end of the truth (UDP,
    a loaded host), which says nothing of the daemon."""
    for attempt in (1, 2):
        with hil.HilRun(tl.build_dir(), str(tmp_path / ("run%d" % attempt)), lockstep=True,
                        duration=duration, sim_sets=sim_sets, ctl_sets=ctl_sets) as r:
            ok = r.run(wall_timeout=120)
            rc = r.stop()
            f = r.figures()
            a = r.rec.arrays()
            ch = mode_changes(r.rec)
            out = r.daemon.output()
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, (rc, out[-2000:])
        assert f["mode"] == "STOPPED" and f["msgs_malformed"] == 0, f
        if ok or f.get("t_end", 0.0) >= duration - 0.05:
            print("%-34s modes %s" % (label, ", ".join("%s %.3f s" % (hil.mode_name(m), t)
                                                        for t, m in ch)))
            print("%-34s swing-up %s s, rms angle %.4f rad, rms cart %.1f mm (last 5 s), "
                  "max |cart| %.3f m, end-stop contact periods %d, swing-ups %d, faults %d" % (
                      label, f["swingup_time"], f["rms_angle_last"], 1000 * f["rms_cart_last"],
                      f["max_abs_cart"], f["endstop_hits"], f["swingups"], f["faults"]))
            return f, a, ch
        print("%s: truth recorded to %.2f s of %g s only" % (label, f["t_end"], duration))
    raise AssertionError("the simulation did not reach %g s:\n%s" % (duration, out[-2000:]))


def upright_from(a, t0):
    """The largest |rod angle| from t0 on, rad."""
    return float(np.max(np.abs(hil.wrap(a["q2"][a["t"] >= t0]))))


# The force limit of the homing move (homing.force) and one count of the Q8's 16-bit analog
# output over +-10 V at 5 N/V (1.5 mN), which the simulator's force is quantised to.
HOMING_FORCE_MAX = 10.0 + 50.0 / 32768


def assert_balanced_centred(f, a):
    assert f["upright_at_end"], f
    # Centred where the daemon's zero is: the true cart's mean over the last 5 s shows how far
    # that zero is off the real centre (measured 0.1-0.3 mm; 3 mm would be a stall detected 3 mm
    # short of the stop).
    tail = a["t"] >= a["t"][-1] - 5.0
    mean = float(np.mean(a["q1"][tail]))
    print("mean cart over the last 5 s %.2f mm" % (1000 * mean))
    assert abs(mean) < 0.003, mean


# Balanced within 1 s: from then on the rod stays this close to upright, rad. Measured 0.0105
# (the catch brings the rod from 0.05 rad to within 0.011 by 1 s, 0.002 by 2 s) and 0.019 with
# the rod noise (its own 0.0074 rad rms): about 2x.
@pytest.mark.parametrize("sets,label,limit", [
    ([], "0.05 rad at rest", 0.02),
    (PEND_NOISE, "0.05 rad at rest, rod noise 0.01", 0.04)])
def test_near_upright_is_caught_without_a_swing_up(tmp_path, sets, label, limit):
    # Before: zero force for the whole run, the rod fell and swung (WAITING for rest).
    f, a, ch = run(tmp_path, ["sim.x0_q2=0.05"] + sets, label=label)
    assert ch[0][1] == M["WAITING"] and ch[1][1] == M["BALANCE"], ch
    assert ch[1][0] <= START_BY, ch
    assert f["swingups"] == 0 and f["faults"] == 0 and len(ch) == 3, (f, ch)  # then STOPPED
    worst = upright_from(a, 1.0)
    print("%-34s max |angle| after 1 s %.4f rad" % (label, worst))
    assert worst < limit
    assert f["endstop_hits"] == 0 and f["max_abs_cart"] < 0.2, f
    assert f["upright_at_end"], f


@pytest.mark.parametrize("x0,label", [
    (["sim.x0_q2dot=3"], "hanging, 3 rad/s"),
    (["sim.x0_q2dot=3"] + PEND_NOISE, "hanging, 3 rad/s, rod noise 0.01"),
    # Fallen: outside the balance region, falling fast: swung up from the swing it is in.
    (["sim.x0_q2=0.8", "sim.x0_q2dot=2"], "falling from 0.8 rad at 2 rad/s"),
    (["sim.x0_q2=-1.5", "sim.x0_q2dot=-4"], "falling from -1.5 rad at -4 rad/s"),
    # Just outside the balance region, falling away (before: "no feasible reference: timeout",
    # SAFE once, then up from the swing after the settle time).
    (["sim.x0_q2=0.1", "sim.x0_q2dot=1"], "0.1 rad, falling away at 1 rad/s"),
    (["sim.x0_q2=-0.1", "sim.x0_q2dot=-1"], "-0.1 rad, falling away at -1 rad/s"),
])
def test_a_swinging_rod_is_swung_up_without_a_rest_wait(tmp_path, x0, label):
    # Before (hanging, 3 rad/s): the swing-up began after 28.9 s of waiting for rest.
    f, a, ch = run(tmp_path, x0, label=label)
    assert ch[1][1] == M["SWINGUP"] and ch[1][0] <= START_BY, ch
    assert f["swingup_time"] is not None and f["swingup_time"] < 8.0, f
    assert f["swingups"] == 1 and f["faults"] == 0, f
    assert f["endstop_hits"] == 0 and f["max_abs_cart"] < 0.47, f
    assert f["upright_at_end"], f


FRICTION_3N = (["plant.fc=3"], ["model.fc=3"])


@pytest.mark.parametrize("x0,side,sets,extra", [
    (-0.4, "left", ([], []), ""), (0.4, "left", ([], []), ""), (0.4, "right", ([], []), ""),
    (-0.4, "left", (PEND_NOISE, []), " (rod noise)"),
    # The homing move feeds the model's friction forward: it keeps its speed and gets back to
    # the centre through 3 N of stick-slip.
    (0.4, "left", FRICTION_3N, " (3 N stick-slip)")])
def test_homing_at_power_on_then_up_and_centred(tmp_path, x0, side, sets, extra):
    label = "homing %s from %+.1f m%s" % (side, x0, extra)
    # The card's zero is where the cart stood at power-on, x0 off the centre: without homing
    # the track limits would be x0 off too.
    f, a, ch = run(tmp_path, ["sim.x0_q1=%g" % x0] + sets[0], ["homing.mode=%s" % side] + sets[1],
                   duration=30.0, label=label)
    modes = [m for _, m in ch]
    assert modes[:4] == [M["WAITING"], M["HOMING"], M["WAITING"], M["SWINGUP"]], ch
    t_homed = ch[2][0]
    # The move reached the stop of its side (inelastic, at track.half_length + margin, 0.55 m)
    # and pushed it with no more than homing.force (10 N).
    during = (a["t"] >= ch[1][0]) & (a["t"] < t_homed)
    stop = (a["flags"] & 3) != 0
    sign = -1 if side == "left" else 1
    assert np.any(stop & during) and np.all(sign * a["q1"][stop & during] > 0.5), ch
    assert np.max(np.abs(a["force"][during])) <= HOMING_FORCE_MAX
    # Slow: at most twice homing.speed (0.2 m/s), the move's own cut.
    assert np.max(np.abs(a["q1dot"][during])) < 0.4
    after = a["t"] >= t_homed
    print("%-34s homed at %.2f s, end-stop contact periods after it %d, max |cart| after %.3f m"
          % (label, t_homed, int(np.count_nonzero(stop & after)),
             float(np.max(np.abs(a["q1"][after])))))
    assert not np.any(stop & after)
    # Back at the centre in true position: the zero is the real one.
    assert abs(a["q1"][np.searchsorted(a["t"], t_homed)]) < 0.01
    assert f["swingups"] == 1 and f["faults"] == 0, f
    assert f["swingup_time"] is not None and f["swingup_time"] < t_homed + 8.0, f
    assert np.max(np.abs(a["q1"][after])) < 0.47
    assert_balanced_centred(f, a)


def test_homing_that_finds_no_stop_in_time_ends_in_safe(tmp_path):
    # End stops 1.55 m out, where the daemon is told 0.55: at homing.speed (0.2 m/s) 6 s cover
    # 1.2 m.
    f, a, ch = run(tmp_path, ["track.half_length=1.5"], ["homing.mode=left", "homing.timeout=6"],
                   duration=7.0, label="homing, no stop within 6 s")
    # SAFE with the reason; after settle_time (0.5 s) its recovery is the homing again.
    assert [m for _, m in ch][:4] == [M["WAITING"], M["HOMING"], M["SAFE"], M["HOMING"]], ch
    t_safe = ch[2][0]
    assert 6.0 <= t_safe - ch[1][0] <= 6.0 + 0.01, ch
    assert any(r.startswith("homing: no end stop within 6.0 s") for r in f["reasons"]), f
    assert f["swingups"] == 0 and f["faults"] == 1 and f["endstop_hits"] == 0, f
    assert np.max(np.abs(a["force"])) <= HOMING_FORCE_MAX
    # Zero force in SAFE.
    in_safe = (a["t"] > t_safe + 0.01) & (a["t"] < ch[3][0])
    assert np.any(in_safe) and np.all(a["force"][in_safe] == 0.0)
