"""The sd_notify protocol as systemd sees it: READY=1 once the loop runs, STATUS= with the mode,
WATCHDOG=1 at half the interval while the loop runs, STOPPING=1 on SIGTERM (a socket of the
test's own stands in for systemd's)."""
import os
import signal
import socket
import time

import pytest
import pendulum_testlib as tl
import pendulum_hil as hil


from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)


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

    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=0) as r:
        r.start_daemon(env=env)
        r.rec.pump(1.5)
        drain()
        # Ready as soon as the loop runs, plant or no plant: a unit must not fail to start
        # because the rig is switched off. STATUS= says it waits.
        assert [m for _, m in got].count("READY=1") == 1, got
        assert any(m.startswith("STATUS=WAITING") for _, m in got), got
        r.start_sim()
        # Settling, a swing-up of about 5 s, then balance: 25 s is room for a loaded machine.
        t_end = time.monotonic() + 25.0
        while time.monotonic() < t_end:
            r.rec.pump(0.1)
            drain()
            if any(m.startswith("STATUS=BALANCE") for _, m in got):
                break
        texts = [m for _, m in got]
        assert any(m.startswith("STATUS=SWINGUP") for m in texts), texts
        assert any(m.startswith("STATUS=BALANCE") for m in texts), texts
        assert texts.count("READY=1") == 1
        dogs = [t for t, m in got if m == "WATCHDOG=1"]
        # At half the interval of 1 s: about 2 a second, never a gap near the interval.
        assert len(dogs) >= 12, len(dogs)
        assert max(b - a for a, b in zip(dogs[2:], dogs[3:])) < 0.9, dogs
        r.daemon.signal(signal.SIGTERM)
        assert r.daemon.p.wait(timeout=5) == 0
        drain()
        assert got[-1][1] == "STOPPING=1", got[-3:]
        r.sim.stop()
    sock.close()
