"""pendulum-mpc bench as a benchmark of CI (label bench): the online work of one period (N
Jacobians along the swing-up reference and the solve, cases 3 and 4, dense and structured) on
this host, printed and kept in build/mpc-figures.json. It does not fail on the host's speed; it
asserts what holds on any host: every solve along the reference succeeded and the figures are
there. tools/bench-mpc adds the QP peers."""
import json
import os
import shutil
import subprocess

import pendulum_testlib as tl


def test_bench_mpc_reports():
    cmd = [tl.binary("pendulum-mpc"), "bench", "--runs", "5000", "--warmup", "500",
           "--lambda", "0.1"]
    # One core, as the figures of the README and the issue were measured.
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", str(max(os.sched_getaffinity(0)))] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    with open(os.path.join(tl.build_dir(), "mpc-figures.json"), "w") as fh:
        json.dump(d, fh, indent=1)
    print("\ncase solver      kernel  online us (Jacobians + solve) p99    solve with dU")
    for x in d["results"]:
        print("%4d %-11s %-7s %8.2f (%.2f + %.2f) %8.2f %8.2f"
              % (x["case"], x["solver"], x["kernel"], x["online_median_us"], x["ltv_median_us"],
                 x["solve_median_us"], x["online_p99_us"], x["solve_dU_median_us"]))
    for c, v in d["dense_over_structured"].items():
        print("case %s: dense over structured %.1fx online, %.1fx solve" % (c, v["online"], v["solve"]))
    assert d["reference"]["status"] == "ok", d["reference"]
    assert {(x["case"], x["solver"]) for x in d["results"]} == {
        (c, s) for c in (3, 4) for s in ("dense", "structured")}
    for x in d["results"]:
        assert 0 < x["ltv_median_us"] and 0 < x["solve_median_us"] <= x["online_p99_us"], x
