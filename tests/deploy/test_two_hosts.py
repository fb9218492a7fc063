"""Two hosts: pendulumd on the controller side, pendulum-sim in a second network namespace behind
a veth pair, LCM with ttl=1 over a multicast route on the veth. In lockstep the run across the
veth must be the run on loopback, bit for bit; in real time it must balance. The sample-to-force
latency across the veth is measured against loopback's."""
import json
import os
import subprocess
import time

import numpy as np
import pendulum_testlib as tl
import claims
import demo_deploy
import latency
import two_hosts

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

DURATION = 14.0  # s: the swing-up takes about 5 s, then balance


def veth_packets(dev):
    s = json.loads(subprocess.run(["ip", "-j", "-s", "link", "show", dev], capture_output=True,
                                  text=True, check=True).stdout)[0]["stats64"]
    return s["rx"]["packets"], s["tx"]["packets"]


def sim_namespace(sim):
    """The network namespace the simulator runs in, once nsenter (if any) has entered it."""
    ours = os.stat("/proc/self/ns/net").st_ino
    ns = ours
    for _ in range(100):
        try:
            ns = os.stat(f"/proc/{sim.pid}/ns/net").st_ino
        except FileNotFoundError:  # already exited (a short lockstep run)
            return None
        if ns != ours:
            break
        time.sleep(0.01)
    return ns


def run(tmp_path, plant, lockstep):
    log = str(tmp_path / "run.lcmlog")
    logger = demo_deploy.start_logger(demo_deploy.lcm_url(plant), log)
    try:
        with demo_deploy.make_run(plant, tl.build_dir(), str(tmp_path), lockstep=lockstep,
                                  duration=DURATION) as r:
            # HilRun.run(), with a look at the simulator's namespace while it is alive.
            r.start_daemon()
            time.sleep(0.3)
            r.start_sim()
            sim_netns = sim_namespace(r.sim) if plant is not None else None
            ok = r.wait_sim_time(DURATION, DURATION + 60)
            r.rec.pump(0.3)
            rc = r.stop()
            f = r.figures()
            a = r.rec.arrays()
            out = r.daemon.output()
    finally:
        demo_deploy.stop_logger(logger)
    print(json.dumps(f, indent=1))
    assert ok, out[-2000:]
    assert rc == {"pendulumd": 0, "pendulum-sim": 0}, (rc, out[-2000:])
    f["sim_netns"] = sim_netns
    f["latency"] = latency.summary(latency.sample_to_force_us(log))
    return f, a


def across_the_veth(tmp_path, lockstep):
    with two_hosts.PlantHost() as plant:
        rx0, tx0 = veth_packets(two_hosts.CONTROLLER_IF)
        f, a = run(tmp_path, plant, lockstep)
        rx1, tx1 = veth_packets(two_hosts.CONTROLLER_IF)
    assert f["sim_netns"] not in (None, os.stat("/proc/self/ns/net").st_ino), \
        "the simulator ran on our side"
    # Samples and truth came in over the veth (one each a simulator step: 1 ms in real time,
    # a control period in lockstep), the forces went out over it, one a control period.
    steps = DURATION / (0.005 if lockstep else 0.001)
    print("veth: %d packets in, %d out" % (rx1 - rx0, tx1 - tx0))
    assert rx1 - rx0 > 2 * 0.95 * steps and tx1 - tx0 > 0.95 * DURATION / 0.005, (rx1 - rx0, tx1 - tx0)
    return f, a


def assert_balanced(f, lockstep):
    # Across the veth the run is the one on loopback: the same claims (tests/claims.json).
    claims.check_run("lockstep/nominal" if lockstep else "realtime/nominal", f,
                     wall_clock=not lockstep)
    assert f["msgs_malformed"] == 0, f


def report(name, v, l):
    print("%s sample-to-force latency us: veth p50 %.0f p99 %.0f max %.0f (n %d); "
          "loopback p50 %.0f p99 %.0f max %.0f (n %d)"
          % (name, v["p50_us"], v["p99_us"], v["max_us"], v["n"],
             l["p50_us"], l["p99_us"], l["max_us"], l["n"]))


def test_lockstep_across_the_veth_is_the_loopback_run(tmp_path):
    loop, a_loop = run(tmp_path / "loopback", None, lockstep=True)
    veth, a_veth = across_the_veth(tmp_path / "veth", lockstep=True)
    assert_balanced(veth, lockstep=True)
    for k in ("t", "q1", "q2", "force"):
        assert np.array_equal(a_veth[k], a_loop[k]), k
    v, l = veth["latency"], loop["latency"]
    report("lockstep", v, l)
    # In lockstep every sample is answered, at once: the latency is the transfer there and
    # back plus the compute. Measured here: veth p50 77 us against loopback's 58 us, and 42
    # against 12 (which core each side ran on moves loopback's): the veth adds tens of us.
    # The pairs come from the test's recorder, which a lockstep run does not wait for: on a
    # loaded host it lost 14 of 2800 (the truth above was whole and equal, so the runs were).
    assert min(v["n"], l["n"]) > 0.99 * DURATION / 0.005, (v, l)
    assert v["p50_us"] < l["p50_us"] + 150, (v, l)


def test_realtime_across_the_veth_balances(tmp_path):
    loop, _ = run(tmp_path / "loopback", None, lockstep=False)
    veth, _ = across_the_veth(tmp_path / "veth", lockstep=False)
    v, l = veth["latency"], loop["latency"]
    report("real time", v, l)
    assert_balanced(veth, lockstep=False)
    # Upright at the end is the check; a host stall of 10 ms and more (this machine under load:
    # "no Q8 sample for 10 ms", on loopback alike) may have cost a second swing-up.
    assert veth["faults"] == 0, veth
    # One answer a control period, each to the newest sample: the latency is the daemon's
    # sampling phase under the simulator's 1 ms sample period plus transfer and compute. The
    # veth adds tens of microseconds: its median stays within one sample period of loopback's.
    assert v["n"] > 0.9 * DURATION / 0.005, v
    assert v["p50_us"] < l["p50_us"] + 1000, (v, l)
