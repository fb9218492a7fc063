"""tools/demo's deployment options: --two-hosts (the simulator in a second network namespace
behind a veth pair, LCM ttl=1) and --paper (the runs the paper's Figs. 2-7 need, and the
figures). Used by tools/lib/demo.py."""
import os

import latency
import lcm_tools
import pendulum_hil as hil

def add_options(p):
    p.add_argument("--two-hosts", action="store_true",
                   help="the simulator in a second network namespace joined by a veth pair, "
                        "LCM with ttl=1 over it, as on two machines")
    p.add_argument("--paper", action="store_true",
                   help="run each case and T of the paper's Figs. 2-7 (lockstep unless --realtime) "
                        "and draw the figures in the run folder")
    p.add_argument("--realtime", action="store_true", help="with --paper: on the wall clock")


def setup_network(a):
    """LCM-ready networking for the demo: loopback multicast, and with --two-hosts the plant's
    namespace and the veth to it (returned; None on one host). Before any LCM socket exists,
    so that every one of them joins the group on the interface the route names."""
    hil.setup_loopback_multicast()
    if not a.two_hosts:
        return None
    import two_hosts
    return two_hosts.PlantHost()


def lcm_url(plant):
    if plant is None:
        return hil.LCM_URL
    import two_hosts
    return two_hosts.LCM_URL


def make_run(plant, build, out, **kw):
    if plant is None:
        return hil.HilRun(build, out, **kw)
    import two_hosts
    return two_hosts.TwoHostRun(build, out, plant, **kw)


def where(plant):
    if plant is None:
        return "on LCM (private network namespace)"
    import two_hosts
    return (f"on two hosts: pendulumd at {two_hosts.CONTROLLER_ADDR}, pendulum-sim at "
            f"{two_hosts.PLANT_ADDR} behind a veth pair, LCM ttl=1")


def report_latency(log):
    s = latency.summary(latency.sample_to_force_us(log))
    if s["n"]:
        print(f"  sample-to-force us     p50 {s['p50_us']:.0f} p99 {s['p99_us']:.0f} "
              f"max {s['max_us']:.0f} ({s['n']} answered samples, PENDULUM_Q8 to PENDULUM_FORCE utime)")
    return s


start_logger = lcm_tools.start_logger
stop_logger = lcm_tools.stop_logger


def paper(a):
    """Each (case, T) of the paper's figures, recorded and drawn; then Figs. 2-7."""
    import plot_paper
    import plot_run
    plant = setup_network(a)
    try:
        logs, good = [], True
        lockstep = not a.realtime
        for case, t_ms in plot_paper.PAPER_RUNS:
            name = f"case{case}-T{t_ms}"
            out = os.path.join(a.out, name)
            os.makedirs(out, exist_ok=True)
            log = os.path.join(out, "run.lcmlog")
            # The reference at every control period, so that the dashed curves are the whole one.
            ctl_sets = [f"mpc.case={case}", f"mpc.T={t_ms / 1000:g}", "status.rate=200"] + a.ctl_sets
            print(f"[demo] {name}: {a.duration:g} s, {'lockstep' if lockstep else 'real time'}, "
                  f"{where(plant)}, recording {os.path.relpath(log)}", flush=True)
            logger = start_logger(lcm_url(plant), log)
            try:
                with make_run(plant, a.build, out, lockstep=lockstep, duration=a.duration,
                              sim_sets=a.sim_sets, ctl_sets=ctl_sets) as r:
                    # Lockstep's pace is the host's: on a loaded one 10 s took over 70 s.
                    ok = r.run(wall_timeout=(600 if lockstep else a.duration + 60))
                    rc = r.stop()
                    f = r.figures()
            finally:
                stop_logger(logger)
            st = f.get("swingup_time")
            print(f"  swing-up {st:.2f} s, rms angle last 5 s {f.get('rms_angle_last', float('nan')):.4f} rad, "
                  f"rms cart {f.get('rms_cart_last', float('nan')) * 1000:.1f} mm"
                  if st is not None else "  never swung up")
            this = ok and rc.get("pendulumd") == 0 and bool(f.get("upright_at_end"))
            if not this:
                print(f"  NOT balanced: reached the end {ok}, exit statuses {rc}, upright at the "
                      f"end {f.get('upright_at_end')}, {f.get('samples_truth')} truths recorded")
            good = good and this
            overview = plot_run.plot(log, os.path.join(out, "run.png"), f"pendulumd, {name}")
            plot_paper.run_figures(log, out, "run")
            print(f"  plots {os.path.relpath(overview)} and run-force/-angle/-cart.png")
            logs.append(log)
        for d in plot_paper.paper_figures(logs, a.out):
            print(f"[demo] {os.path.relpath(d['file'])}  {d['title']}")
    finally:
        if plant is not None:
            plant.close()
    print("[demo] " + ("every run balanced at the end: OK" if good else "NOT every run balanced"))
    return 0 if good else 1
