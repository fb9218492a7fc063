"""The main job: the full hardware-in-the-loop run on the simulated plant, watched as it goes,
recorded to an LCM log, plotted and summed up in one summary.json. Run through tools/demo,
which sets everything up and gives this process a network namespace of its own."""
import argparse
import json
import os
import signal
import subprocess
import sys
import time

import demo_can
import demo_deploy
import demo_join
import demo_web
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
           if k not in hil.DAEMON_COUNTERS + hil.DISTURBANCE +
           ("mode", "reason", "latency_us", "compute_us")}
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
    print(f"  rms cart, last 5 s     {f.get('rms_cart_last', float('nan')) * 1000:.1f} mm "
          f"(mean {f.get('mean_cart_last', float('nan')) * 1000:+.1f} mm)")
    print(f"  rms force, last 5 s    {f.get('rms_force_last', float('nan')):.2f} N")
    print(f"  max |cart|, max |F|    {f.get('max_abs_cart', float('nan')):.3f} m, "
          f"{f.get('max_abs_force', float('nan')):.1f} N")
    if d:
        print(f"  swing-ups, faults      {d['swingups']}, {d['faults']}")
        if "dist_friction" in d:
            print(f"  learned at the end     bias {d['dist_bias']:+.2f} N, cart friction "
                  f"{d['dist_friction']:.2f} N")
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
    p.add_argument("--web", action="store_true",
                   help="the live web view (pendulum-web) of the run, and its recording after it")
    p.add_argument("--web-port", type=int, default=0, metavar="PORT",
                   help="the web view's port (default: a free one, printed)")
    p.add_argument("--web-hold", type=float, default=-1, metavar="S",
                   help="with --web: serve the recorded run S seconds after the run (default: "
                        "until Ctrl-C; 0: end with the run)")
    p.add_argument("--serve-run", metavar="DIR", help=argparse.SUPPRESS)
    p.add_argument("--build", required=True)
    p.add_argument("--out", help="run folder (default: RUNS/<date-time>)")
    p.add_argument("--runs", help="where the default run folder goes")
    a = p.parse_args()
    stop_on_sigterm()
    if a.serve_run:
        # tools/demo --web after a run in the guest kernel: its recording, on the host.
        return demo_web.serve_recorded(a.serve_run, a.web_hold, a.web_port)
    if not a.out and not a.runs:
        p.error("--out or --runs is needed")
    out = a.out or os.path.join(a.runs, time.strftime("%Y%m%d-%H%M%S"))
    os.makedirs(out, exist_ok=True)
    join = None
    try:
        join = joinable_bus(a, out)
        return run(a, out, join)
    finally:
        if join is not None:
            join.close()


def joinable_bus(a, out):
    """The run's bus in a named network namespace that tools/spy, tools/ctl and pendulum-web
    join with --demo; None (and why) in the guest kernel, whose namespaces the host cannot
    enter."""
    if demo_can.in_guest():
        print("[demo] this run cannot be joined from another terminal: it runs inside a "
              "user-mode-linux guest kernel (this host's kernel has no SocketCAN), whose network "
              "the host cannot enter; tools/demo --drive lcm runs one that can be joined"
              + (". --web: the recorded run is served when the guest is back" if a.web else ""),
              flush=True)
        return None
    join = demo_join.Demo(out)
    for name in join.create():
        print(f"[demo] removed the network namespace of a demo that is gone: {demo_join.PREFIX}"
              f"{name}", flush=True)
    if a.drive == "can":
        # A host with vcan of its own: the drive's bus inside the run's namespace.
        subprocess.run(["ip", "link", "add", "dev", "vcan0", "type", "vcan"], check=True)
        subprocess.run(["ip", "link", "set", "vcan0", "up"], check=True)
        os.environ["PENDULUM_IN_GUEST"] = "native"
    return join


def daemon_settings_file(a, out, sets):
    """The daemon's effective settings as this run starts it (`pendulumd --check-config`), kept
    in the run folder: what pendulum-web decodes and draws with."""
    path = os.path.join(out, "pendulumd.ini")
    args = [os.path.join(a.build, "bin", "pendulumd"), "--check-config"]
    if a.lockstep:
        args.append("--lockstep")
    for x in sets:
        args += ["--set", x]
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(r.stderr.strip() or "pendulumd --check-config failed")
    with open(path, "w") as fh:
        fh.write(r.stdout)
    return path


def key_file_of(sets):
    for x in sets:
        if x.replace(" ", "").startswith("auth.key_file="):
            return x.split("=", 1)[1].strip()
    return ""


def run(a, out, join):
    sc = SCENARIOS[a.scenario]
    if a.paper:
        a.out = out
        a.duration = a.duration or sc.duration
        a.sim_sets = sc.sim_sets + a.sim_sets
        a.ctl_sets = sc.ctl_sets + a.ctl_sets
        if join is not None:
            join.publish(lcm_url=demo_deploy.lcm_url(None), key_file=key_file_of(a.ctl_sets))
            for line in demo_join.join_lines(join.info):
                print(line, flush=True)
        return demo_deploy.paper(a)

    # One host: loopback multicast here; --two-hosts: the simulator behind a veth pair as well
    # (and with --drive can, the drive's CAN bus as a vxcan pair between the two sides).
    plant = demo_deploy.setup_network(a)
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
    web = None
    if join is not None:
        ini = daemon_settings_file(a, out, sc.ctl_sets + a.ctl_sets)
        join.publish(lcm_url=demo_deploy.lcm_url(plant), key_file=key_file_of(a.ctl_sets),
                     daemon_config=ini)
        for line in demo_join.join_lines(join.info):
            print(line, flush=True)
        if a.web:
            web = demo_web.Web(out, os.path.dirname(os.path.abspath(out)), demo=join.name,
                               port=a.web_port, preexec=join.in_host_netns(),
                               daemon_ini=ini).wait_ready()
            join.publish(web={"url": web.url, "foxglove_port": web.foxglove_port})
            demo_web.print_lines(web)
    try:
        return run_and_report(a, out, sc, plant, bridge, log, mode, join, web)
    finally:
        if web is not None:
            web.stop()


def run_and_report(a, out, sc, plant, bridge, log, mode, join, web):
    if plant is None:
        run_ = hil.HilRun.scenario(a.build, out, sc, lockstep=a.lockstep, duration=a.duration,
                                  sim_sets=a.sim_sets, ctl_sets=a.ctl_sets, log_path=log)
    else:
        import two_hosts
        run_ = two_hosts.TwoHostRun(a.build, out, plant, lockstep=a.lockstep,
                                   duration=sc.duration if a.duration is None else a.duration,
                                   sim_sets=sc.sim_sets + a.sim_sets,
                                   ctl_sets=sc.ctl_sets + a.ctl_sets, log_path=log)
    with run_ as r:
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
    # MCAP for Foxglove, converted after the run (the run itself pays nothing for it).
    mcap = write_mcap(log, path)
    if join is not None:
        # The bus is gone: nobody can join any more (the web view keeps its recording).
        join.close()
    if web is not None:
        demo_web.print_lines(web, os.path.basename(os.path.abspath(out)), recorded=True)
    s["run"]["mcap"] = mcap
    with open(path + ".tmp", "w") as fh:
        json.dump(s, fh, indent=1)
    os.replace(path + ".tmp", path)
    good = ok and rc.get("pendulumd") == 0 and s["run"].get("upright_at_end")
    good = good and rc.get("pendulum-canbridge", 0) == 0
    print("[demo] " + ("balanced at the end: OK" if good else "NOT balanced at the end"))
    if not s["run"]["log_complete"]:
        print("[demo] the log is missing messages the simulator sent")
        good = False
    elif s["run"].get("judge_disagreements"):
        print("[demo] FAILED: the simulator's own figures (its summary) differ from the "
              "recording's: " + ", ".join(f"{k} {a} against {b}"
                                          for k, a, b in s["run"]["judge_disagreements"]))
        good = False
    if web is not None:
        demo_web.hold(a.web_hold)
    return 0 if good else 1


def write_mcap(log, summary):
    """run.mcap beside run.lcmlog, summary.json attached. @return its figures, or None."""
    import lcm2mcap
    out = os.path.splitext(log)[0] + ".mcap"
    t0 = time.monotonic()

    def progress(share, n):
        print(f"[demo] converting to MCAP: {100 * share:3.0f} % ({n} messages)", flush=True)
    try:
        fig = lcm2mcap.convert(log, out, [summary], progress=progress)
    except (OSError, ValueError) as e:
        print(f"[demo] no MCAP file: {e}")
        return None
    print(f"[demo] mcap {os.path.relpath(out)}: {fig['messages']} messages on "
          f"{len(fig['channels'])} channels in {time.monotonic() - t0:.1f} s (Foxglove opens it)")
    return {"messages": fig["messages"], "channels": fig["channels"], "raw": fig["raw"]}


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("[demo] interrupted: the run's processes are stopped", file=sys.stderr)
        sys.exit(130)
