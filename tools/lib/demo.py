"""The main job: the full hardware-in-the-loop run on the simulated plant, watched as it goes,
recorded to an LCM log, plotted and summed up. Run through tools/demo, which sets everything up
and gives this process a network namespace of its own."""
import argparse
import json
import os
import sys
import time

import demo_deploy
import pendulum_hil as hil

SCENARIOS = {
    "nominal": [],
    "heavy-rod": ["plant.m1=0.432"],
    "friction": ["plant.fc=2", "plant.fc_vel=0.001"],
    "noise": ["noise.pend_std=0.003", "noise.cart_std=3e-5"],
    "push": ["push.time=10", "push.force=120", "push.duration=0.05"],
}


def main():
    p = argparse.ArgumentParser(prog="tools/demo", description=__doc__)
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    p.add_argument("--lockstep", action="store_true",
                   help="deterministic, faster than real time (default: real time, SCHED_FIFO)")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="nominal",
                   help="plant scenario (default nominal)")
    p.add_argument("--set", dest="ctl_sets", action="append", default=[],
                   metavar="S.K=V", help="a pendulumd setting (repeatable)")
    p.add_argument("--sim-set", dest="sim_sets", action="append", default=[],
                   metavar="S.K=V", help="a pendulum-sim setting (repeatable)")
    demo_deploy.add_options(p)
    p.add_argument("--build", required=True)
    p.add_argument("--out", required=True, help="run folder")
    a = p.parse_args()
    a.sim_sets = SCENARIOS[a.scenario] + a.sim_sets
    if a.paper:
        return demo_deploy.paper(a)

    plant = demo_deploy.setup_network(a)
    os.makedirs(a.out, exist_ok=True)
    log = os.path.join(a.out, "run.lcmlog")
    logger = demo_deploy.start_logger(demo_deploy.lcm_url(plant), log)
    sim_sets = a.sim_sets
    mode = "lockstep" if a.lockstep else "real time"
    print(f"[demo] {a.duration:g} s, {mode}, scenario {a.scenario}: pendulum-sim and pendulumd "
          f"{demo_deploy.where(plant)}, recording {os.path.relpath(log)}", flush=True)
    try:
        with demo_deploy.make_run(plant, a.build, a.out, lockstep=a.lockstep, duration=a.duration,
                                  sim_sets=sim_sets, ctl_sets=a.ctl_sets) as r:
            t_wall = time.monotonic()
            ok = r.run(progress=hil.progress_line, wall_timeout=a.duration + 60)
            t_wall = time.monotonic() - t_wall
            rc = r.stop()
            f = r.figures()
            daemon_out = r.daemon.output()
    finally:
        demo_deploy.stop_logger(logger)
        if plant is not None:
            plant.close()

    f["exit_status"] = rc
    f["wall_seconds"] = t_wall
    with open(os.path.join(a.out, "figures.json"), "w") as fh:
        json.dump(f, fh, indent=1)
    summary = [l for l in daemon_out.splitlines() if l.startswith("pendulumd: ") and
               ("latency" in l or "compute" in l or "periods" in l or "loop thread" in l)]
    print(f"[demo] {r.sim_time():.1f} simulated seconds in {t_wall:.1f} s of wall time")
    print("[demo] figures (from the simulator's true state):")
    st = f.get("swingup_time")
    print(f"  swing-up time          {st:.2f} s" if st is not None else "  swing-up time          never")
    print(f"  rms angle, last 5 s    {f.get('rms_angle_last', float('nan')):.4f} rad")
    print(f"  rms cart, last 5 s     {f.get('rms_cart_last', float('nan')) * 1000:.1f} mm")
    print(f"  max |cart|, max |F|    {f.get('max_abs_cart', float('nan')):.3f} m, "
          f"{f.get('max_abs_force', float('nan')):.1f} N")
    print(f"  swing-ups, faults      {f.get('swingups')}, {f.get('faults')}")
    for l in summary[-4:]:
        print("  " + l)
    demo_deploy.report_latency(log)
    png = None
    try:
        import plot_run
        png = plot_run.plot(log, os.path.join(a.out, "run.png"),
                            f"pendulumd, {mode}, {a.scenario}")
        plot_run.plot_paper_kinds(log, png)
    except SystemExit as e:
        print(f"[demo] no plot: {e}")
    print(f"[demo] log {os.path.relpath(log)}  plot {os.path.relpath(png) if png else '-'}  "
          f"figures {os.path.relpath(os.path.join(a.out, 'figures.json'))}")
    good = ok and rc.get("pendulumd") == 0 and f.get("upright_at_end")
    print("[demo] " + ("balanced at the end: OK" if good else "NOT balanced at the end"))
    return 0 if good else 1


if __name__ == "__main__":
    sys.exit(main())
