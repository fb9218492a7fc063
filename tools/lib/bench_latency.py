"""tools/bench-latency: the sample-to-force latency of the real processes, beside cyclictest.

pendulumd and pendulum-sim run in real time in this process's private network namespace (LCM on
loopback), a swing-up and balance of DURATION seconds, while cyclictest runs beside them at the
daemon's priority and period: the machine's own wake-up latency, to judge the loop's against.
Printed per run: the sample-to-force latency (p50, p99, max; the daemon's own figure and the one
from the recorded log), the sample age at use, the compute time and its parts, the wake-up
latency, cyclictest's p99. `--compare` runs the loop as it was first (free-running, with the CPUs
left to halt: loop.phase_lock=false, loop.cpu_latency=-1), then the defaults, side by side in one
session. It reports; it never fails on speed.
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile

import latency
import pendulum_bus as bus
import pendulum_hil as hil

PRIORITY = 50
PERIOD_US = 5000
# The card's clock is hardware on a rig: the simulator runs above the daemon so that host load
# shifts the samples less than it shifts the loop.
SIM_PRIORITY = 60
CONTROLLING = (hil.MODES["SWINGUP"], hil.MODES["BALANCE"])
BEFORE = ["loop.phase_lock=false", "loop.cpu_latency=-1"]


def cyclictest_figures(text):
    """min, mean, p99 and max latency (us) from cyclictest's histogram output (-h)."""
    hist = [(int(a), int(b)) for a, b in re.findall(r"^(\d+)\s+(\d+)\s*$", text, re.M)]
    n = sum(c for _, c in hist)
    if n == 0:
        return None
    acc, p99 = 0, None
    for us, c in hist:
        acc += c
        if p99 is None and acc >= 0.99 * n:
            p99 = us + 1
    fig = {"p99_us": p99, "cycles": n}
    for name, key in (("Min", "min_us"), ("Avg", "mean_us"), ("Max", "max_us")):
        m = re.search(r"# %s Latencies: (\d+)" % name, text)
        fig[key] = int(m.group(1)) if m else None
    return fig


def one_run(build, out, duration, ctl_sets, sim_priority):
    """One run beside cyclictest: the daemon's summary, the log's figure, cyclictest's."""
    os.makedirs(out, exist_ok=True)
    log = os.path.join(out, "run.lcmlog")
    cyc = subprocess.Popen(["cyclictest", "-p", str(PRIORITY), "-i", str(PERIOD_US), "-m", "-q",
                            "--default-system", "-D", "%ds" % int(duration + 2), "-h", "20000"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with hil.HilRun(build, out, duration=duration, log_path=log,
                        ctl_sets=["loop.priority=%d" % PRIORITY] + list(ctl_sets),
                        sim_sets=["sim.rt_priority=%d" % sim_priority]) as r:
            ok = r.run(wall_timeout=duration + 30)
            rc = r.stop()
            s = r.summaries()
    finally:
        cyc_out, _ = cyc.communicate(timeout=60)
    d = s.get("pendulumd", {})
    return {"ok": bool(ok and rc.get("pendulumd") == 0), "settings": list(ctl_sets),
            "pendulumd": d, "sim_lateness_us": s.get("pendulum-sim", {}).get("lateness_us"),
            "log_sample_to_force_us": latency.summary(latency.sample_to_force_us(log, CONTROLLING)),
            "cyclictest_us": cyclictest_figures(cyc_out)}


def fmt(t, keys=("p50", "p99", "max")):
    if not t or not t.get("n"):
        return "none"
    return " ".join("%s %.0f" % (k, t[k]) for k in keys)


def print_run(name, f):
    """The run's figures; those a daemon of an older build does not give print as "-" (the
    log's sample-to-force figure and cyclictest's are there for any build)."""
    d, cy, lg = f["pendulumd"], f["cyclictest_us"], f["log_sample_to_force_us"]
    print("[bench-latency] %s (%s)%s" % (name, " ".join(f["settings"]) or "defaults",
                                         "" if f["ok"] else "  RUN FAILED"))
    if not d:
        print("  no daemon summary")
        return
    def num(key, form="%.1f"):
        return form % d[key] if key in d else "-"
    print("  sample to force us      %s   (log: p50 %s p99 %s max %s, %s samples)"
          % (fmt(d.get("sample_to_force_us")), *(("%.0f" % lg[k]) if lg[k] is not None else "-"
                                                  for k in ("p50_us", "p99_us", "max_us")), lg["n"]))
    print("  sample age at use us    %s" % fmt(d.get("sample_age_us")))
    print("  wake-up latency us      %s" % fmt(d.get("latency_us"), ("p50", "p99", "max")))
    print("  cyclictest us           %s" % ("p99 %d max %d (%d cycles)"
                                             % (cy["p99_us"], cy["max_us"], cy["cycles"])
                                             if cy else "none"))
    comp = d.get("compute_us")
    print("  compute us              %s mean %s" % (fmt(comp), "%.1f" % comp["mean"] if comp else "-"))
    parts = d.get("compute_parts_us", {})
    print("  compute parts, mean us  " + (" ".join("%s %.1f" % (k, v["mean"]) for k, v in parts.items())
                                          or "-"))
    held = d.get("cpu_latency_held_us", -1)
    # phase_locked is the lock's state in the daemon's last snapshot, after the samples stopped.
    print("  control / not control   %s / %s us mean   phase locks %s (still locked at the "
          "end: %s), card period %s us, CPU latency held %s"
          % (num("control_mean_us"), num("non_control_mean_us"), num("phase_locks", "%d"),
             ("yes" if d["phase_locked"] else "no") if "phase_locked" in d else "-",
             "%.1f" % (d["card_period"] * 1e6) if "card_period" in d else "-",
             "at %d us" % held if held >= 0 else "no"))


def main():
    p = argparse.ArgumentParser(prog="tools/bench-latency", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--build", required=True)
    p.add_argument("--duration", type=float, default=20.0, help="seconds a run (default 20)")
    p.add_argument("--compare", action="store_true",
                   help="first the loop as it was (free-running, CPUs left to halt), then the defaults")
    p.add_argument("--set", dest="ctl_sets", action="append", default=[], metavar="S.K=V",
                   help="a pendulumd setting for every run (repeatable)")
    p.add_argument("--sim-priority", type=int, default=SIM_PRIORITY,
                   help="the simulator's SCHED_FIFO priority (default %d)" % SIM_PRIORITY)
    p.add_argument("--out", help="folder for the runs' logs and bench-latency.json")
    p.add_argument("--json", help="write the figures here too")
    a = p.parse_args()
    bus.enter_private_netns()
    out = a.out or tempfile.mkdtemp(prefix="bench-latency-")
    runs = [("as before", BEFORE + a.ctl_sets)] if a.compare else []
    runs.append(("in phase", list(a.ctl_sets)))
    figures = {}
    for i, (name, sets) in enumerate(runs):
        f = one_run(a.build, os.path.join(out, "run%d" % i), a.duration, sets, a.sim_priority)
        figures[name] = f
        print_run(name, f)
        sys.stdout.flush()
    for path in filter(None, (a.json, os.path.join(out, "bench-latency.json"))):
        with open(path, "w") as fh:
            json.dump(figures, fh, indent=1)
    print("[bench-latency] logs and figures in %s" % out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
