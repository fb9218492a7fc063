"""Every skip of a ctest run, gtest's and pytest's alike, and whether the run may pass with them.

ctest reports a test that skipped some of its cases as Passed, so a skip could pass for a pass.
This reads ctest's LastTest.log (each test's whole output), lists every skipped case with its
reason, and fails the run unless each reason names the facility it lacks in the form
`missing: NAME (detail)` and NAME is allowed (`tools/test --allow-skip NAME`, the environment's
PENDULUM_ALLOW_SKIP="NAME,...", or the preset's own list below).

  python3 tools/lib/skips.py LASTTEST_LOG PRESET [ALLOWED...]
prints one line per skip and "skips: N (M not allowed)"; exit 0, or 1 when a skip is not allowed.
"""
import re
import sys

# What a preset lacks by design: the sanitizers replace malloc, so the allocation counter is off.
PRESET_ALLOWS = {"asan": {"allocation-counter"}}

FACILITY = re.compile(r"missing: ([A-Za-z0-9_.+-]+)")
TEST_START = re.compile(r'^\d+/\d+ Testing: (\S+)')
GTEST_SKIP = re.compile(r"^(\S+:\d+): Skipped$")
PYTEST_SKIP = re.compile(r"^SKIPPED \[\d+\] (\S+): (.*)$")


def skips(log_lines):
    """[(ctest test, where, reason)] for every skipped gtest or pytest case in the log."""
    out, test = [], "?"
    for i, line in enumerate(log_lines):
        line = line.rstrip("\n")
        m = TEST_START.match(line)
        if m:
            test = m.group(1)
            continue
        m = GTEST_SKIP.match(line)
        if m:
            reason = log_lines[i + 1].strip() if i + 1 < len(log_lines) else ""
            out.append((test, m.group(1), reason))
            continue
        m = PYTEST_SKIP.match(line)
        if m:
            out.append((test, m.group(1), m.group(2)))
    return out


def main(argv):
    log, preset, allowed = argv[1], argv[2], set(argv[3:])
    allowed |= PRESET_ALLOWS.get(preset, set())
    try:
        with open(log, errors="replace") as f:
            lines = f.readlines()
    except FileNotFoundError:
        lines = []
    found = skips(lines)
    bad = 0
    for test, where, reason in found:
        m = FACILITY.search(reason)
        ok = bool(m) and m.group(1) in allowed
        if not ok:
            bad += 1
        why = "allowed" if ok else ("NOT ALLOWED: " + (
            "allow it with --allow-skip " + m.group(1) if m else
            "the reason does not name the missing facility ('missing: NAME')"))
        print(f"  skipped  {test}  {where}: {reason}  [{why}]")
    print(f"skips: {len(found)} ({bad} not allowed)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
