"""tools/bench-campaign as a benchmark (label bench): one 20 s run through pendulum-pair and
through tools/demo, and campaigns on a LocalCluster of 1 and of 2 workers side by side. It
prints the figures and keeps them in build/campaign-figures.json; it does not fail on the
host's speed. What it asserts holds on any host: every run ran and every figure is there."""
import json
import os

import pytest
import pendulum_testlib as tl
import bench_campaign


@pytest.mark.skipif(not tl.can_make_netns(), reason="missing: netns (root and ip)")
def test_bench_campaign_reports():
    f = bench_campaign.measure(tl.build_dir(), runs=12, rounds=2, pair_n=5)
    with open(os.path.join(tl.build_dir(), "campaign-figures.json"), "w") as fh:
        json.dump(f, fh, indent=1)
    assert f["demo"]["exit"] == 0, f["demo"]
    assert f["pair"]["control_s"] > 0 and f["pair"]["wall_s"] >= f["pair"]["control_s"], f["pair"]
    assert [c["runs"] for c in f["campaigns"]] == [12, 24, 12, 24], f["campaigns"]
    assert f["runs_per_s_1"] > 0 and f["runs_per_s_2"] > 0 and f["scaling"] > 0, f
