"""tools/guest: a guest kernel with real SocketCAN, as the CAN tests use it.

One boot runs tests/system/guest_checks.py (CAN_RAW on vcan0 from Python, cansend/candump, SCHED_FIFO
and mlockall, LCM on lo, a 5 ms SYNC's jitter beside cyclictest); it exits 3 on purpose, so that the
same boot shows a command's status coming out. Two short boots show that a guest that cannot boot
or runs out of time is a failure (125), never a pass. On a host with vcan of its own the checks run
there without a guest, and the guest-only cases are skipped.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import pytest
import pendulum_testlib as tl

GUEST = os.path.join(tl.source_dir(), "tools", "guest")
GUEST_FAILED = 125  # tools/guest's status for a guest that failed (its header)


def guest_run(args, timeout, env=None):
    e = dict(os.environ)
    e.update(env or {})
    t0 = time.monotonic()
    r = subprocess.run([GUEST, "run", *args], capture_output=True, text=True, timeout=timeout, env=e)
    print(r.stdout + r.stderr)
    return r, time.monotonic() - t0


def native():
    return subprocess.run([GUEST, "native"]).returncode == 0


@pytest.fixture(scope="module")
def share():
    d = tempfile.mkdtemp(prefix="pendulum-guest-share-", dir="/tmp")
    yield d
    shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="module")
def checks(share):
    out = os.path.join(tl.build_dir(), "guest-checks.json")
    if os.path.exists(out):
        os.remove(out)
    script = os.path.join(tl.source_dir(), "tests", "system", "guest_checks.py")
    # cwd: the build folder, inside the repository, which the guest mounts writable.
    # --vxcan: the module the native-path check's own --vxcan needs. --share: a folder below
    # /tmp, which the guest covers with a tmpfs of its own.
    r, wall = guest_run(["--timeout", "150", "--vxcan", "--share", share, "--", sys.executable,
                         script, out], timeout=200, env={"PENDULUM_TEST_SHARE": share})
    m = re.search(r"ready after ([0-9.]+) s", r.stderr)
    boot = f"boot: ready after {m.group(1) if m else '?'} s, {wall:.1f} s wall for the checks boot"
    assert os.path.exists(out), "the guest wrote no results: " + r.stderr[-2000:]
    with open(out) as f:
        res = json.load(f)
    res["_returncode"] = r.returncode
    res["_boot"] = boot
    return res


def test_exit_status_comes_out(checks):
    # guest_checks.py exits EXIT_ON_PURPOSE (3) after writing its results.
    assert checks["_returncode"] == 3
    assert checks["in_guest"] in ("uml", "native")


def test_a_share_below_tmp_reaches_the_host(checks, share):
    # Before, the guest's fresh tmpfs on /tmp hid the share: `tools/demo --out /tmp/run` over
    # CAN wrote its run into the guest and the host's folder stayed empty.
    c = checks["share"]
    assert "error" not in c, c
    with open(os.path.join(share, "from-guest")) as f:
        assert f.read() == "written in the guest\n"


def test_can_raw_from_python(checks):
    c = checks["can_raw"]
    assert "error" not in c, c
    assert c["received_equal"] == c["sent"] == 200
    print(f"CAN_RAW write to read: p50 {c['write_read_us_p50']:.0f} us, p99 {c['write_read_us_p99']:.0f} us")


def test_can_utils(checks):
    c = checks["can_utils"]
    assert c.get("cansend_to_socket") == [0x123, "deadbeef"], c
    assert c.get("socket_to_candump") == "321#010203", c


def test_realtime(checks):
    c = checks["realtime"]
    assert c.get("sched_fifo") is True and c.get("mlockall") is True, c
    assert c["vm_lck_kb"] > 0, c


def test_lcm_on_loopback(checks):
    c = checks["lcm"]
    assert c.get("received") == c.get("published") == 20 and c["in_order"], c
    # The route's `src 127.0.0.1`: what a unit's IPAddressAllow=localhost lets through.
    assert c["sources"] == ["127.0.0.1"], c


def test_sync_jitter_beside_cyclictest(checks, capsys):
    c = checks["sync_jitter"]
    assert "error" not in c, c
    with capsys.disabled():  # the figure belongs in the test log even when the test passes
        print("\nguest_kernel: " + checks["_boot"])
        print("SYNC every 5 ms: period mean %.1f us, std %.0f us, |dev| p99 %.0f us, max %.0f us;"
              " sender wake-up avg %.0f us, max %.0f us; cyclictest in the same guest: avg %s us,"
              " max %s us"
              % (c["period_mean_us"], c["period_std_us"], c["period_dev_us_p99"],
                 c["period_dev_us_max"], c["wake_us_avg"], c["wake_us_max"],
                 c.get("cyclictest_avg_us"), c.get("cyclictest_max_us")))
    assert c["received"] == c["sent"]
    assert c["cyclictest_rc"] == 0 and "cyclictest_max_us" in c, c
    # Absolute deadlines do not drift: the mean period is 5 ms, give or take one late last frame
    # spread over the 599 intervals (5 ms / 599 = 8 us; 25 us allows 3 such).
    assert abs(c["period_mean_us"] - 5000.0) < 25.0


def test_native_path_where_vcan_exists(checks):
    # Inside the guest (or on a real target) the kernel has vcan: tools/guest runs the command
    # directly, in a network namespace of its own with the same set-up, and passes its status.
    c = checks["native_path"]
    assert c.get("native") is True and c["rc"] == 5 and not c["uml_booted"], c
    out = c["stdout"]
    assert out[0] == "native", c
    assert any(l.startswith("vcan0 ") and "UP" in l for l in out), c
    assert any(l.startswith("vxcan0@vxcan1") for l in out) and any("src 127.0.0.1" in l for l in out), c


@pytest.mark.skipif(native(), reason="this host has vcan itself: no guest boots")
def test_a_guest_that_cannot_boot_fails():
    # 20 MB is too little memory for the kernel's own tables: it panics before its console exists.
    r, wall = guest_run(["--mem", "20M", "--", "echo", "never-printed"], timeout=60,
                        env={"PENDULUM_GUEST_BOOT_TIMEOUT": "8"})
    assert r.returncode == GUEST_FAILED
    assert "never-printed" not in r.stdout


def test_a_command_that_times_out_fails():
    r, wall = guest_run(["--timeout", "8", "--", "sleep", "60"], timeout=60)
    assert r.returncode == GUEST_FAILED
    assert wall < 20
