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
import struct
import subprocess
import sys
import time

SRC = os.environ.get("PENDULUM_SOURCE_DIR") or os.path.abspath(
    os.path.join(os.path.dirname(__file__), "..", ".."))
BUILD = os.environ.get("PENDULUM_BUILD_DIR") or os.path.join(SRC, "build")
UNITS = os.path.join(SRC, "daemon", "systemd")
# One channel's messages, some fields of each, a JSON list a line:
# python -c SUBSCRIBER CHANNEL TYPE FIELD,FIELD,... FILE
SUBSCRIBER = r"""
import json, sys, lcm
import pendulum
channel, type_name, fields, path = sys.argv[1:5]
T, fields = getattr(pendulum, type_name), fields.split(",")
lc = lcm.LCM("udpm://239.255.76.67:7667?ttl=0")
out = open(path, "w", buffering=1)
def on(ch, data):
    m = T.decode(data)
    out.write(json.dumps([getattr(m, f) for f in fields]) + "\n")
lc.subscribe(channel, on).set_queue_capacity(10000)
while True:
    lc.handle_timeout(100)
"""
# force_cmd_t as the daemon sends it; drive_status_t as the bridge publishes it.
FORCE_FIELDS = ["PENDULUM_FORCE", "force_cmd_t", "utime,seq,force,enable,mode"]
DRIVE_FIELDS = ["PENDULUM_DRIVE", "drive_status_t", "utime,state,frames_tx,frames_rx,link_fault"]
CAP_NAMES = {14: "CAP_IPC_LOCK", 23: "CAP_SYS_NICE"}
# systemd's catalogue ids of "Stopping UNIT..." and "Stopped UNIT." (sd-messages.h).
UNIT_STOPPING = "de5b426a63be47a7b6ac3eaac82e2f6f"
UNIT_STOPPED = "9d1aaa27d60140bd96365438aad20286"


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


def install_bridge():
    """The CAN bridge as its unit's header says a user installs it."""
    shutil.copy2(os.path.join(BUILD, "bin", "pendulum-canbridge"), "/usr/local/bin/")
    shutil.copy(os.path.join(SRC, "daemon", "canbridge", "pendulum-canbridge.ini"),
                "/etc/pendulum/pendulum-canbridge.ini")
    shutil.copy(os.path.join(UNITS, "pendulum-canbridge.service"), "/etc/systemd/system/")
    sh("systemctl", "daemon-reload")


def install():
    """As README.md, "As a systemd service", into the overlay root."""
    shutil.copy2(os.path.join(BUILD, "bin", "pendulumd"), "/usr/local/bin/pendulumd")
    shutil.copy2(os.path.join(BUILD, "bin", "pendulum-cpu-latency"), "/usr/local/bin/")
    os.makedirs("/etc/pendulum", exist_ok=True)
    shutil.copy(os.path.join(SRC, "daemon", "pendulumd.ini"), "/etc/pendulum/pendulumd.ini")
    shutil.copy(os.path.join(UNITS, "pendulumd.service"), "/etc/systemd/system/")
    shutil.copy(os.path.join(UNITS, "pendulum-cpu-latency.service"), "/etc/systemd/system/")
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


def status_lines(pid):
    """/proc/PID/status as a dict of its fields."""
    f = {}
    for line in open(f"/proc/{pid}/status"):
        k, _, v = line.partition(":")
        f[k] = v.strip()
    return f


def proc_status(pid, unit="pendulumd.service"):
    f = status_lines(pid)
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
            "unit_user": show("User", unit=unit)["User"],
            "no_new_privs": f.get("NoNewPrivs"), "caps": caps,
            "sched_fifo_threads": 1 in policies}


def memory(pid):
    """What the process holds and what of it is locked (kB), from /proc/PID/status."""
    f = status_lines(pid)
    return {k.lower() + "_kb": int(f[k].split()[0]) for k in ("VmLck", "VmRSS", "VmSize")}


def cpu_latency():
    """The PM QoS helper's unit state and the kernel's CPU latency target now (us)."""
    try:
        with open("/dev/cpu_dma_latency", "rb") as f:
            target = struct.unpack("i", f.read(4))[0]
    except OSError as e:
        target = f"{type(e).__name__}: {e}"
    return {"helper": show("ActiveState", "SubState", unit="pendulum-cpu-latency.service"),
            "target_us": target, "device": os.path.exists("/dev/cpu_dma_latency"),
            "journal": sh("journalctl", "-u", "pendulum-cpu-latency", "-o", "cat",
                          "--no-pager").stdout.splitlines()[-40:]}


def main_pid():
    return int(show("MainPID").get("MainPID", "0"))


def signal_main(pid, sig):
    """Sends `sig` to the unit's main process `pid`; if that one has just gone (restarted by
    systemd meanwhile), to the one that replaced it. Returns the PID signalled."""
    for _ in range(5):
        try:
            os.kill(pid, sig)
            return pid
        except ProcessLookupError:
            time.sleep(0.5)
            pid = main_pid()
    raise RuntimeError("no main process of pendulumd to signal")


def running_with_new_pid(old):
    def f():
        s = show("ActiveState", "SubState", "MainPID")
        pid = int(s.get("MainPID", "0"))
        return pid if s.get("SubState") == "running" and pid not in (0, old) else None
    return f


def forces(path):
    """The subscriber's log (JSON lines): forces, or the drive status."""
    try:
        return [json.loads(l) for l in open(path) if l.endswith("\n")]
    except FileNotFoundError:
        return []


def fork_to_ready():
    """The daemon's own share of a start: from its fork to its READY=1, on systemd's clock
    (systemctl's wall time adds the wait for network-online.target)."""
    st = show("ExecMainStartTimestampMonotonic", "ActiveEnterTimestampMonotonic")
    return round((int(st["ActiveEnterTimestampMonotonic"]) -
                  int(st["ExecMainStartTimestampMonotonic"])) / 1e6, 3)


def fork_after(t0):
    """Seconds from t0 (time.monotonic(), the guest's CLOCK_MONOTONIC, as systemd's) to the fork
    of the unit's current main process, on systemd's own clock: no polling latency in it."""
    return round(int(show("ExecMainStartTimestampMonotonic")["ExecMainStartTimestampMonotonic"])
                 / 1e6 - t0, 3)


def require(cond, why):
    """The later steps mean nothing without this one: stop here (recorded as the error)."""
    if not cond:
        raise RuntimeError(why)


def run(out_dir, res):
    install()
    res["network"] = network()
    # The plant beside it: the simulator as a transient unit of its own (root, no firewall).
    # Normal scheduling: a real-time simulator that falls behind in a loaded guest's one CPU
    # starves everything below the daemon, this script included.
    sh("systemd-run", "--unit=pendulum-sim", "--quiet", os.path.join(BUILD, "bin", "pendulum-sim"))
    force_log = os.path.join(out_dir, "forces.jsonl")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([os.path.join(BUILD, "python"), env.get("PYTHONPATH", "")])
    # The recorder stays under normal scheduling (it hears the whole bus, 2200 datagrams a second:
    # above normal it would starve this script in the guest's one CPU); its socket buffer
    # (the default) loses datagrams only when the guest is starved.
    sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, *FORCE_FIELDS, force_log], env=env)
    res["_sub"] = sub

    res["_cpu_latency_before"] = cpu_latency()
    t0, start_wall = time.monotonic(), time.time()
    r = sh("systemctl", "start", "pendulumd", timeout=60)
    st = show("Type", "ActiveState", "SubState", "NRestarts", "StatusText")
    res["start"] = {"seconds": round(time.monotonic() - t0, 2), "rc": r.returncode,
                    "fork_to_ready_s": fork_to_ready(), **st}
    pid = main_pid()
    require(res["start"]["SubState"] == "running" and pid, "pendulumd did not reach running")
    time.sleep(1)  # the loop thread switches to SCHED_FIFO once it runs
    require(os.path.exists(f"/proc/{pid}"), f"pendulumd ({pid}) ended within 1 s of its start")
    res["process"] = proc_status(pid)

    # Fed: the unit's watchdog stamp moves on and nothing restarts over 2.5 watchdog intervals.
    w0 = show("WatchdogTimestampMonotonic")["WatchdogTimestampMonotonic"]
    time.sleep(5)
    s = show("WatchdogTimestampMonotonic", "SubState", "NRestarts", "MainPID", "StatusText")
    n_force = len(forces(force_log))
    # After 6 s of control: every thread started, the status side's buffers allocated.
    res["memory"] = memory(pid) if os.path.exists(f"/proc/{pid}") else {}
    res["cpu_latency"] = {"before": res.pop("_cpu_latency_before"), "running": cpu_latency()}
    res["fed"] = {"stamp_moved": s["WatchdogTimestampMonotonic"] != w0, "substate": s["SubState"],
                  "nrestarts": int(s["NRestarts"]), "same_pid": int(s["MainPID"]) == pid,
                  "status_text": s["StatusText"], "forces_so_far": n_force,
                  "nonzero_forces": sum(1 for f in forces(force_log) if f[2] != 0.0)}

    # Stopped while it controls; then started again for the rest.
    time.sleep(1)
    res["stop"] = stop(force_log, start_wall)
    require(not res["stop"]["sigkill"], "the first stop needed SIGKILL")
    sh("systemctl", "start", "pendulumd", timeout=60)
    res["start"]["again_fork_to_ready_s"] = fork_to_ready()
    pid = main_pid()
    require(pid, "pendulumd did not start again")

    # Frozen: the watchdog fires and Restart= brings it back.
    n0, wall0 = int(show("NRestarts")["NRestarts"]), time.time()
    t0 = time.monotonic()
    if pid:
        pid = signal_main(pid, signal.SIGSTOP)
    new = wait_until(running_with_new_pid(pid), 40)
    res["frozen"] = {"seconds_to_new_pid": round(time.monotonic() - t0, 2), "new_pid": new or 0,
                     "to_new_fork_s": fork_after(t0),
                     "restarts": int(show("NRestarts")["NRestarts"]) - n0,
                     "journal_watchdog": "Watchdog timeout" in sh(
                         "journalctl", "-u", "pendulumd", "-o", "cat", "--no-pager",
                         "--since", f"@{wall0:.3f}").stdout}

    require(new, "pendulumd did not come back after the watchdog")
    # Killed: Restart= brings it back.
    pid = new
    n0 = int(show("NRestarts")["NRestarts"])
    t0 = time.monotonic()
    if pid:
        pid = signal_main(pid, signal.SIGKILL)
    new = wait_until(running_with_new_pid(pid), 30)
    start_wall = time.time()
    res["killed"] = {"seconds_to_new_pid": round(time.monotonic() - t0, 2), "new_pid": new or 0,
                     "to_new_fork_s": fork_after(t0),
                     "restarts": int(show("NRestarts")["NRestarts"]) - n0}
    require(new, "pendulumd did not come back after SIGKILL")

    time.sleep(1)
    res["final_stop"] = stop(force_log, start_wall)
    res["cpu_latency"]["stopped"] = cpu_latency()
    sub.terminate()
    sub.wait()
    res["bridge"] = bridge(out_dir, env)
    if len(sys.argv) > 3:
        res["packaged"] = packaged(out_dir, sys.argv[3], env)


def journal_of(unit, since_wall):
    return sh("journalctl", "-u", unit, "-o", "cat", "--no-pager",
              "--since", f"@{since_wall:.3f}").stdout


def bridge(out_dir, env):
    """pendulum-canbridge.service beside the daemon's, the simulator's CiA 402 drive on vcan0
    (networkd's): started (Type=notify), its user and scheduling, the drive booted and enabled
    while the daemon commands, its watchdog fed, and a clean stop."""
    r = {}
    install_bridge()
    sh("systemctl", "stop", "pendulum-sim")
    sh("systemd-run", "--unit=pendulum-sim-can", "--quiet", os.path.join(BUILD, "bin", "pendulum-sim"),
       "--drive", "can")
    drive_log = os.path.join(out_dir, "drive.jsonl")
    dsub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, *DRIVE_FIELDS, drive_log], env=env)
    try:
        t0, wall0 = time.monotonic(), time.time()
        rc = sh("systemctl", "start", "pendulum-canbridge", timeout=60).returncode
        u = "pendulum-canbridge.service"
        st = show("Type", "ActiveState", "SubState", "NRestarts", "MainPID", unit=u)
        r["start"] = {"seconds": round(time.monotonic() - t0, 2), "rc": rc, **st}
        pid = int(st.get("MainPID", "0"))
        if st.get("SubState") != "running" or not pid:
            r["journal"] = journal_of(u, wall0).splitlines()[-20:]
            return r
        time.sleep(0.5)
        p = proc_status(pid, unit=u)
        r["process"] = p
        # The daemon commands the drive through it (its loop's forces become RPDOs).
        sh("systemctl", "start", "pendulumd", timeout=60)
        w0 = show("WatchdogTimestampMonotonic", unit=u)["WatchdogTimestampMonotonic"]

        def enabled():
            d = forces(drive_log)
            on = [m for m in d if m[1] == 4 and m[4] == 0]  # OPERATION_ENABLED, LINK_OK
            return (d, on) if len(on) >= 50 else None
        got = wait_until(enabled, 30)
        d, on = got if got else (forces(drive_log), [])
        time.sleep(2)
        s = show("WatchdogTimestampMonotonic", "SubState", "NRestarts", "MainPID", unit=u)
        r["running"] = {"drive_messages": len(d), "enabled_messages": len(on),
                        "frames_tx": d[-1][2] if d else 0, "frames_rx": d[-1][3] if d else 0,
                        "watchdog_moved": s["WatchdogTimestampMonotonic"] != w0,
                        "substate": s["SubState"], "nrestarts": int(s["NRestarts"]),
                        "same_pid": int(s["MainPID"]) == pid}
        sh("systemctl", "stop", "pendulumd", timeout=30)
        stop_wall, t0 = time.time(), time.monotonic()
        sh("systemctl", "stop", "pendulum-canbridge", timeout=30)
        j = journal_of(u, stop_wall)
        r["stop"] = {"seconds": round(time.monotonic() - t0, 2),
                     **show("ActiveState", "Result", "ExecMainStatus", unit=u),
                     "sigkill": "SIGKILL" in j or "timed out" in j}
        r["journal"] = journal_of(u, wall0).splitlines()[-20:]
    finally:
        dsub.kill()
        dsub.wait()
        sh("systemctl", "stop", "pendulum-canbridge", "pendulum-sim-can")
    return r


# Raw messages of some channels as hex, a line each: what the packaged units sign is checked
# with the key here (python -c RAW_RECORDER URL FILE CHANNEL...).
RAW_RECORDER = r"""
import json, sys, lcm
url, path, channels = sys.argv[1], sys.argv[2], sys.argv[3:]
lc = lcm.LCM(url)
out = open(path, "w", buffering=1)
for ch in channels:
    lc.subscribe(ch, lambda c, d: out.write(json.dumps([c, d.hex()]) + "\n")).set_queue_capacity(10000)
while True:
    lc.handle_timeout(100)
"""
TWO_HOSTS_URL = "udpm://239.255.76.67:7667?ttl=1&recv_buf_size=2097152"
KEY = "/etc/pendulum/hmac.key"


def packaged(out_dir, deb, env):
    """The Debian package installed with dpkg -i, its units with the two-host drop-ins from its
    examples: without a key they refuse to start and say how to make one; with one, the daemon
    and the bridge run, sign what they send and take only what is signed, beside the packaged
    simulator's drive (its own key option)."""
    r = {"deb": os.path.basename(deb)}
    sh("systemctl", "stop", "pendulumd", "pendulum-canbridge", "pendulum-cpu-latency")
    # What the earlier steps installed by hand goes: the package's own units take over.
    for f in ("pendulumd.service", "pendulum-cpu-latency.service", "pendulum-canbridge.service"):
        p = os.path.join("/etc/systemd/system", f)
        if os.path.exists(p):
            os.remove(p)
    d = sh("dpkg", "-i", deb, timeout=120)
    r["dpkg"] = {"rc": d.returncode, "out": (d.stdout + d.stderr).splitlines()[-8:]}
    if d.returncode != 0:
        return r
    examples = "/usr/share/doc/pendulum/examples"
    for unit, ex in (("pendulumd", "two-hosts.conf.example"),
                     ("pendulum-canbridge", "canbridge-two-hosts.conf.example")):
        os.makedirs(f"/etc/systemd/system/{unit}.service.d", exist_ok=True)
        shutil.copy(os.path.join(examples, ex), f"/etc/systemd/system/{unit}.service.d/two-hosts.conf")
    sh("systemctl", "daemon-reload")
    r["units"] = {u: show("FragmentPath", "DropInPaths", unit=u + ".service")
                  for u in ("pendulumd", "pendulum-canbridge")}
    # No key: neither starts, and each says how to make one.
    if os.path.exists(KEY):
        os.remove(KEY)
    wall = time.time()
    for u in ("pendulumd", "pendulum-canbridge"):
        rc = sh("systemctl", "start", u, timeout=60).returncode
        r["no_key_" + u] = {"rc": rc, **show("ActiveState", "Result", unit=u + ".service"),
                            "journal": journal_of(u, wall).splitlines()[-6:]}
    # The guest's one CPU holds the drive (the simulator, normal scheduling below the real-time
    # daemon and bridge) up by 10-100 ms now and then: the bridge is told so in its INI file,
    # as tools/demo tells it in the guest.
    with open("/etc/pendulum/pendulum-canbridge.ini") as f:
        ini = f.read()
    ini = ini.replace("\nwatchdog_ms = 20", "\nwatchdog_ms = 200")
    ini = ini.replace("\ntpdo_periods = 2", "\ntpdo_periods = 40")
    with open("/etc/pendulum/pendulum-canbridge.ini", "w") as f:
        f.write(ini)
    # The key, as the drop-in's words say; the plant side with the same.
    old = os.umask(0o077)
    with open(KEY, "wb") as f:
        f.write(os.urandom(32))
    os.umask(old)
    rec_log = os.path.join(out_dir, "packaged.jsonl")
    rec = subprocess.Popen([sys.executable, "-c", RAW_RECORDER, TWO_HOSTS_URL, rec_log,
                            "PENDULUM_FORCE", "PENDULUM_DRIVE", "PENDULUM_CTRL"], env=env)
    try:
        sh("systemd-run", "--unit=pendulum-sim-key", "--quiet",
           f"--setenv=LCM_DEFAULT_URL={TWO_HOSTS_URL}", "/usr/bin/pendulum-sim", "--drive", "can",
           "--config", "/etc/pendulum/pendulum-sim.ini", "--set", f"auth.key_file={KEY}")
        wall = time.time()
        for u in ("pendulum-canbridge", "pendulumd"):
            rc = sh("systemctl", "start", u, timeout=60).returncode
            r["keyed_" + u] = {"rc": rc, **show("ActiveState", "SubState", "ExecMainStatus",
                                                 "NRestarts", unit=u + ".service")}
        time.sleep(6)
        for u in ("pendulum-canbridge", "pendulumd"):
            r["keyed_" + u]["after_6s"] = show("SubState", "NRestarts", unit=u + ".service")
            r["keyed_" + u]["journal"] = journal_of(u, wall).splitlines()[-8:]
    finally:
        sh("systemctl", "stop", "pendulumd", "pendulum-canbridge", "pendulum-sim-key")
        time.sleep(0.5)
        rec.kill()
        rec.wait()
    r["recorded"] = rec_log
    with open(KEY, "rb") as f:
        r["key_hex"] = f.read().hex()
    return r


def stop(force_log, since_wall):
    """SIGTERM: the daemon's zero force goes out last and it exits 0, not by SIGKILL.
    `since_wall`: when this run of the daemon started (time.time())."""
    stop_wall = time.time()
    t0 = time.monotonic()
    sh("systemctl", "stop", "pendulumd", timeout=30)
    stop_s = time.monotonic() - t0
    # The subscriber may lag behind the bus in the guest: wait until it has been quiet for 1 s.
    n, quiet_since = -1, time.monotonic()
    while time.monotonic() - quiet_since < 1.0 and time.monotonic() - t0 < 10:
        m = len(forces(force_log))
        if m != n:
            n, quiet_since = m, time.monotonic()
        time.sleep(0.1)
    fs = forces(force_log)
    s = show("ActiveState", "Result")
    # systemd's own clock of the stop (systemctl's wall time adds its exec, slow in a loaded
    # guest): its "Stopping" and "Stopped" journal entries, by their message ids.
    stamps = {}
    for line in sh("journalctl", "-u", "pendulumd", "-o", "json", "--no-pager",
                   "--since", f"@{stop_wall:.3f}").stdout.splitlines():
        e = json.loads(line)
        if e.get("MESSAGE_ID") in (UNIT_STOPPING, UNIT_STOPPED):
            stamps.setdefault(e["MESSAGE_ID"], int(e["__MONOTONIC_TIMESTAMP"]))
    unit_s = ((stamps[UNIT_STOPPED] - stamps[UNIT_STOPPING]) / 1e6
              if len(stamps) == 2 else -1.0)
    journal = sh("journalctl", "-u", "pendulumd", "-o", "cat", "--no-pager",
                 "--since", f"@{stop_wall:.3f}").stdout
    # By publication time (utime, us): what this run of the daemon sent before it was told to stop.
    run = [f for f in fs if since_wall <= f[0] / 1e6 < stop_wall]
    return {"seconds": round(stop_s, 2), "unit_stop_s": round(unit_s, 3), **s,
            "journal": journal.splitlines(),
            "sigkill": "SIGKILL" in journal or "timed out" in journal,
            "sent_before": len(run), "nonzero_before": sum(1 for f in run if f[2] != 0.0),
            "sent_in_1s_before": sum(1 for f in run if f[0] / 1e6 >= stop_wall - 1.0),
            "last": fs[-1] if fs else None}


def main():
    out_dir = sys.argv[1]
    os.makedirs(out_dir, exist_ok=True)
    # A share below /tmp (tools/guest --share): written here, it must reach the host.
    if len(sys.argv) > 2:
        with open(os.path.join(sys.argv[2], "written-in-the-guest"), "w") as f:
            f.write("systemd guest\n")
    res = {"pid1": open("/proc/1/comm").read().strip(),
           "systemd": sh("systemctl", "--version").stdout.split("\n")[0]}
    t0 = time.monotonic()
    try:
        run(out_dir, res)
    except Exception as e:
        res["error"] = f"{type(e).__name__}: {e}"
    finally:
        # Whatever happened, nothing real-time may keep the guest's one CPU from powering off.
        sh("systemctl", "stop", "pendulumd", "pendulum-sim", "pendulum-canbridge",
           "pendulum-sim-can", "pendulum-sim-key")
        sub = res.pop("_sub", None)
        if sub is not None:
            sub.kill()
            sub.wait()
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
