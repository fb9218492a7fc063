"""pendulumd.service and the networkd files of daemon/systemd/ under a real systemd (PID 1 in a
guest kernel, tools/guest run --systemd), one boot: tests/system/systemd_checks.py installs them
as README.md says, starts, freezes, kills and stops the daemon beside a simulator, and writes what
it saw; this side asserts on it."""
import json
import os
import subprocess
import sys
import tempfile
import time

import pytest
import pendulum_testlib as tl

GUEST = os.path.join(tl.source_dir(), "tools", "guest")
# The unit's own figures (daemon/systemd/pendulumd.service).
WATCHDOG_S, RESTART_S, STOP_TIMEOUT_S = 2.0, 2.0, 5.0
# systemd's range for DynamicUser= ids (systemd.exec(5)).
DYNAMIC_UIDS = range(61184, 65520)


@pytest.fixture(scope="module")
def res():
    out = os.path.join(tl.build_dir(), "systemd-checks")
    report = os.path.join(out, "systemd-checks.json")
    if os.path.exists(report):
        os.remove(report)
    script = os.path.join(tl.source_dir(), "tests", "system", "systemd_checks.py")
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="systemd-share-", dir="/tmp") as share:
        # The Debian package as a user installs it (dpkg -i in the guest's overlay root).
        c = subprocess.run(["cpack", "-G", "DEB", "--config",
                            os.path.join(tl.build_dir(), "CPackConfig.cmake"), "-B", share],
                           capture_output=True, text=True, timeout=240)
        assert c.returncode == 0, c.stdout + c.stderr
        deb = next(os.path.join(share, f) for f in os.listdir(share) if f.endswith(".deb"))
        r = subprocess.run([GUEST, "run", "--systemd", "--timeout", "270", "--share", share, "--",
                            sys.executable, script, out, share, deb],
                           capture_output=True, text=True, timeout=330)
        print(r.stdout + r.stderr)
        assert r.returncode == 0, r.stderr[-3000:]
        with open(report) as f:
            res = json.load(f)
        res["_share_below_tmp"] = os.path.exists(os.path.join(share, "written-in-the-guest"))
    res["_wall"] = time.monotonic() - t0
    print("\n".join(res.get("journal", [])))
    return res


def test_checks_ran_to_the_end(res):
    assert "error" not in res, res["error"]


def test_a_share_below_tmp_is_the_hosts(res):
    # Under systemd the guest's /tmp is a fresh tmpfs too: a --share below it is mounted after
    # it (before, the tmpfs hid the share and what the guest wrote there was lost).
    assert res["_share_below_tmp"]


def test_systemd_is_pid1(res):
    assert res["pid1"] == "systemd"


def test_networkd_brings_up_lo_route_and_vcan0(res):
    n = res["network"]
    assert n["ready"], n
    # PreferredSource=127.0.0.1: without it LCM's datagrams leave from 0.0.0.0 and the unit's
    # IPAddressAllow=localhost drops them.
    assert "src 127.0.0.1" in n["route"] and "dev lo" in n["route"], n
    assert "MULTICAST" in n["lo"] and ",UP" in n["lo"], n
    assert n["vcan0_is_vcan"] and "UP" in n["vcan0"], n


def test_notify_start(res, capsys):
    s = res["start"]
    def fig(part, key):
        return res.get(part, {}).get(key, "?")
    with capsys.disabled():  # the figures belong in the test log even when the test passes
        print(f"\nsystemd_unit: {res['_wall']:.1f} s wall for the boot and the checks;"
              f" start {s['seconds']} s (fork to READY=1 {s['fork_to_ready_s']} s,"
              f" again {s.get('again_fork_to_ready_s', '?')} s),"
              f" SIGSTOP to new fork {fig('frozen', 'to_new_fork_s')} s"
              f" (running {fig('frozen', 'seconds_to_new_pid')} s),"
              f" SIGKILL to new fork {fig('killed', 'to_new_fork_s')} s"
              f" (running {fig('killed', 'seconds_to_new_pid')} s),"
              f" stop {fig('stop', 'unit_stop_s')} s (systemctl {fig('stop', 'seconds')} s);"
              f" VmLck {fig('memory', 'vmlck_kb')} kB of VmRSS {fig('memory', 'vmrss_kb')} kB"
              f" while it controls")
    assert s["rc"] == 0 and s["Type"] == "notify", s
    assert (s["ActiveState"], s["SubState"]) == ("active", "running"), s
    # One failing liblcm self test costs 10 s; with the route's source missing the daemon took
    # 31 s from its fork to READY=1 (three of them), every time. A start without any stays below
    # one; the better of two starts, because a loaded host has stalled a first start for 22 s.
    assert 0 < min(s["fork_to_ready_s"], s["again_fork_to_ready_s"]) < 10.0, s


def test_dynamic_user_with_two_capabilities(res):
    p = res["process"]
    assert p["uid"] in DYNAMIC_UIDS and not p["in_etc_passwd"], p
    assert p["unit_user"] == "pendulum", p
    for k in ("CapPrm", "CapEff", "CapBnd", "CapAmb"):
        assert p["caps"][k] == ["CAP_IPC_LOCK", "CAP_SYS_NICE"], (k, p["caps"])
    assert p["no_new_privs"] == "1", p
    assert p["sched_fifo_threads"], "no thread of the daemon runs SCHED_FIFO"


def test_locked_memory_is_what_the_loop_needs(res):
    m = res["memory"]
    # mlockall ran (nothing is locked without it), and what it locks stays under a tenth of the
    # 220 MB the daemon locked under this unit before the lock was narrowed (malloc arenas,
    # 8 MB thread stacks, address space glibc reserves).
    assert 1024 < m["vmlck_kb"] < 22000, m


def test_cpu_latency_helper(res):
    c = res["cpu_latency"]
    assert c["before"]["helper"]["ActiveState"] == "inactive", c
    assert c["stopped"]["helper"]["ActiveState"] in ("inactive", "failed"), c
    if c["running"]["device"]:
        # pendulumd.service wants pendulum-cpu-latency.service: the request (0 us) is held
        # while the daemon controls; stopping the daemon stops the helper (PartOf=) and gives
        # the request back.
        assert c["running"]["helper"]["ActiveState"] == "active", c
        assert c["running"]["target_us"] == 0, c
        assert c["stopped"]["target_us"] == c["before"]["target_us"] != 0, c
    else:
        # This guest's kernel (Debian's UML 6.1) has no PM QoS device: the helper fails and
        # says why, and the daemon, which only wants it, runs anyway (the tests above). The
        # request itself is tested natively (tests/daemon/test_cpu_latency.py).
        assert c["running"]["helper"]["ActiveState"] != "active", c
        assert any("/dev/cpu_dma_latency: No such file or directory" in l
                   for l in c["running"]["journal"]), c


def test_watchdog_fed_while_it_controls(res):
    f = res["fed"]
    assert f["stamp_moved"] and f["substate"] == "running", f
    assert f["nrestarts"] == 0 and f["same_pid"], f
    assert f["nonzero_forces"] > 0, f  # the simulator's plant is being controlled


def test_watchdog_fires_when_frozen(res):
    f = res["frozen"]
    assert f["journal_watchdog"] and f["new_pid"] and f["restarts"] == 1, f
    # From SIGSTOP to the new process's fork on systemd's clock: at most WatchdogSec, then
    # RestartSec (4 s; the abort of a stopped process is immediate: systemd sends SIGCONT); 2x.
    assert 0 < f["to_new_fork_s"] < 2 * (WATCHDOG_S + RESTART_S), f


def test_restart_after_sigkill(res):
    k = res["killed"]
    assert k["new_pid"] and k["restarts"] == 1, k
    # From SIGKILL to the new process's fork on systemd's clock: RestartSec; 2x.
    assert 0 < k["to_new_fork_s"] < 2 * RESTART_S, k


@pytest.mark.parametrize("which", ["stop", "final_stop"])
def test_stop_leaves_zero_force_last(res, which):
    s = res[which]
    assert s["ActiveState"] == "inactive" and s["Result"] == "success", s
    assert not s["sigkill"], s["journal"]
    # Within the unit's TimeoutStopSec (past it systemd would SIGKILL), on systemd's own clock.
    assert 0 <= s["unit_stop_s"] < STOP_TIMEOUT_S, s
    assert s["last"] is not None and s["last"][2] == 0.0, s
    assert s["sent_in_1s_before"] > 0, s  # it was commanding up to the stop
    if which == "stop":
        # It pushed the cart in this run: the zero is the stop's, not only the plant's rest.
        # (A loaded host can make it wait or go SAFE, zero force, in the last second.)
        assert s["nonzero_before"] > 0, s


def test_canbridge_unit_starts_as_a_dynamic_user_under_sched_fifo(res):
    """pendulum-canbridge.service as shipped, in the same boot (Type=notify, its own dynamic
    user, the two capabilities, SCHED_FIFO)."""
    b = res["bridge"]
    s = b["start"]
    print("bridge:", json.dumps({k: v for k, v in b.items() if k != "journal"}))
    assert s["rc"] == 0 and s["Type"] == "notify", (s, b.get("journal"))
    assert (s["ActiveState"], s["SubState"]) == ("active", "running"), (s, b.get("journal"))
    # It waits for networkd's vcan0 to be online: a CAN link without RequiredForOnline=carrier
    # never is, and the start hung until the wait gave up (over 60 s).
    assert s["seconds"] < 20, s
    p = b["process"]
    assert p["uid"] in DYNAMIC_UIDS and not p["in_etc_passwd"], p
    assert p["unit_user"] == "pendulum-canbridge", p
    for k in ("CapPrm", "CapEff", "CapBnd", "CapAmb"):
        assert p["caps"][k] == ["CAP_IPC_LOCK", "CAP_SYS_NICE"], (k, p["caps"])
    assert p["no_new_privs"] == "1" and p["sched_fifo_threads"], p


def test_canbridge_enables_the_drive_for_the_daemon_and_is_fed(res):
    """Through its firewall (LCM only) and AF_CAN on networkd's vcan0: PENDULUM_DRIVE out, the
    drive (the simulator's emulator) booted and in OPERATION_ENABLED while the daemon's unit
    commands it, the watchdog fed, no restart."""
    r = res["bridge"]["running"]
    assert r["enabled_messages"] >= 50 and r["frames_rx"] > 0, r
    assert r["watchdog_moved"] and r["substate"] == "running", r
    assert r["nrestarts"] == 0 and r["same_pid"], r


def test_canbridge_stops_cleanly(res):
    s = res["bridge"]["stop"]
    assert s["Result"] == "success" and s["ExecMainStatus"] == "0" and not s["sigkill"], s
    assert s["seconds"] < STOP_TIMEOUT_S, s


def packaged_messages(p):
    """The signed messages the packaged units sent, decoded, each with whether its MAC is the
    key's."""
    import hashlib
    import hmac
    from pendulum import ctrl_status_t, drive_status_t, force_cmd_t
    key = bytes.fromhex(p["key_hex"])
    types = {"PENDULUM_FORCE": force_cmd_t, "PENDULUM_DRIVE": drive_status_t,
             "PENDULUM_CTRL": ctrl_status_t}  # the status is not signed: its MAC is not read
    out = {k: [] for k in types}
    for line in open(p["recorded"]):
        ch, data = json.loads(line)
        data = bytes.fromhex(data)
        m = types[ch].decode(data)
        ok = hmac.new(key, data[:-32], hashlib.sha256).digest() == data[-32:]
        out[ch].append((m, ok))
    return out


def test_the_package_installs_with_dpkg_and_its_two_host_units_need_a_key(res):
    p = res.get("packaged")
    assert p, "the packaged units were not checked"
    assert p["dpkg"]["rc"] == 0, p["dpkg"]
    for u in ("pendulumd", "pendulum-canbridge"):
        assert p["units"][u]["FragmentPath"] == "/lib/systemd/system/%s.service" % u, p["units"]
        assert "two-hosts.conf" in p["units"][u]["DropInPaths"], p["units"]
        n = p["no_key_" + u]
        text = "\n".join(n["journal"])
        # Failed (Restart=on-failure tries again: it starts once the key is there).
        assert n["rc"] != 0 and n["Result"] == "exit-code", n
        assert n["ActiveState"] in ("failed", "activating"), n
        assert "head -c 32 /dev/urandom > /etc/pendulum/hmac.key" in text, text
        assert "copy it to the plant host" in text, text
        k = p["keyed_" + u]
        assert k["rc"] == 0 and k["after_6s"]["SubState"] == "running", k
        assert k["after_6s"]["NRestarts"] == k["NRestarts"], k  # no restart while it ran


def test_the_packaged_units_sign_what_they_send_and_take_what_is_signed(res):
    p = res["packaged"]
    m = packaged_messages(p)
    forces = [x for x, ok in m["PENDULUM_FORCE"]]
    drive = [(x, ok) for x, ok in m["PENDULUM_DRIVE"]]
    ctrl = [x for x, ok in m["PENDULUM_CTRL"]]
    print("packaged, with a key: %d forces, %d drive status, %d status; drive phases %s"
          % (len(forces), len(drive), len(ctrl), sorted({x.phase for x, _ in drive})))
    # Every message of the daemon and the bridge carries the key's MAC.
    assert len(forces) > 100 and all(ok for _, ok in m["PENDULUM_FORCE"]), len(forces)
    assert len(drive) > 20 and all(ok for _, ok in drive), len(drive)
    assert ctrl, "no PENDULUM_CTRL from the packaged daemon"
    # The bridge took the signed commands (none refused) and drove the drive enabled; the
    # daemon took the signed drive status (nothing refused on any channel).
    last = drive[-1][0]
    assert last.commands_forged == 0 and last.commands_replayed == 0, \
        (last.commands_forged, last.commands_replayed)
    assert any(x.phase == x.PHASE_RUN and x.state == x.STATE_OPERATION_ENABLED for x, _ in drive)
    assert any(f.enable and f.force != 0.0 for f in forces)
    assert ctrl[-1].msgs_forged == 0 and ctrl[-1].msgs_replayed == 0
