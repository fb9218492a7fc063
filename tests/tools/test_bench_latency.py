"""tools/bench-latency as a benchmark of the run (label bench): the real processes in real time in
this test's private namespace, cyclictest beside them. It prints the figures and keeps them in
build/latency-figures.json; it does not fail on the host's noise. What it asserts holds on any
host: the run controlled the plant, every figure is there, and the daemon's own sample-to-force
figure agrees with the one made from the recorded log (two implementations of one measure)."""
import json
import os
import shutil

import pytest
import pendulum_testlib as tl
import bench_latency

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

DURATION = 10.0


@pytest.mark.skipif(not shutil.which("cyclictest"), reason="missing: cyclictest (package rt-tests)")
def test_bench_latency_reports(tmp_path):
    f = bench_latency.one_run(tl.build_dir(), str(tmp_path), DURATION, [],
                              bench_latency.SIM_PRIORITY)
    bench_latency.print_run("in phase", f)
    with open(os.path.join(tl.build_dir(), "latency-figures.json"), "w") as fh:
        json.dump(f, fh, indent=1)
    assert f["ok"], f
    d, lg = f["pendulumd"], f["log_sample_to_force_us"]
    s2f = d["sample_to_force_us"]
    # A swing-up and balance: one answered sample a period, most of the run.
    assert s2f["n"] > 0.5 * DURATION / 0.005, d
    # One latency per age, but for a command replaced by a newer one before the
    # sender (stalled) took it.
    assert 0 <= d["sample_age_us"]["n"] - s2f["n"] <= d["forces_superseded"], d
    assert f["cyclictest_us"] and f["cyclictest_us"]["cycles"] > 0.5 * DURATION / 0.005, f
    # The loop locked onto the card's samples (50 samples that fit its prediction).
    assert d["phase_locks"] >= 1 and abs(d["card_period"] - 0.001) < 1e-5, d
    assert set(d["compute_parts_us"]) == {"take", "decode", "estimate", "reference", "jacobians",
                                          "solve", "publish", "other"}, d
    # The daemon stamps and measures each force as it sends it; the log sees the same stamps.
    # Its figure is the upper edge of a 1 us bin; a datagram the recorder lost moves the log's
    # quantiles by a sample or so.
    assert abs(lg["n"] - s2f["n"]) <= 0.01 * s2f["n"], (lg, s2f)
    assert abs(lg["p50_us"] - s2f["p50"]) <= 5, (lg, s2f)
    assert lg["max_us"] <= s2f["max"] + 1, (lg, s2f)
