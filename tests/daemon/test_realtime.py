"""Real time, as deployed: the daemon (SCHED_FIFO 50) and the simulator as processes in a private
network namespace, 20 s from hanging at rest, with cyclictest beside it at the same priority and
period on the same machine at the same time, so the loop's timing is judged against what this
machine can do at all (it is not a real-time kernel). Also: SIGTERM mid-run."""
import json
import os
import re
import shutil
import signal
import subprocess

import numpy as np
import pytest
import pendulum_testlib as tl
import pendulum_hil as hil
import claims
from scenarios import DURATION, SCENARIOS
PRIORITY = 50
PERIOD_US = 5000


from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)


def cyclictest_figures(text):
    """min, mean, p99 and max latency (us) from cyclictest's histogram output."""
    hist = [(int(a), int(b)) for a, b in re.findall(r"^(\d+)\s+(\d+)\s*$", text, re.M)]
    n = sum(c for _, c in hist)
    assert n > 0, text[-2000:]
    acc, p99 = 0, None
    for us, c in hist:
        acc += c
        if p99 is None and acc >= 0.99 * n:
            p99 = us + 1
    mx = int(re.search(r"# Max Latencies: (\d+)", text).group(1))
    mn = int(re.search(r"# Min Latencies: (\d+)", text).group(1))
    avg = int(re.search(r"# Avg Latencies: (\d+)", text).group(1))
    return {"min_us": mn, "mean_us": avg, "p99_us": p99, "max_us": mx, "cycles": n}


def timing(figure):
    """A timing of the daemon's summary under the names cyclictest's figures have."""
    return {k + "_us": figure[k] for k in ("min", "mean", "p50", "p99", "max")}


@pytest.mark.skipif(not shutil.which("cyclictest"), reason="missing: cyclictest (package rt-tests)")
def test_realtime_run_beside_cyclictest(tmp_path):
    cyc = subprocess.Popen(["cyclictest", "-p", str(PRIORITY), "-i", str(PERIOD_US), "-m", "-q",
                            "--default-system", "-D", "%ds" % int(DURATION + 2), "-h", "20000"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=DURATION,
                        ctl_sets=["loop.priority=%d" % PRIORITY]) as r:
            ok = r.run(wall_timeout=DURATION + 30)
            rc = r.stop()
            f = r.figures()
            out = r.daemon.output()
    finally:
        cyc_out, _ = cyc.communicate(timeout=60)
    assert ok and rc["pendulumd"] == 0, out[-3000:]
    lat, comp = timing(f["latency_us"]), timing(f["compute_us"])
    cy = cyclictest_figures(cyc_out)
    report = {"daemon_latency_us": lat, "daemon_compute_us": comp, "cyclictest_latency_us": cy,
              "latency_p99_ratio_daemon_to_cyclictest": lat["p99_us"] / max(cy["p99_us"], 1),
              "figures": f}
    print(json.dumps(report, indent=1))
    with open(os.path.join(tl.build_dir(), "realtime-figures.json"), "w") as fh:
        json.dump(report, fh, indent=1)

    assert "SCHED_FIFO" not in out or "refused" not in out, out[-2000:]
    claims.check_run("realtime/nominal", f, wall_clock=True)
    # Measured, not assumed: the loop thread neither allocates nor faults after start.
    assert hil.allocations_ok(f), f
    if os.environ.get("PENDULUM_SANITIZE") != "ON":
        # (ASan's shadow memory is paged in as the loop first touches it: not the loop's doing.)
        assert f["loop_page_faults"] == 0, f
    # Periods the loop could not run: a loop too slow for its period overruns all the time; a
    # stall of this VM costs one per 5 ms of it (0.6 % of a 20 s run for the 130 ms seen).
    assert f["overruns"] <= 0.02 * f["periods"], f
    # The loop sleeps to absolute deadlines like cyclictest does; beside it, on the same cores
    # at the same priority, it must not be much later than cyclictest is.
    assert lat["p99_us"] <= max(4 * cy["p99_us"], cy["p99_us"] + 500), report
    if os.environ.get("PENDULUM_SANITIZE") != "ON":  # ASan makes the work several times slower
        assert comp["p99_us"] < 0.5 * PERIOD_US, report


def test_sigterm_mid_run_sends_zero_last(tmp_path):
    target_before = tl.cpu_latency_target_us()
    # Held at 0 by something else already, the checks of the daemon's request below could not fail.
    assert target_before > 0, f"something else holds the CPU latency target at {target_before} us"
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start()
        assert r.wait_sim_time(7.0, 30), r.daemon.output()[-2000:]
        # While it runs in real time the daemon holds the CPUs awake (loop.cpu_latency = 0).
        assert tl.cpu_latency_target_us() == 0, r.daemon.output()[-2000:]
        nonzero_before = sum(1 for _, m in r.rec.force if m.force != 0.0)
        assert nonzero_before > 100, "the daemon was not controlling before SIGTERM"
        r.daemon.signal(signal.SIGTERM)
        rc = r.daemon.p.wait(timeout=5)
        r.rec.pump(0.3)
        assert rc == 0, r.daemon.output()[-2000:]
        d = r.summaries()["pendulumd"]
        assert d["exit_status"] == 0 and d["mode_name"] == "STOPPED", d
        assert d["cpu_latency_held_us"] == 0, d
        # Its exit gives the request back.
        assert tl.cpu_latency_target_us() == target_before
        last = r.rec.force[-1][1]
        assert last.force == 0.0 and last.enable == 0, last
        assert last.mode == hil.MODES["STOPPED"]
        # The last status says so too, with the whole run's timing.
        assert r.rec.ctrl[-1].mode == hil.MODES["STOPPED"]
        assert r.rec.ctrl[-1].latency_max_us == pytest.approx(d["latency_us"]["max"], rel=1e-9)
        # The simulator applies it: the truth shows zero force after the daemon's exit.
        assert r.rec.truth[-1].force == 0.0
        r.sim.stop()


@pytest.mark.parametrize("name", ["heavy-rod", "friction", "noise", "push"])
def test_realtime_scenarios(tmp_path, name):
    """The lockstep scenarios again on the wall clock, where timing is real."""
    with hil.HilRun.scenario(tl.build_dir(), str(tmp_path), SCENARIOS[name]) as r:
        ok = r.run(wall_timeout=r.duration + 30)
        rc = r.stop()
        f = r.figures()
        print(name, json.dumps(f))
        assert ok and rc["pendulumd"] == 0, r.daemon.output()[-2000:]
    claims.check_run(f"realtime/{name}", f, wall_clock=True)
    assert hil.allocations_ok(f), f
    if name.startswith("push"):
        assert f["swingups"] >= 2, f
    else:
        assert f["swingups"] == 1 and f["endstop_hits"] == 0, f
