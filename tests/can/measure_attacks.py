"""Measures what other nodes on the drive's bus do to a balancing rod, for any build of the
programs (tests/lib/can_attacks.py says what is measured): each attack in a run of its own, the
daemon balancing in real time over CAN, no reset after it. Prints one JSON line per attack.

Run it inside the guest kernel, from the build folder of the build to measure:
    tools/guest run --vxcan -- .venv/bin/python tests/can/measure_attacks.py --build BUILD [--out DIR]
An older build runs with the bridge INI of its own checkout (--source) and without the bridge
settings it does not know (each is tried with --check-config; those refused are said and left
out).
It reads only the bus (candump) and PENDULUM_TRUTH and PENDULUM_EVENT, whose types every build
shares, so that an older build's bridge is measured as it is.
"""
import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "lib"), os.path.join(HERE, "..", "..", "tools", "lib")]

import can_attacks as ca  # noqa: E402
import demo_can  # noqa: E402
import pendulum_hil as hil  # noqa: E402


def known_bridge_sets(binary, ini, sets):
    """Those of `sets` the bridge takes (an older build refuses the keys it does not have)."""
    import subprocess
    ok = []
    for x in sets:
        r = subprocess.run([binary, "--config", ini, "--set", x, "--check-config"],
                           capture_output=True, text=True)
        if r.returncode == 0:
            ok.append(x)
        else:
            print(json.dumps({"left_out": x, "why": r.stderr.strip()[-200:]}), flush=True)
    return ok


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--build", required=True)
    p.add_argument("--out", default=None)
    p.add_argument("--only", default=None, help="attacks whose name contains this")
    p.add_argument("--source", default=None,
                   help="the checkout the build was made from (its bridge INI); default: this one")
    a = p.parse_args()
    sys.path.insert(0, os.path.join(a.build, "python"))
    os.environ["PENDULUM_BUILD_DIR"] = a.build
    import pendulum_testlib as tl
    import test_can_guest
    from test_can_guest import Candump, bridge_proc, nice_threads, steady
    if a.source:
        test_can_guest.INI = os.path.join(a.source, "daemon", "canbridge", "pendulum-canbridge.ini")
    known = known_bridge_sets(tl.binary("pendulum-canbridge"), test_can_guest.INI,
                              demo_can.bridge_sets(False) + ["bridge.intrusion=warn"])
    from pendulum import ctrl_event_t
    out = a.out or os.path.join(a.build, "attacks-measured")
    os.makedirs(out, exist_ok=True)
    for at in ca.ATTACKS:
        if a.only and a.only not in at.name:
            continue
        logdir = os.path.join(out, "%02d" % ca.ATTACKS.index(at))
        os.makedirs(logdir, exist_ok=True)
        bsets = [x for x in demo_can.bridge_sets(False) + (["bridge.intrusion=warn"] if at.warn else [])
                 if x in known]
        b = bridge_proc(logdir, *bsets)
        dump = Candump(logdir)
        res = {"attack": at.name}
        with hil.HilRun(tl.build_dir(), logdir, lockstep=False, duration=60.0,
                        sim_sets=demo_can.sim_sets(False), ctl_sets=demo_can.ctl_sets(False)) as r:
            try:
                r.start()
                nice_threads(10)
                events = []
                r.lc.subscribe("PENDULUM_EVENT", lambda c, d: events.append(ctrl_event_t.decode(d)))
                if not steady(r, 2.0):
                    res["error"] = "never balanced"
                else:
                    t0 = time.time()
                    sender = ca.Sender("vcan0", at)
                    r.rec.pump(at.hold + 1.0)
                    sender.stop()
                    t1 = time.time()
                    res["daemon"] = [e.reason for e in events if e.utime * 1e-6 >= t0][:2]
                r.stop()
            finally:
                nice_threads(0)
                b.stop()
                rows = dump.stop()
        if "error" not in res:
            res.update(ca.measure(at, rows, r.rec.truth, t0, t1))
            res["rod_up_at_end"] = bool(r.rec.truth and
                                        abs(float(hil.wrap(r.rec.truth[-1].x[1]))) < 0.1)
        print(json.dumps(res), flush=True)


if __name__ == "__main__":
    main()
