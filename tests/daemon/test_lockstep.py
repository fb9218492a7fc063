"""The real daemon against the real simulator in lockstep, as processes in a private network
namespace: deterministic closed loops from hanging at rest, with pass/fail limits on the figures
computed from the simulator's true state."""
import json
import os

import numpy as np
import pytest
import claims
import pendulum_testlib as tl
import pendulum_hil as hil
from scenarios import SCENARIOS

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)


def run(tmp_path, name="nominal", duration=None):
    with hil.HilRun.scenario(tl.build_dir(), str(tmp_path), SCENARIOS[name], lockstep=True,
                             duration=duration) as r:
        ok = r.run(wall_timeout=120)
        rc = r.stop()
        f = r.figures()
        print(json.dumps({k: v for k, v in f.items()}, indent=1))
        assert ok, "the simulation did not reach %g s:\n%s\n%s" % (
            r.duration, r.sim.output()[-2000:], r.daemon.output()[-2000:])
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, (rc, r.daemon.output()[-2000:])
        # The record is whole: every truth the simulator sent (its summary) arrived.
        sent = r.summaries()["pendulum-sim"]["truth_sent"]
        assert r.rec.counts.get("PENDULUM_TRUTH") == sent == f["samples_truth"], (
            r.rec.counts, sent)
        # The simulator's own figures (its summary, what a campaign judges by) are those of
        # the recording.
        sim = r.summaries()["pendulum-sim"]
        assert not hil.judge_disagreements(f, sim), (hil.judge_disagreements(f, sim), sim["judge"])
        return f, r.rec.arrays()


def assert_balanced(f, name):
    """Up and balanced, with the figures of tests/claims.json under "lockstep/NAME/..." (the
    README's table of figures is made from the same file)."""
    claims.check_run(f"lockstep/{name}", f)
    assert f["mode"] == "STOPPED" and f["msgs_malformed"] == 0, f
    assert hil.allocations_ok(f), f


def untold(name):
    """The plant's cart friction and force bias (N) the scenario does not tell the controller."""
    sc = SCENARIOS[name]
    plant = dict(s.split("=", 1) for s in sc.sim_sets)
    told = dict(s.split("=", 1) for s in sc.ctl_sets)
    assert "model.fc" not in told, name
    return float(plant.get("plant.fc", 0)), float(plant.get("plant.bias", 0))


@pytest.mark.parametrize("name", [n for n in SCENARIOS if n != "push"])
def test_swings_up_and_balances(tmp_path, name):
    f, _ = run(tmp_path, name)
    fc, bias = untold(name)
    print("%s: rms angle %.5f rad, rms cart %.2f mm (mean %+.2f mm), rms force %.2f N, learned "
          "friction %.3f N (plant %g N), bias %+.3f N (plant %g N)" % (
              name, f["rms_angle_last"], 1e3 * f["rms_cart_last"], 1e3 * f["mean_cart_last"],
              f["rms_force_last"], f["dist_friction"], fc, f["dist_bias"], bias))
    # Stick-slip and a force bias the controller is not told of (issue 22: within 0.002 rad,
    # 5 mm rms of the cart at 2 N, no end stop at 3 N; the cart's mean within 2 mm of the centre
    # with a bias, which its rms claim bounds): the claims hold, and the estimator found them.
    assert_balanced(f, name)
    assert f["endstop_hits"] == 0 and f["max_abs_cart"] < 0.47, f
    assert f["swingups"] == 1 and f["faults"] == 0, f
    if fc or bias:
        assert abs(f["dist_friction"] - fc) <= 0.05 * fc + 0.05, f
        assert abs(f["dist_bias"] - bias) <= 0.05 * abs(bias) + 0.05, f


def test_push_knocks_it_over_and_it_swings_up_again(tmp_path):
    # 200 N on the cart for 50 ms at t = 8 s, while balancing: more than the 40 N the
    # controller has, so the rod falls (and the cart may reach an end stop).
    f, a = run(tmp_path, "push")
    after = (a["t"] > 8.0) & (a["t"] < 12.0)
    assert np.max(np.abs(hil.wrap(a["q2"][after]))) > 1.0, "the push did not knock it over"
    assert f["swingups"] >= 2, f
    if f["endstop_hits"]:
        # Left at the end of the track with zero force, the cart was brought back to the centre.
        assert any(r.startswith("re-centring the cart") for r in f["reasons"]), f["reasons"]
    assert_balanced(f, "push")


def test_lockstep_is_deterministic(tmp_path):
    _, a1 = run(tmp_path / "1", duration=8.0)
    _, a2 = run(tmp_path / "2", duration=8.0)
    assert len(a1["t"]) == len(a2["t"]) > 1000
    for k in ("q1", "q2", "q1dot", "q2dot", "force"):
        assert np.array_equal(a1[k], a2[k]), k


def test_estimate_follows_the_true_state(tmp_path):
    """The daemon's state estimate (PENDULUM_CTRL, from encoder counts only) against the
    simulator's true state at the same sample, while it swings up and balances."""
    with hil.HilRun.scenario(tl.build_dir(), str(tmp_path), SCENARIOS["nominal"], lockstep=True,
                             duration=12.0) as r:
        assert r.run(wall_timeout=120)
        r.stop()
        truth = {round(m.t, 6): m.x for m in r.rec.truth}
        err = []
        for c in r.rec.ctrl:
            x = truth.get(round(c.t_sample, 6))
            if c.mode in (hil.MODES["SWINGUP"], hil.MODES["BALANCE"]) and x is not None:
                err.append([c.x_est[0] - x[0], float(hil.wrap(c.x_est[1] - x[1])),
                            c.x_est[2] - x[2], c.x_est[3] - x[3]])
        err = np.array(err)
        assert len(err) > 80, len(err)
        rms = np.sqrt(np.mean(err ** 2, axis=0))
        print("estimate rms error: q1 %.2g m, q2 %.2g rad, q1dot %.2g m/s, q2dot %.2g rad/s" % tuple(rms))
        # One count of the rod encoder over one period is 0.31 rad/s: the estimate must do far
        # better than differencing, and stay within a few counts in position.
        assert rms[0] < 1e-4 and rms[1] < 3e-3, rms
        assert rms[2] < 0.02 and rms[3] < 0.1, rms
