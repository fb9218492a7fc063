"""tools/lib/skips.py: every skip of a run is found, gtest's and pytest's, and only an allowed,
named missing facility lets the run pass. The log lines are the formats ctest, gtest
(--gtest_brief=1) and pytest (-rs) write."""
import os
import subprocess
import sys

SKIPS = os.path.join(os.environ.get("PENDULUM_SOURCE_DIR", "."), "tools", "lib", "skips.py")

LOG = """\
1/3 Testing: control_test_mpc
1/3 Test: control_test_mpc
/src/tests/control/test_mpc.cc:503: Skipped
missing: allocation-counter (sanitizer build)
[  PASSED  ] 11 tests.
[  SKIPPED ] 1 test.
2/3 Testing: daemon_systemd
SKIPPED [1] tests/daemon/test_systemd.py:23: missing: systemd-analyze (package systemd)
3/3 Testing: daemon_realtime
SKIPPED [2] tests/daemon/test_realtime.py:50: cyclictest not installed
"""


def run(tmp_path, preset, *allowed, text=LOG):
    log = tmp_path / "LastTest.log"
    log.write_text(text)
    p = subprocess.run([sys.executable, SKIPS, str(log), preset, *allowed],
                       capture_output=True, text=True)
    return p.returncode, p.stdout


def test_every_skip_is_listed_with_its_test(tmp_path):
    rc, out = run(tmp_path, "default")
    assert "skips: 3 (3 not allowed)" in out
    assert "control_test_mpc" in out and "daemon_systemd" in out and "daemon_realtime" in out
    assert rc == 1


def test_a_named_allowed_facility_passes_and_an_unnamed_one_never(tmp_path):
    rc, out = run(tmp_path, "default", "allocation-counter", "systemd-analyze", "cyclictest")
    # The third skip names no facility: no allow list can let it pass.
    assert "skips: 3 (1 not allowed)" in out and rc == 1
    rc, out = run(tmp_path, "default", "allocation-counter", "systemd-analyze",
                  text=LOG.split("3/3")[0])
    assert "skips: 2 (0 not allowed)" in out and rc == 0


def test_the_asan_preset_allows_only_the_allocation_counter(tmp_path):
    rc, out = run(tmp_path, "asan", text=LOG.split("2/3")[0])
    assert "skips: 1 (0 not allowed)" in out and rc == 0
    rc, out = run(tmp_path, "asan", text=LOG.split("3/3")[0])
    assert "skips: 2 (1 not allowed)" in out and rc == 1


def test_no_skips_no_failure(tmp_path):
    rc, out = run(tmp_path, "ci", text="1/1 Testing: x\n[  PASSED  ] 3 tests.\n")
    assert "skips: 0 (0 not allowed)" in out and rc == 0


def test_a_missing_log_counts_nothing(tmp_path):
    p = subprocess.run([sys.executable, SKIPS, str(tmp_path / "none.log"), "default"],
                       capture_output=True, text=True)
    assert p.returncode == 0 and "skips: 0" in p.stdout
