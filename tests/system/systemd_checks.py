"""pendulumd's unit under a real systemd, checked from inside one guest boot.

Run by tests/system/test_systemd_unit.py as
`tools/guest run --systemd -- python systemd_checks.py OUTDIR` (this script is the oneshot unit
that ends the boot). It installs the daemon, its configuration, its unit and the networkd files
into the guest's overlay root as README.md says a user does, starts them, pokes them and writes
every observation into OUTDIR/systemd-checks.json for the host side to assert on. It asserts
nothing itself: a step that fails is recorded and the next one still runs where it can.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

SRC = os.environ.get("PENDULUM_SOURCE_DIR") or os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", ".."))
BUILD = os.environ.get("PENDULUM_BUILD_DIR") or os.path.join(SRC, "build")
UNITS = os.path.join(SRC, "daemon", "systemd")
SUBSCRIBER = r"""
import json, sys, lcm
from pendulum import force_cmd_t
lc = lcm.LCM("udpm://239.255.76.67:7667?ttl=0")
out = open(sys.argv[1], "w", buffering=1)
def on(ch, data):
    m = force_cmd_t.decode(data)
    out.write(json.dumps([m.utime, m.seq, m.force, m.enable, m.mode]) + "\n")
lc.subscribe("PENDULUM_FORCE", on).set_queue_capacity(10000)
while True:
    lc.handle_timeout(100)
"""
CAP_NAMES = {14: "CAP_IPC_LOCK", 23: "CAP_SYS_NICE"}


def sh(*args, timeout=60):
    return subprocess.run(args, capture_output=True, text=True, timeout=timeout)


def show(*props, unit="pendulumd.service"):
    r = sh("systemctl", "show", unit, *("-p" + p for p in props))
    return dict(l.split("=", 1) for l in r.stdout.splitlines() if "=" in l)


def wait_until(fn, timeout, step=0.1):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = fn()
        if v:
            return v
        time.sleep(step)
    return fn()


def install():
    """As README.md, "As a systemd service", into the overlay root."""
    shutil.copy2(os.path.join(BUILD, "bin", "pendulumd"), "/usr/local/bin/pendulumd")
    os.makedirs("/etc/pendulum", exist_ok=True)
    shutil.copy(os.path.join(SRC, "daemon", "pendulumd.ini"), "/etc/pendulum/pendulumd.ini")
    shutil.copy(os.path.join(UNITS, "pendulumd.service"), "/etc/systemd/system/")
    for f in os.listdir(UNITS):
        if f.endswith((".network", ".netdev")):
            shutil.copy(os.path.join(UNITS, f), "/etc/systemd/network/")
    sh("systemctl", "daemon-reload")


def network():
    """networkd from the project's files: the lo route and vcan0."""
    t0 = time.monotonic()
    sh("systemctl", "restart", "systemd-networkd")

    def ready():
        route = sh("ip", "route", "show", "table", "all", "239.0.0.0/8").stdout.strip()
        vcan = sh("ip", "-d", "-br", "link", "show", "vcan0").stdout.strip()
        return (route, vcan) if route and "UP" in vcan else None
    got = wait_until(ready, 20)
    route = sh("ip", "route", "show", "table", "all", "239.0.0.0/8").stdout.strip()
    lo = sh("ip", "-br", "link", "show", "lo").stdout.strip()
    vcan = sh("ip", "-d", "link", "show", "vcan0").stdout.strip()
    return {"seconds": round(time.monotonic() - t0, 2), "ready": bool(got), "route": route,
            "lo": lo, "vcan0": vcan, "vcan0_is_vcan": "vcan" in vcan.split(),
            "networkctl": sh("networkctl", "list", "--no-legend").stdout.strip()}


def proc_status(pid):
    f = {}
    for line in open(f"/proc/{pid}/status"):
        k, _, v = line.partition(":")
        f[k] = v.strip()
    caps = {}
    for k in ("CapInh", "CapPrm", "CapEff", "CapBnd", "CapAmb"):
        bits = int(f[k], 16)
        caps[k] = sorted(CAP_NAMES.get(b, f"cap{b}") for b in range(64) if bits >> b & 1)
    policies = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        stat = open(f"/proc/{pid}/task/{tid}/stat").read()
        policies.add(int(stat.rsplit(")", 1)[1].split()[38]))  # field 41: policy
    uid = int(f["Uid"].split()[0])
    return {"uid": uid, "gid": int(f["Gid"].split()[0]),
            # A dynamic user has no line in /etc/passwd; nss-systemd (where set up) names it.
            "in_etc_passwd": any(l.split(":")[2] == str(uid) for l in open("/etc/passwd")),
            "user": sh("getent", "passwd", str(uid)).stdout.split(":")[0],
            "unit_user": show("User")["User"],
            "no_new_privs": f.get("NoNewPrivs"), "caps": caps,
            "sched_fifo_threads": 1 in policies}


def main_pid():
    return int(show("MainPID").get("MainPID", "0"))


def running_with_new_pid(old):
    def f():
        s = show("ActiveState", "SubState", "MainPID")
        pid = int(s.get("MainPID", "0"))
        return pid if s.get("SubState") == "running" and pid not in (0, old) else None
    return f


def forces(path):
    try:
        return [json.loads(l) for l in open(path) if l.endswith("\n")]
    except FileNotFoundError:
        return []


def run(out_dir, res):
    install()
    res["network"] = network()
    # The plant beside it: the simulator as a transient unit of its own (root, no firewall).
    sh("systemd-run", "--unit=pendulum-sim", "--quiet", os.path.join(BUILD, "bin", "pendulum-sim"))
    force_log = os.path.join(out_dir, "forces.jsonl")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([os.path.join(BUILD, "python"), env.get("PYTHONPATH", "")])
    sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, force_log], env=env)

    t0 = time.monotonic()
    r = sh("systemctl", "start", "pendulumd", timeout=90)
    res["start"] = {"seconds": round(time.monotonic() - t0, 2), "rc": r.returncode,
                    **show("Type", "ActiveState", "SubState", "NRestarts", "StatusText")}
    pid = main_pid()
    time.sleep(1)  # the loop thread switches to SCHED_FIFO once it runs
    res["process"] = proc_status(pid) if pid else {}

    # Fed: the unit's watchdog stamp moves on and nothing restarts over 2.5 watchdog intervals.
    w0 = show("WatchdogTimestampMonotonic")["WatchdogTimestampMonotonic"]
    time.sleep(5)
    s = show("WatchdogTimestampMonotonic", "SubState", "NRestarts", "MainPID", "StatusText")
    n_force = len(forces(force_log))
    res["fed"] = {"stamp_moved": s["WatchdogTimestampMonotonic"] != w0, "substate": s["SubState"],
                  "nrestarts": int(s["NRestarts"]), "same_pid": int(s["MainPID"]) == pid,
                  "status_text": s["StatusText"], "forces_so_far": n_force,
                  "nonzero_forces": sum(1 for f in forces(force_log) if f[2] != 0.0)}

    # Stopped while it controls; then started again for the rest.
    res["stop"] = stop(force_log)
    sh("systemctl", "start", "pendulumd", timeout=90)
    pid = main_pid()

    # Frozen: the watchdog fires and Restart= brings it back.
    n0, wall0 = int(show("NRestarts")["NRestarts"]), time.time()
    t0 = time.monotonic()
    if pid:
        os.kill(pid, signal.SIGSTOP)
    new = wait_until(running_with_new_pid(pid), 40)
    res["frozen"] = {"seconds_to_new_pid": round(time.monotonic() - t0, 2), "new_pid": new or 0,
                     "restarts": int(show("NRestarts")["NRestarts"]) - n0,
                     "journal_watchdog": "Watchdog timeout" in sh(
                         "journalctl", "-u", "pendulumd", "-o", "cat", "--no-pager",
                         "--since", f"@{wall0:.3f}").stdout}

    # Killed: Restart= brings it back.
    pid = new or main_pid()
    n0 = int(show("NRestarts")["NRestarts"])
    t0 = time.monotonic()
    if pid:
        os.kill(pid, signal.SIGKILL)
    new = wait_until(running_with_new_pid(pid), 30)
    res["killed"] = {"seconds_to_new_pid": round(time.monotonic() - t0, 2), "new_pid": new or 0,
                     "restarts": int(show("NRestarts")["NRestarts"]) - n0}

    res["final_stop"] = stop(force_log)
    sub.terminate()
    sub.wait()


def stop(force_log):
    """SIGTERM: the daemon's zero force goes out last and it exits 0, not by SIGKILL."""
    before = len(forces(force_log))
    time.sleep(1)
    fs = forces(force_log)
    nonzero_before = sum(1 for f in fs[before:] if f[2] != 0.0)
    n_before = len(fs)
    stop_wall = time.time()
    t0 = time.monotonic()
    sh("systemctl", "stop", "pendulumd", timeout=30)
    stop_s = time.monotonic() - t0
    time.sleep(1)  # anything sent after the last command would arrive by now
    fs = forces(force_log)
    s = show("ActiveState", "Result")
    journal = sh("journalctl", "-u", "pendulumd", "-o", "cat", "--no-pager",
                 "--since", f"@{stop_wall:.3f}").stdout
    return {"seconds": round(stop_s, 2), **s, "journal": journal.splitlines(),
            "sigkill": "SIGKILL" in journal or "timed out" in journal,
            "nonzero_in_second_before": nonzero_before, "after_stop": len(fs) - n_before,
            "last": fs[-1] if fs else None}


def main():
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    res = {"pid1": open("/proc/1/comm").read().strip(),
           "systemd": sh("systemctl", "--version").stdout.split("\n")[0]}
    t0 = time.monotonic()
    try:
        run(out_dir, res)
    except Exception as e:
        res["error"] = f"{type(e).__name__}: {e}"
    res["seconds"] = round(time.monotonic() - t0, 1)
    res["journal"] = sh("journalctl", "-u", "pendulumd", "-u", "systemd-networkd", "-o",
                        "short-monotonic", "--no-pager").stdout.splitlines()[-60:]
    with open(os.path.join(out_dir, "systemd-checks.json.tmp"), "w") as f:
        json.dump(res, f, indent=1)
    os.replace(os.path.join(out_dir, "systemd-checks.json.tmp"),
               os.path.join(out_dir, "systemd-checks.json"))
    print(json.dumps({k: v for k, v in res.items() if k != "journal"}, indent=1))


if __name__ == "__main__":
    main()
