"""Control quality on a plant that is not nominal, in lockstep, as processes in a private
network namespace: cart Coulomb friction with stick-slip, the force chatter from encoder
quantisation and noise, and identification of a mismatched plant from an excitation run.
The limits are the figures the controller was built to (issue "Control quality on a real
rig"): over the last 5 s of 20 s, from the simulator's true state."""
import json
import os
import subprocess
import sys

import pytest
import pendulum_testlib as tl
import pendulum_hil as hil

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

DURATION = 20.0
NOISE = ["noise.pend_std=0.006", "noise.cart_std=3e-5"]


def run_once(tmp_path, sim_sets, ctl_sets, duration, label):
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=True, duration=duration,
                    sim_sets=sim_sets, ctl_sets=ctl_sets) as r:
        ok = r.run(wall_timeout=120)
        rc = r.stop()
        f = r.figures()
        print("%-24s rms angle %.4f rad, rms cart %.1f mm, rms force %.2f N, max |cart| %.3f m, "
              "end-stop hits %d, faults %s, swing-up %s s, truth to %.2f s" % (
                  label, f["rms_angle_last"], 1000 * f["rms_cart_last"], f["rms_force_last"],
                  f["max_abs_cart"], f["endstop_hits"], f.get("faults"), f["swingup_time"],
                  f["t_end"]))
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, (rc, r.daemon.output()[-2000:])
        assert f["mode"] == "STOPPED" and f["msgs_malformed"] == 0, f
        return ok, f, r.daemon.output()


def run(tmp_path, sim_sets=(), ctl_sets=(), duration=DURATION, label=""):
    """One lockstep run, its figures from the simulator's truth over the last 5 s. On a loaded
    host the Python recorder can fall behind the lockstep pair and lose the end of the truth
    (UDP), which says nothing of the control: then the run is made once more."""
    for attempt in (1, 2):
        ok, f, out = run_once(tmp_path / ("run%d" % attempt), sim_sets, ctl_sets, duration, label)
        # The wait can also time out on the wall clock with the truth all there.
        if ok or f.get("t_end", 0.0) >= duration - 0.05:
            return f
        print("%s: truth recorded to %.2f s of %g s only" % (label, f["t_end"], duration))
    raise AssertionError("the simulation did not reach %g s:\n%s" % (duration, out[-2000:]))


def assert_up(f):
    assert f["swingup_time"] is not None and f["swingup_time"] < 8.0, f
    assert f["upright_at_end"], f
    assert f["endstop_hits"] == 0 and f["max_abs_cart"] < 0.47, f
    assert f["swingups"] == 1 and f["faults"] == 0, f


@pytest.mark.parametrize("case", [3, 4])
def test_stick_slip_2N(tmp_path, case):
    # Before: 0.0086 rad and 30 mm rms (case 3), 0.016 rad (case 4).
    f = run(tmp_path, ["plant.fc=2"], ["model.fc=2", "mpc.case=%d" % case], label="2 N case %d" % case)
    assert_up(f)
    assert f["rms_angle_last"] <= 0.002, f
    assert f["rms_cart_last"] <= 0.005, f


@pytest.mark.parametrize("case", [3, 4])
def test_stick_slip_3N(tmp_path, case):
    f = run(tmp_path, ["plant.fc=3"], ["model.fc=3", "mpc.case=%d" % case], label="3 N case %d" % case)
    assert_up(f)
    assert f["rms_angle_last"] < 0.01, f


def test_model_friction_on_a_frictionless_plant_stays_stable(tmp_path):
    # Before: the gains jumped several-fold, the cart hit the end stop, SAFE, four swing-ups.
    f = run(tmp_path, [], ["model.fc=3"], label="model fc 3, plant 0")
    assert_up(f)
    assert f["rms_angle_last"] < 0.02, f


def test_force_rms_nominal(tmp_path):
    # Before: 1.51 N rms.
    f = run(tmp_path, label="nominal")
    assert_up(f)
    assert f["rms_force_last"] <= 1.0, f
    assert f["rms_angle_last"] <= 0.002, f


def test_force_rms_noisy_encoders(tmp_path):
    # Before: 10.5 N rms. The estimator is not told the noise: it learns it.
    f = run(tmp_path, NOISE, label="noisy encoders")
    assert_up(f)
    assert f["rms_force_last"] <= 5.0, f
    assert f["rms_angle_last"] <= 0.006, f


# The plant changed by 10-30 % from Table 2, with 2 N of stick-slip friction.
MISMATCH = {"m0": 4.6, "m1": 0.432, "ls": 0.406, "theta": 0.0139, "fr": 13.0, "c": 0.00174,
            "fc": 2.0}


def tool(name):
    return os.path.join(tl.source_dir(), "tools", name)


def test_identification_of_a_mismatched_plant(tmp_path):
    p = MISMATCH
    true = {"M": p["m0"] + p["m1"], "ml": p["m1"] * p["ls"],
            "J": p["theta"] + p["m1"] * p["ls"] ** 2, "fr": p["fr"], "c": p["c"], "fc": p["fc"]}
    plant = ["plant.%s=%g" % kv for kv in p.items()]
    log = str(tmp_path / "excite.lcmlog")
    env = dict(os.environ, LCM_DEFAULT_URL=hil.LCM_URL)
    sim = hil.Process("pendulum-sim", [tl.binary("pendulum-sim"), "--set", "sim.mode=lockstep",
                                       "--set", "sim.duration=140"] +
                      sum([["--set", s] for s in plant], []), str(tmp_path), env)
    try:
        subprocess.run([tool("excite"), "--out", log], env=env, check=True,
                       timeout=300)
    finally:
        sim.stop()
    out = subprocess.run([tool("identify"), log], env=env, check=True, capture_output=True,
                         text=True, timeout=120).stdout
    print(out)
    sys.path.insert(0, os.path.join(tl.source_dir(), "tools", "lib"))
    import identify
    fit, sd, info = identify.identify(log)
    assert info["max_cart"] < 0.4 and info["max_swing"] < 1.5, info  # safe, rod hanging
    for k, v in true.items():
        err = fit[k] / v - 1
        print("%-3s fitted %.5g +- %.2g, true %.5g, error %+.2f %%" % (k, fit[k], sd[k], v, 100 * err))
        assert abs(err) <= (0.10 if k == "fc" else 0.03), (k, fit[k], v)

    block = [l for l in out.splitlines() if "=" in l and not l.startswith(";")]
    fitted_sets = ["model." + l.replace(" ", "") for l in block]
    true_sets = ["model.%s=%g" % kv for kv in p.items()]
    f_fit = run(tmp_path / "fitted", plant, fitted_sets, label="fitted [model]")
    f_true = run(tmp_path / "true", plant, true_sets, label="true [model]")
    assert_up(f_fit)
    assert_up(f_true)
    # As well as with the true values: within 20 % of the same figures (or 0.2 mrad, 0.5 mm).
    assert f_fit["rms_angle_last"] <= 1.2 * f_true["rms_angle_last"] + 2e-4, (f_fit, f_true)
    assert f_fit["rms_cart_last"] <= 1.2 * f_true["rms_cart_last"] + 5e-4, (f_fit, f_true)
