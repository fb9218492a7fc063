"""Measures how cleanly the force reaches the cart over CAN against over LCM, in real time, with
only the drive path differing (issue 22): runs alternating --drive lcm and --drive can, each a
swing-up from hanging and a few seconds of balance, the daemon sending its status every period
(status.rate=200, as tools/demo --paper does) so that the reference force u0 is known for each
period. Prints one JSON line per run and a summary line (the medians and their ratios):
  start_rms_n     rms of the applied force (PENDULUM_TRUTH.force) minus u0 over the first
                  second of the swing-up (u0 held from each status's t_sample)
  steps_per_s     applied-force steps above 1 N between consecutive truth samples, per second
                  of balance (from 1 s after BALANCE to the end)

Run it inside the guest kernel, from the checkout:
    tools/guest run -- .venv/bin/python tests/can/measure_chatter.py --build BUILD [--runs 3]
"""
import argparse
import json
import os
import statistics
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "lib"), os.path.join(HERE, "..", "..", "tools", "lib")]

import demo_can  # noqa: E402
import pendulum_hil as hil  # noqa: E402

STEP_N = 1.0


def figures(rec):
    """start_rms_n, steps_per_s and what they came from, of one run's record."""
    ctrl = [m for m in rec.ctrl if m.t_sample > 0]
    swing = [m for m in ctrl if m.mode == hil.MODES["SWINGUP"]]
    bal = [m for m in ctrl if m.mode == hil.MODES["BALANCE"]]
    out = {"swingup": bool(swing), "balance": bool(bal)}
    if not swing or not rec.truth:
        return out
    t_card = np.array([m.t_sample for m in ctrl])
    u0 = np.array([m.u_ref if m.mode == hil.MODES["SWINGUP"] else np.nan for m in ctrl])
    t = np.array([m.t for m in rec.truth])
    f = np.array([m.force for m in rec.truth])
    t0 = swing[0].t_sample
    sel = (t >= t0) & (t < t0 + 1.0)
    idx = np.searchsorted(t_card, t[sel], side="right") - 1
    ok = idx >= 0
    d = f[sel][ok] - u0[idx[ok]]
    d = d[~np.isnan(d)]
    out["start_rms_n"] = float(np.sqrt(np.mean(d * d))) if len(d) else None
    out["start_samples"] = int(len(d))
    if bal:
        b0 = bal[0].t_sample + 1.0
        sel = t >= b0
        if sel.sum() > 10:
            steps = int(np.sum(np.abs(np.diff(f[sel])) > STEP_N))
            out["balance_s"] = float(t[sel][-1] - b0)
            out["steps_per_s"] = steps / out["balance_s"]
            out["balance_rms_n"] = float(np.sqrt(np.mean(f[sel] ** 2)))
    return out


def one_run(tl, logdir, drive, duration, extra_sim=()):
    from test_can_guest import bridge_proc, nice_threads
    sim_sets = demo_can.sim_sets(False)
    if drive == "lcm":
        sim_sets = [s for s in sim_sets if s != "drive.source=can"]
    sim_sets += list(extra_sim)
    ctl_sets = demo_can.ctl_sets(False) + ["status.rate=200"]
    if drive == "lcm":
        # No drive link, no drive status to wait for (tools/demo --drive lcm sets none).
        ctl_sets = [s for s in ctl_sets if not s.startswith("supervisor.drive_timeout=")]
    b = bridge_proc(logdir, *demo_can.bridge_sets(False)) if drive == "can" else None
    try:
        with hil.HilRun(tl.build_dir(), logdir, lockstep=False, duration=duration,
                        sim_sets=sim_sets, ctl_sets=ctl_sets,
                        log_path=os.path.join(logdir, "run.lcmlog")) as r:
            nice_threads(10)
            ok = r.run(wall_timeout=duration + 30)
            r.stop()
            res = {"drive": drive, "finished": ok}
            res.update(figures(r.rec))
            s = r.summaries().get("pendulumd", {})
            res["overruns"] = s.get("loop", {}).get("overruns") if isinstance(s, dict) else None
            nice_threads(0)
            return res
    finally:
        if b:
            b.stop()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--build", required=True)
    p.add_argument("--out", default=None)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--duration", type=float, default=9.0)
    p.add_argument("--only", choices=("lcm", "can"), default=None)
    p.add_argument("--sim-set", action="append", default=[], metavar="S.K=V",
                   help="a simulator setting for both kinds of run (repeatable)")
    a = p.parse_args()
    sys.path.insert(0, os.path.join(a.build, "python"))
    os.environ["PENDULUM_BUILD_DIR"] = a.build
    import pendulum_testlib as tl
    out = a.out or os.path.join(a.build, "chatter-measured")
    res = {"lcm": [], "can": []}
    for i in range(a.runs):
        for drive in ("lcm", "can"):
            if a.only and drive != a.only:
                continue
            logdir = os.path.join(out, "%s-%d" % (drive, i))
            os.makedirs(logdir, exist_ok=True)
            r = one_run(tl, logdir, drive, a.duration, a.sim_set)
            print(json.dumps(r), flush=True)
            res[drive].append(r)

    def med(drive, key):
        v = [r[key] for r in res[drive] if r.get(key) is not None]
        return statistics.median(v) if v else None
    summary = {k: {d: med(d, k) for d in res} for k in ("start_rms_n", "steps_per_s")}
    for k, v in summary.items():
        if v["lcm"] and v["can"] is not None:
            v["ratio"] = v["can"] / v["lcm"]
    print(json.dumps({"summary": summary}), flush=True)


if __name__ == "__main__":
    main()
