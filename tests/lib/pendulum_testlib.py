"""Shared helpers of the Python tests: private network namespaces, LCM on loopback, processes.

Every test that sends LCM traffic calls `enter_private_netns()` first (pytest: in a module-level
fixture). It moves the test process into a network namespace of its own, which disappears with
it, then brings up `lo` with multicast and routes 239.0.0.0/8 there from 127.0.0.1. No traffic ever leaves
loopback. The bus itself (URL, namespace, recorder, mode names) is tools/lib/pendulum_bus.py,
shared with the demo.
"""
import os
import shutil
import struct
import time

import pytest

import pendulum_bus as bus
from pendulum_bus import LCM_URL  # noqa: F401 (the one URL of tests and tools)
from pendulum_hil import Process  # tools/lib: the one process wrapper of tests and demo


def build_dir():
    return os.environ.get("PENDULUM_BUILD_DIR", os.path.join(source_dir(), "build"))


def source_dir():
    return os.environ.get(
        "PENDULUM_SOURCE_DIR", os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))


def binary(name):
    """Path of an executable of the build: build/bin/NAME, or build/tests/NAME for test tools."""
    for sub in ("bin", "tests"):
        p = os.path.join(build_dir(), sub, name)
        if os.path.exists(p):
            return p
    raise FileNotFoundError(f"{name} is not built in {build_dir()}")


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"


def cpu_latency_target_us():
    """The kernel's CPU wake-up latency target now, us (PM QoS: the smallest request held;
    reading it needs root)."""
    with open(CPU_LATENCY_DEVICE, "rb") as f:
        return struct.unpack("i", f.read(4))[0]


def can_make_netns():
    return os.geteuid() == 0 and shutil.which("ip")


def enter_private_netns():
    """A network namespace of this test process's own, with LCM-ready loopback (ctest runs
    one test file per process, and every process the test starts inherits it)."""
    if not can_make_netns():
        raise RuntimeError("private network namespaces need root and ip (iproute2)")
    bus.enter_private_netns()


@pytest.fixture(scope="module", autouse=True)
def private_netns():
    """Imported into a test module, puts the whole module in a namespace of its own."""
    enter_private_netns()


def lcm_instance():
    import lcm
    return lcm.LCM(LCM_URL)


class Proc(Process):
    """A process the test started, with the test's LCM URL, its output in the build folder."""

    def __init__(self, args, name=None, env=None, log_dir=None):
        name = name or os.path.basename(str(args[0]))
        e = dict(os.environ)
        e.setdefault("LCM_DEFAULT_URL", LCM_URL)
        if env:
            e.update(env)
        super().__init__(f"{name}-{os.getpid()}-{id(self)}", args, log_dir or build_dir(), e)


class Collector:
    """Subscribes at once (so nothing published after this is missed) and decodes into lists.

    `handlers` maps channel -> (type, list): each decoded message is appended to its list;
    `bad[channel]` counts those that did not decode.
    """

    def __init__(self, lc, handlers):
        self.lc = lc
        self.bad = {ch: 0 for ch in handlers}
        self.subs = []
        for ch, (typ, out) in handlers.items():
            s = lc.subscribe(ch, lambda c, data, typ=typ, out=out: self._on(c, data, typ, out))
            s.set_queue_capacity(100000)  # liblcm's default of 30 would drop a burst
            self.subs.append(s)

    def _on(self, ch, data, typ, out):
        try:
            out.append(typ.decode(data))
        except Exception:
            self.bad[ch] += 1

    def run(self, seconds, until=None):
        """Handles messages for up to `seconds` (or until `until()` is true)."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.lc.handle_timeout(20)
            if until is not None and until():
                break

    def close(self):
        for s in self.subs:
            self.lc.unsubscribe(s)


def collect(lc, handlers, seconds, until=None):
    """Collector(lc, handlers).run(seconds, until) for a publisher that is already waiting."""
    c = Collector(lc, handlers)
    try:
        c.run(seconds, until)
    finally:
        c.close()
