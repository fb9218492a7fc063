"""The foreign-force attack's figure against any build (README.md, "One commander"): the simulator
and the daemon balance, then another process (bus_attacker.py) sends 40 N force commands of its
own source for ATTACK_S seconds (default 3): 200 a second in real time, or one for every sample
in lockstep. Prints the largest |angle| and |cart| from PENDULUM_TRUTH during the attack as JSON.
In a private network namespace; run as root.

  python tests/lib/measure_foreign_forces.py BUILD_DIR TYPES_DIR [lockstep]

TYPES_DIR is that build's generated Python types (BUILD_DIR/python), so that an older build is
measured with its own types."""
import json, os, subprocess, sys, tempfile, time
bd, types = sys.argv[1], sys.argv[2]
lockstep = len(sys.argv) > 3 and sys.argv[3] == "lockstep"
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [types, HERE, os.path.join(HERE, "..", "..", "tools", "lib")]
import numpy as np
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum_bus import wrap
from pendulum import ctrl_status_t
tl.enter_private_netns()
out = tempfile.mkdtemp(prefix="pendulum-foreign-")
r = hil.HilRun(bd, out, lockstep=lockstep, duration=600.0 if lockstep else 60.0)
with r:
    r.start()
    ok = r.wait_until(lambda: r.rec.ctrl and r.rec.ctrl[-1].mode == ctrl_status_t.MODE_BALANCE, 20.0)
    r.rec.pump(2.0)
    t0 = r.sim_time()
    env = dict(os.environ, PYTHONPATH=types + ":" + os.environ.get("PYTHONPATH", ""))
    how = ["--answer", "--rate", "100000"] if lockstep else ["--rate", "200"]
    atk = subprocess.Popen([sys.executable, os.path.join(HERE, "bus_attacker.py"), "forces",
                            "--force", "40", "--seconds", os.environ.get("ATTACK_S", "3"),
                            "--url", tl.LCM_URL] + how,
                           stdout=subprocess.PIPE, text=True, env=env)
    r.rec.pump(float(os.environ.get("ATTACK_S", "3")) + 0.5)
    lines = atk.communicate(timeout=10)[0].splitlines()
    t1 = r.sim_time()
    a = r.rec.arrays()
    sel = (a["t"] >= t0) & (a["t"] <= t1)
    rc = r.stop()
    print(json.dumps({"balanced_before": bool(ok), "attack_from": t0, "to": t1,
                      "max_angle": float(np.max(np.abs(wrap(a["q2"][sel])))),
                      "max_cart": float(np.max(np.abs(a["q1"][sel]))),
                      "endstop_flags": int(np.count_nonzero(a["flags"][sel] & 3)),
                      "attacker": json.loads(lines[-1]), "rc": rc,
                      "sim": (r.summaries().get("pendulum-sim") or {}).get("commands_foreign"),
                      "modes": r.rec.mode_history()[-400:]}, indent=1))
