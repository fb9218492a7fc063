"""pendulum-mpc bounds the work an input may ask for: a 48-byte reference request once ran for
minutes, held 392 MB and wrote 1.3 GB; now every subcommand refuses, with exit 2 and a message,
what is beyond its bounds (reference samples, input size, bench runs) before it allocates."""
import json
import resource
import subprocess
import time

import pytest

import pendulum_testlib as tl

# control/include/pendulum/reference.h REF_SAMPLES_MAX, control/cli/cli.h CLI_INPUT_MAX,
# control/cli/cli_bench.c BENCH_RUNS_MAX
REF_SAMPLES_MAX = 100000
CLI_INPUT_MAX = 1 << 20
BENCH_RUNS_MAX = 100000


def run(args, stdin=""):
    return subprocess.run([tl.binary("pendulum-mpc")] + args, input=stdin, capture_output=True,
                          text=True, timeout=120)


def test_the_quoted_reference_request_is_refused_at_once():
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.monotonic()
    r = run(["reference", "--input", "-"],
            json.dumps({"config": {"Tc": 0.000001, "t_max": 9.99, "n_accel": 0.05}}))
    elapsed = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    assert "config.Tc" in r.stderr
    assert r.stdout == ""
    # Refused before the 400 MB buffer: the process stays the size of the program (a few MB).
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss <= max(before, 50_000)
    assert elapsed < 5.0


@pytest.mark.parametrize("Tc, t_max, ok", [
    (1e-4, (REF_SAMPLES_MAX - 1) * 1e-4, True),       # exactly REF_SAMPLES_MAX samples
    (1e-4, REF_SAMPLES_MAX * 1e-4 + 1e-5, False),     # one more
    (0.1, 30.0, True),                                # the largest Tc
    (0.1000001, 30.0, False),
    (0.99e-4, 1.0, False),                            # below the smallest Tc
])
def test_reference_sample_bound(Tc, t_max, ok):
    r = run(["reference", "--Tc", repr(Tc), "--t_max", repr(t_max)])
    if not ok:
        assert r.returncode == 2, r.stderr
        assert r.stdout == ""
        return
    assert r.returncode in (0, 1), r.stderr  # made (ok or timeout): not refused
    rows = r.stdout.count("\n") - 1
    assert 1 <= rows <= REF_SAMPLES_MAX
    # Each of the 6 fields is at most 24 characters of %.17g plus its separator.
    assert len(r.stdout) <= 30 + rows * 6 * 25


@pytest.mark.parametrize("sub", ["model", "gain", "reference"])
def test_input_larger_than_the_bound_is_refused(sub):
    # Valid JSON of CLI_INPUT_MAX + 1 bytes: only its size is wrong.
    pad = CLI_INPUT_MAX + 1 - len('{"x":""}')
    text = '{"x":"' + "a" * pad + '"}'
    r = run([sub] + (["--input", "-"] if sub == "reference" else []), text)
    assert r.returncode == 2, r.stderr
    assert "larger than" in r.stderr


@pytest.mark.parametrize("args", [
    ["--runs", str(BENCH_RUNS_MAX + 1)],
    ["--warmup", str(BENCH_RUNS_MAX + 1)],
    ["--horizon", "201"],
    ["--T", "0"],
    ["--T", "2"],
    ["--t0", "1e9"],
])
def test_bench_bounds(args):
    r = run(["bench"] + args)
    assert r.returncode == 2, r.stderr
    assert r.stdout == ""
