"""The drive link on a real SocketCAN bus: one guest kernel (tools/guest run; natively on a
host with vcan) runs every check of tests/can/test_can_guest.py, and this test passes only
when all of them did. A guest that fails to boot is a failure (125), never a skip."""
import json
import os
import subprocess
import sys

import pendulum_testlib as tl

GUEST = os.path.join(tl.source_dir(), "tools", "guest")


def test_drive_link_in_a_guest_kernel():
    script = os.path.join(tl.source_dir(), "tests", "can", "test_can_guest.py")
    out = os.path.join(tl.build_dir(), "can-figures.json")
    if os.path.exists(out):
        os.remove(out)
    # cwd: the build folder, inside the repository, which the guest mounts writable.
    # The guest's own limit (400 s) below ctest's (480 s), so that a hung guest is reported as
    # such; a run takes about 200 s.
    # --vxcan: the module of the two-host check's CAN bus.
    r = subprocess.run([GUEST, "run", "--timeout", "400", "--vxcan", "--", sys.executable, "-m",
                        "pytest",
                        "-v", "-s", "-p", "no:cacheprovider", "--basetemp",
                        os.path.join(tl.build_dir(), "can-guest-tmp"), script],
                       capture_output=True, text=True, timeout=440, cwd=tl.build_dir())
    print(r.stdout[-20000:] + r.stderr[-5000:])
    assert r.returncode != 125, "the guest kernel failed (did not boot, panicked or timed out)"
    assert r.returncode == 0, "guest run exited %d" % r.returncode
    with open(out) as f:
        print(json.dumps(json.load(f), indent=1))
