"""The sd_notify protocol as systemd sees it: READY=1 once the daemon controls, WATCHDOG=1 at
half the interval while the loop runs, STOPPING=1 on SIGTERM (a socket of the test's own
stands in for systemd's)."""
import os
import signal
import socket
import time

import pytest
import pendulum_testlib as tl
import pendulum_hil as hil


@pytest.fixture(scope="module", autouse=True)
def netns():
    tl.enter_private_netns()


def test_ready_watchdog_stopping(tmp_path):
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.setblocking(False)
    got = []

    def drain():
        while True:
            try:
                got.append((time.monotonic(), sock.recv(4096).decode()))
            except BlockingIOError:
                return

    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "400000"}
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start_daemon(env=env)
        r.rec.pump(1.0)
        drain()
        assert not any("READY=1" in m for _, m in got), "READY before any plant"
        r.start_sim()
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end:
            r.rec.pump(0.1)
            drain()
        ready = [t for t, m in got if "READY=1" in m]
        assert len(ready) == 1, [m for _, m in got]
        dogs = [t for t, m in got if m == "WATCHDOG=1" and t > ready[0]]
        # At half of 400 ms: about 5 a second, never a gap near the interval.
        assert len(dogs) >= 8 and max(b - a for a, b in zip(dogs, dogs[1:])) < 0.35, dogs
        r.daemon.signal(signal.SIGTERM)
        assert r.daemon.p.wait(timeout=5) == 0
        drain()
        assert got[-1][1] == "STOPPING=1", got[-3:]
        assert "READY=1\nSTATUS=controlling" in [m for _, m in got]
        r.sim.stop()
    sock.close()
