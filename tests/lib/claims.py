"""The claimed figures and test limits of tests/claims.json, for the Python tests (the C++
tests read the same file through tests/lib/claims.hpp)."""
import json
import os

_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "claims.json")


def figures():
    with open(_PATH) as f:
        return json.load(f)["figures"]


def check(key, actual):
    """Asserts `actual` against the claim `key`: at most its limit and, for a figure that is
    not a physical bound, not below a third of the claim (which would make the claim stale)."""
    c = figures()[key]
    assert actual is not None, f"{key}: no figure"
    assert actual <= c["limit"], f"{key}: {actual:.6g} over its limit {c['limit']} (claimed {c['measured']})"
    if "physics" not in c:
        assert actual >= c["measured"] / 3.0, (
            f"{key}: {actual:.6g} is far better than the claimed {c['measured']}: the claim is "
            f"stale; update tests/claims.json and docs/figures.md (tools/claims --write)")


def host_stalled(f):
    """Whether a wall-clock run saw the host stall it (the daemon's "no Q8 sample for N ms":
    both processes stopped, which the loop cannot help and a lockstep run cannot show)."""
    return any(r.startswith("no Q8 sample for") for r in f.get("reasons", []))


def check_run(prefix, f, wall_clock=False):
    """A closed-loop run's figures (pendulum_hil's) against the claims "PREFIX/swingup_time",
    "PREFIX/rms_angle", "PREFIX/rms_cart" and, where claimed, "PREFIX/rms_force": up, balanced,
    and near what the README says. On the wall clock a host stall may cost a second swing-up,
    so there the swing-up time is judged only when the run saw no stall (it is printed)."""
    assert f["swingup_time"] is not None, f"{prefix}: never swung up: {f}"
    assert f["upright_at_end"], f"{prefix}: not upright at the end: {f}"
    if wall_clock and host_stalled(f):
        print(f"{prefix}: the host stalled the run; swing-up time {f['swingup_time']} s not judged")
    else:
        check(f"{prefix}/swingup_time", f["swingup_time"])
    check(f"{prefix}/rms_angle", f["rms_angle_last"])
    check(f"{prefix}/rms_cart", f["rms_cart_last"])
    if f"{prefix}/rms_force" in figures():
        check(f"{prefix}/rms_force", f["rms_force_last"])
