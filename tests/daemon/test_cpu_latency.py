"""pendulum-cpu-latency, the PM QoS request that pendulum-cpu-latency.service holds for the
daemon's unit: held while it runs, given back at SIGTERM, refused arguments. Reads the kernel's
target from /dev/cpu_dma_latency (root); the daemon's own request is tested in
test_realtime.py."""
import os
import signal
import subprocess

import pytest
import pendulum_testlib as tl
from pendulum_testlib import cpu_latency_target_us as target_us

pytestmark = pytest.mark.skipif(not os.access(tl.CPU_LATENCY_DEVICE, os.R_OK | os.W_OK),
                                reason=f"needs {tl.CPU_LATENCY_DEVICE} (root, a kernel with PM QoS)")


@pytest.mark.parametrize("us", [0, 20])
def test_held_while_it_runs_and_given_back(us):
    before = target_us()
    assert before > us, f"something else holds the target at {before} us"
    p = subprocess.Popen([tl.binary("pendulum-cpu-latency"), str(us)], stderr=subprocess.PIPE,
                         text=True)
    try:
        line = p.stderr.readline()  # written once the request is made
        assert "holding" in line, line
        assert target_us() == us
    finally:
        p.send_signal(signal.SIGTERM)
        rest = p.communicate(timeout=10)[1]
    assert p.returncode == 0, rest
    assert "given back" in rest
    assert target_us() == before


@pytest.mark.parametrize("arg", ["-1", "100001", "fast", "1e3"])
def test_refuses_what_is_not_a_latency(arg):
    r = subprocess.run([tl.binary("pendulum-cpu-latency"), arg], capture_output=True, text=True,
                       timeout=10)
    assert r.returncode == 2 and "is not a latency" in r.stderr, r.stderr
