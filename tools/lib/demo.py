"""The main job: the full hardware-in-the-loop run on the simulated plant, watched as it goes,
recorded to an LCM log, plotted and summed up in one summary.json. Run through tools/demo,
which sets everything up and gives this process a network namespace of its own."""
import argparse
import json
import os
import signal
import sys
import time

import demo_can
import demo_deploy
import pendulum_bus as bus
import pendulum_hil as hil
from scenarios import SCENARIOS


def stop_on_sigterm():
    """SIGTERM as Ctrl-C: the run's processes are stopped on the way out, not orphaned."""
    def handler(sig, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, handler)


def run_summary(r, rc, t_wall, ok, log_counts):
    """One object of the schema (README.md, "Results as data"): each program's own summary
    under its name, and the run's figures from the recorded truth under "run"."""
    s = {"schema": 1, "program": "tools/demo"}
    s.update(r.summaries())
    f = r.figures()
    run = {k: v for k, v in f.items()
           if k not in hil.DAEMON_COUNTERS + ("mode", "reason", "latency_us", "compute_us")}
    run.update({"ok": ok, "exit_status": rc, "wall_seconds": t_wall, "sim_seconds": r.sim_time(),
                "recorded": log_counts})
    sent = s.get("pendulum-sim", {}).get("truth_sent")
    # The log is whole when it holds every truth message the simulator sent.
    run["log_complete"] = sent is not None and log_counts.get("PENDULUM_TRUTH") == sent
    # The simulator's own figures from its true state (its summary's "judge", what a campaign
    # is judged by) against those of the recording: where both exist they agree.
    if "pendulum-sim" in s:
        run["judge_disagreements"] = hil.judge_disagreements(f, s["pendulum-sim"])
    s["run"] = run
    return s


def print_figures(s):
    f, d = s["run"], s.get("pendulumd", {})
    print("[demo] figures (from the simulator's true state):")
    st = f.get("swingup_time")
    print(f"  swing-up time          {st:.2f} s" if st is not None else "  swing-up time          never")
    print(f"  rms angle, last 5 s    {f.get('rms_angle_last', float('nan')):.4f} rad")
    print(f"  rms cart, last 5 s     {f.get('rms_cart_last', float('nan')) * 1000:.1f} mm")
    print(f"  rms force, last 5 s    {f.get('rms_force_last', float('nan')):.2f} N")
    print(f"  max |cart|, max |F|    {f.get('max_abs_cart', float('nan')):.3f} m, "
          f"{f.get('max_abs_force', float('nan')):.1f} N")
    if d:
        print(f"  swing-ups, faults      {d['swingups']}, {d['faults']}")
        for name, key in (("wake-up latency", "latency_us"), ("compute", "compute_us")):
            t = d[key]
            if t["n"]:
                print(f"  pendulumd {name + ' us:':21s} min {t['min']:.0f} mean {t['mean']:.1f} "
                      f"p99 {t['p99']:.0f} max {t['max']:.0f}")
        for name, key in (("sample to force", "sample_to_force_us"),
                          ("sample age at use", "sample_age_us")):
            t = d.get(key)
            if t and t["n"]:
                print(f"  pendulumd {name + ' us:':21s} p50 {t['p50']:.0f} p99 {t['p99']:.0f} "
                      f"max {t['max']:.0f} (SWINGUP and BALANCE)")
        parts = d.get("compute_parts_us")
        if parts and d["compute_us"]["n"]:
            print("  pendulumd compute parts mean us: " +
                  " ".join(f"{k} {v['mean']:.1f}" for k, v in parts.items()) +
                  f" (control {d['control_mean_us']:.1f}, not control {d['non_control_mean_us']:.1f})")
        print(f"  pendulumd loop thread  {d['loop_allocations']} heap allocations, "
              f"{d['loop_page_faults']} page faults after start")
    sent = s.get("pendulum-sim", {}).get("truth_sent")
    print(f"  log                    {f['recorded'].get('PENDULUM_TRUTH', 0)} of {sent} truth "
          f"messages recorded")


def main():
    p = argparse.ArgumentParser(prog="tools/demo", description=__doc__)
    p.add_argument("--duration", type=float, default=None,
                   help="simulated seconds (default: the scenario's, 20 for most)")
    p.add_argument("--lockstep", action="store_true",
                   help="deterministic, faster than real time (default: real time, SCHED_FIFO)")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="nominal",
                   help="plant scenario (default nominal)")
    p.add_argument("--set", dest="ctl_sets", action="append", default=[],
                   metavar="S.K=V", help="a pendulumd setting (repeatable)")
    p.add_argument("--sim-set", dest="sim_sets", action="append", default=[],
                   metavar="S.K=V", help="a pendulum-sim setting (repeatable)")
    p.add_argument("--drive", choices=("can", "lcm"), default="lcm",
                   help="the force's way to the cart: can (pendulum-canbridge and the simulator's "
                        "CiA 402 drive on vcan0; tools/demo runs it in a guest kernel where the "
                        "host has no SocketCAN) or lcm (the Q8's analog output)")
    demo_deploy.add_options(p)
    p.add_argument("--build", required=True)
    p.add_argument("--out", help="run folder (default: RUNS/<date-time>)")
    p.add_argument("--runs", help="where the default run folder goes")
    a = p.parse_args()
    if not a.out and not a.runs:
        p.error("--out or --runs is needed")
    out = a.out or os.path.join(a.runs, time.strftime("%Y%m%d-%H%M%S"))
    stop_on_sigterm()
    sc = SCENARIOS[a.scenario]
    if a.paper:
        a.out = out
        a.duration = a.duration or sc.duration
        a.sim_sets = sc.sim_sets + a.sim_sets
        a.ctl_sets = sc.ctl_sets + a.ctl_sets
        return demo_deploy.paper(a)

    # One host: loopback multicast here; --two-hosts: the simulator behind a veth pair as well
    # (and with --drive can, the drive's CAN bus as a vxcan pair between the two sides).
    plant = demo_deploy.setup_network(a)
    os.makedirs(out, exist_ok=True)
    log = os.path.join(out, "run.lcmlog")
    mode = "lockstep" if a.lockstep else "real time"
    bridge = None
    if a.drive == "can":
        sets = demo_can.sim_sets(a.lockstep)
        a.sim_sets = sets + a.sim_sets
        a.ctl_sets = demo_can.ctl_sets(a.lockstep) + a.ctl_sets
        print("[demo] drive link: " + demo_can.describe(plant is not None), flush=True)
        if plant is None:
            bridge = demo_can.start_bridge(a.build, out, a.lockstep)
        else:
            import two_hosts
            plant.add_can_link()
            a.sim_sets = a.sim_sets + ["can.interface=" + two_hosts.PLANT_CAN]
            bridge = demo_can.start_bridge(a.build, out, a.lockstep, two_hosts.CONTROLLER_CAN,
                                           two_hosts.LCM_URL)
    else:
        print("[demo] drive link: LCM (PENDULUM_FORCE read by the simulator as the Q8's analog "
              "output; --drive can for the CAN link)", flush=True)
    if plant is None:
        run = hil.HilRun.scenario(a.build, out, sc, lockstep=a.lockstep, duration=a.duration,
                                  sim_sets=a.sim_sets, ctl_sets=a.ctl_sets, log_path=log)
    else:
        import two_hosts
        run = two_hosts.TwoHostRun(a.build, out, plant, lockstep=a.lockstep,
                                   duration=sc.duration if a.duration is None else a.duration,
                                   sim_sets=sc.sim_sets + a.sim_sets,
                                   ctl_sets=sc.ctl_sets + a.ctl_sets, log_path=log)
    with run as r:
        where = demo_deploy.where(plant)
        if a.drive == "can":
            where += ", the drive link on CAN"
        print(f"[demo] {r.duration:g} s, {mode}, scenario {a.scenario}: pendulum-sim and "
              f"pendulumd {where}, recording {os.path.relpath(log)}", flush=True)
        t_wall = time.monotonic()
        ok = r.run(progress=hil.progress_line, wall_timeout=r.duration + 60)
        t_wall = time.monotonic() - t_wall
        rc = r.stop()
        if bridge is not None:
            rc["pendulum-canbridge"] = bridge.stop()
        counts = dict(r.rec.counts)
        r.rec.close()
        s = run_summary(r, rc, t_wall, ok, counts)
        s["run"]["drive"] = a.drive
        if bridge is not None:
            s["run"]["drive_link"] = demo_can.drive_figures(r.rec)
    if plant is not None:
        plant.close()
    path = os.path.join(out, "summary.json")
    with open(path + ".tmp", "w") as fh:
        json.dump(s, fh, indent=1)
    os.replace(path + ".tmp", path)

    print(f"[demo] {s['run']['sim_seconds']:.1f} simulated seconds in {t_wall:.1f} s of wall time")
    print_figures(s)
    if bridge is not None:
        demo_can.print_figures(s["run"]["drive_link"])
    # The sample-to-force latency from the log (PENDULUM_Q8 utime to the PENDULUM_FORCE that
    # answers it), into the same summary.
    s["run"]["sample_to_force_us"] = demo_deploy.report_latency(log)
    with open(path + ".tmp", "w") as fh:
        json.dump(s, fh, indent=1)
    os.replace(path + ".tmp", path)
    png = None
    try:
        import plot_run
        png = plot_run.plot(log, os.path.join(out, "run.png"), f"pendulumd, {mode}, {a.scenario}")
        plot_run.plot_paper_kinds(log, png)
    except SystemExit as e:
        print(f"[demo] no plot: {e}")
    print(f"[demo] log {os.path.relpath(log)}  plot {os.path.relpath(png) if png else '-'}  "
          f"summary {os.path.relpath(path)}")
    good = ok and rc.get("pendulumd") == 0 and s["run"].get("upright_at_end")
    good = good and rc.get("pendulum-canbridge", 0) == 0
    print("[demo] " + ("balanced at the end: OK" if good else "NOT balanced at the end"))
    if not s["run"]["log_complete"]:
        print("[demo] the log is missing messages the simulator sent")
        good = False
    elif s["run"].get("judge_disagreements"):
        print("[demo] the simulator's own figures (its summary) differ from the recording's: " +
              ", ".join(f"{k} {a} against {b}" for k, a, b in s["run"]["judge_disagreements"]))
        good = False
    return 0 if good else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("[demo] interrupted: the run's processes are stopped", file=sys.stderr)
        sys.exit(130)
