"""tools/demo's run, as its script starts it (demo.py in a network namespace of its own): one
summary.json with both programs' summaries and the run's figures, a log that holds every
truth message the simulator sent, and no process left behind however the demo ends."""
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
import demo_join
import pendulum_testlib as tl

DEMO = os.path.join(tl.source_dir(), "tools", "lib", "demo.py")


def start_demo(tmp_path, *args):
    """demo.py as tools/demo runs it (it makes its own named network namespace)."""
    cmd = [sys.executable, DEMO, "--build", tl.build_dir(),
           "--out", str(tmp_path / "run"), "--runs", str(tmp_path / "runs"), *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def processes_of(tmp_path):
    """Processes whose command line names the run's folder: those the demo started."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if str(tmp_path / "run") in cmd and DEMO not in cmd:
            found.append((int(pid), cmd))
    return found


def wait_for_no_processes(tmp_path, timeout=5.0):
    t_end = time.monotonic() + timeout
    while processes_of(tmp_path) and time.monotonic() < t_end:
        time.sleep(0.05)
    return processes_of(tmp_path)


@pytest.mark.skipif(not tl.can_make_netns(), reason="needs root and ip (network namespaces)")
def test_lockstep_demo_writes_one_summary_and_a_whole_log(tmp_path):
    p = start_demo(tmp_path, "--lockstep", "--duration", "10")
    out, _ = p.communicate(timeout=120)
    print(out)
    assert p.returncode == 0, out
    assert wait_for_no_processes(tmp_path, 1.0) == []
    # --out given: nothing under the default runs folder.
    assert not (tmp_path / "runs").exists()
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["schema"] == 1 and s["program"] == "tools/demo", s
    d, sim, run = s["pendulumd"], s["pendulum-sim"], s["run"]
    assert d["mode_name"] == "STOPPED" and d["exit_status"] == 0 and d["periods"] > 1500, d
    assert d["compute_us"]["n"] > 1500 and d["latency_us"]["n"] == 0, d  # lockstep: no deadlines
    assert sim["exit_status"] == 0 and sim["t"] == pytest.approx(10.0), sim
    # The log holds every truth message the simulator sent (before: about 4 in 5 of them).
    assert run["recorded"]["PENDULUM_TRUTH"] == sim["truth_sent"] == 2001, run["recorded"]
    assert run["recorded"]["PENDULUM_Q8"] >= sim["samples"], (run["recorded"], sim)
    assert run["log_complete"] and run["exit_status"] == {"pendulumd": 0, "pendulum-sim": 0}
    assert run["upright_at_end"], run


@pytest.mark.skipif(not tl.can_make_netns(), reason="needs root and ip (network namespaces)")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_interrupted_demo_leaves_no_process(tmp_path, sig):
    # Only the demo gets the signal (not its process group, as a terminal's Ctrl-C would):
    # stopping what it started is its own job, or the kernel's for SIGKILL (PR_SET_PDEATHSIG).
    p = start_demo(tmp_path, "--lockstep", "--duration", "300")
    t_end = time.monotonic() + 30
    while time.monotonic() < t_end and len(processes_of(tmp_path)) < 2:
        time.sleep(0.05)
    assert len(processes_of(tmp_path)) == 2, processes_of(tmp_path)
    time.sleep(1.0)
    p.send_signal(sig)
    out, _ = p.communicate(timeout=30)
    print(out)
    assert p.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 130), out
    assert wait_for_no_processes(tmp_path) == []
    # The run's named namespace: gone with the demo; after SIGKILL left behind, and removed as
    # stale at the next start (its registration's lock is free), as a live demo's never is.
    m = re.search(r"network namespace (pendulum-\S+);", out)
    assert m, out
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    if sig == signal.SIGKILL:
        assert m.group(1) in listed
        assert m.group(1)[len(demo_join.PREFIX):] in demo_join.reap_stale()
        listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert m.group(1) not in listed, listed
