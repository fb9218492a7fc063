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
            f"stale; update tests/claims.json and the README (tools/claims --readme)")
