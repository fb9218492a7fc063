"""tools/bench-campaign: where a campaign's time goes, as figures (it never fails on speed).

- One 20 s lockstep run through pendulum-pair (what a campaign's worker runs): its wall time
  and its parts (the namespace, the daemon's start to READY=1, the lockstep run itself, the
  daemon's stop), medians of several; and one 20 s run through tools/demo's demo.py (recorded
  by Python at every truth message, plotted) for comparison.
- Runs per second of campaigns of 20 s points on a LocalCluster of 1 worker and of 2 workers,
  side by side (1, 2, 1, 2, ...), the ratio, and the engine's overhead per run: a worker's time
  per run (the campaign's wall time x workers / runs) beyond the run's own wall time.
The load average and the busiest other processes are printed with each: the host is shared.
"""
import argparse
import json
import os
import shutil
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time

import campaign_run
import campaign_spec as cs

HERE = os.path.dirname(os.path.abspath(__file__))
DURATION = 20.0


def _cpu_ticks():
    out = {}
    for pid in os.listdir("/proc"):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                st = fh.read()
        except OSError:
            continue
        name = st[st.index("(") + 1:st.rindex(")")]
        f = st[st.rindex(")") + 2:].split()
        out[pid] = (name, int(f[11]) + int(f[12]))
    return out


def host_load(window=0.5):
    """The load average and the five busiest processes over the next `window` s (their CPU
    share from /proc), for the record: the host is shared."""
    a = _cpu_ticks()
    time.sleep(window)
    b = _cpu_ticks()
    hz = os.sysconf("SC_CLK_TCK")
    busy = sorted(((t - a[p][1]) / hz / window, name) for p, (name, t) in b.items() if p in a)
    return {"loadavg": list(os.getloadavg()),
            "busiest": [f"{name} {share:.0%}" for share, name in reversed(busy[-5:]) if share > 0]}


def spec_text(n, seed):
    # From hanging, a little to either side: every run a whole swing-up and balance.
    return (f'title = "bench"\nduration = {DURATION:g}\n[random]\ncount = {n}\nseed = {seed}\n'
            '"sim.sim.x0_q2" = { uniform = [3.0, 3.2] }\n')


def pair_runs(build, n, tmp):
    """n runs of one worker's kind, one after another: medians of their parts."""
    path = os.path.join(tmp, "pair.toml")
    with open(path, "w") as fh:
        fh.write(spec_text(n, 99))
    pts = cs.Spec(path, cs.Programs(build)).points()
    rows = [campaign_run.run_point(p.as_task(), build, 120) for p in pts]
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    return {k: statistics.median(r[k] for r in rows)
            for k in ("wall_s", "setup_ms", "ready_ms", "control_s", "stop_ms")} | {"n": n}


def demo_run(build, tmp):
    """One 20 s run as tools/demo --lockstep --drive lcm runs it (its own wall time)."""
    out = os.path.join(tmp, "demo")
    t0 = time.monotonic()
    r = subprocess.run(["unshare", "--net", "--", sys.executable, os.path.join(HERE, "demo.py"),
                        "--build", build, "--out", out, "--lockstep", "--drive", "lcm",
                        "--duration", f"{DURATION:g}"], capture_output=True, text=True, timeout=300)
    wall = time.monotonic() - t0
    with open(os.path.join(out, "summary.json")) as fh:
        s = json.load(fh)
    return {"wall_s": wall, "exit": r.returncode, "run_wall_s": s["run"]["wall_seconds"]}


def campaign_rate(build, workers, n, tmp, seed):
    """A campaign of n points of 20 s on a LocalCluster of `workers`: runs/s while running (the
    table's session; the cluster's start is not in it), the engine's overhead per run."""
    out = os.path.join(tmp, f"w{workers}-{seed}")
    path = os.path.join(tmp, f"w{workers}-{seed}.toml")
    with open(path, "w") as fh:
        fh.write(spec_text(n, seed))
    load = host_load()
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, os.path.join(HERE, "campaign.py"), path, "--out", out,
                        "--build", build, "--workers", str(workers), "--no-report"],
                       capture_output=True, text=True, timeout=1200)
    whole = time.monotonic() - t0
    if r.returncode != 0:
        raise RuntimeError(f"campaign of {workers} workers failed:\n{r.stderr[-3000:]}")
    db = sqlite3.connect(os.path.join(out, "results.sqlite"))
    ran, wall, rate = db.execute("SELECT ran, wall_s, runs_per_s FROM sessions").fetchone()
    walls = [w for (w,) in db.execute("SELECT wall_s FROM results WHERE status = 'ok'")]
    db.close()
    task = statistics.median(walls)
    return {"workers": workers, "runs": ran, "wall_s": wall, "runs_per_s": rate,
            "whole_s": whole, "run_wall_p50_s": task,
            "engine_overhead_s": wall * workers / ran - task, "host": load}


def measure(build, runs=16, rounds=2, pair_n=5, log=print):
    tmp = tempfile.mkdtemp(prefix="bench-campaign-")
    try:
        f = {"duration_s": DURATION, "host_before": host_load()}
        f["pair"] = pair_runs(build, pair_n, tmp)
        log(f"one {DURATION:g} s run through pendulum-pair (median of {pair_n}): "
            f"{f['pair']['wall_s']:.3f} s wall, of which namespace {f['pair']['setup_ms']:.1f} ms, "
            f"daemon start {f['pair']['ready_ms']:.1f} ms, lockstep run {f['pair']['control_s']:.3f} s, "
            f"daemon stop {f['pair']['stop_ms']:.1f} ms")
        f["demo"] = demo_run(build, tmp)
        log(f"one {DURATION:g} s run through tools/demo (demo.py, recorded and plotted): "
            f"{f['demo']['wall_s']:.2f} s wall ({f['demo']['run_wall_s']:.2f} s of it the run)")
        f["campaigns"] = []
        for i in range(rounds):
            for w in (1, 2):
                c = campaign_rate(build, w, runs * w, tmp, seed=10 * i + w)
                f["campaigns"].append(c)
                log(f"round {i + 1}, {w} worker{'s' * (w > 1)}: {c['runs']} runs in "
                    f"{c['wall_s']:.1f} s, {c['runs_per_s']:.2f} runs/s; engine overhead "
                    f"{c['engine_overhead_s'] * 1e3:.0f} ms a run; load {c['host']['loadavg'][0]:.1f}"
                    f", busiest: {', '.join(c['host']['busiest'][:3])}")
        one = [c["runs_per_s"] for c in f["campaigns"] if c["workers"] == 1]
        two = [c["runs_per_s"] for c in f["campaigns"] if c["workers"] == 2]
        f["runs_per_s_1"] = statistics.median(one)
        f["runs_per_s_2"] = statistics.median(two)
        f["scaling"] = f["runs_per_s_2"] / f["runs_per_s_1"]
        f["engine_overhead_s"] = statistics.median(c["engine_overhead_s"] for c in f["campaigns"])
        log(f"runs of {DURATION:g} s per second: 1 worker {f['runs_per_s_1']:.2f}, 2 workers "
            f"{f['runs_per_s_2']:.2f} (x{f['scaling']:.2f}); engine overhead "
            f"{f['engine_overhead_s'] * 1e3:.0f} ms a run (medians of {rounds} rounds)")
        f["host_after"] = host_load()
        return f
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main():
    p = argparse.ArgumentParser(prog="tools/bench-campaign", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=16,
                   help="runs per worker in each campaign (default 16)")
    p.add_argument("--rounds", type=int, default=2,
                   help="rounds of a 1-worker and a 2-worker campaign, side by side (default 2)")
    p.add_argument("--json", help="write the figures there too")
    p.add_argument("--build", required=True)
    a = p.parse_args()
    f = measure(a.build, a.runs, a.rounds, log=lambda m: print("[bench-campaign] " + m,
                                                                flush=True))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(f, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
