"""tests/claims.json: every limit is near its claim (at most 3x, or a physical bound that says
why), and the table of claims in docs/figures.md is the one tools/claims makes from it."""
import importlib.machinery
import importlib.util
import json
import os

SRC = os.environ.get("PENDULUM_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", ".."))


def load_tool():
    loader = importlib.machinery.SourceFileLoader("claims_tool", os.path.join(SRC, "tools", "claims"))
    spec = importlib.util.spec_from_loader("claims_tool", loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def test_every_limit_is_within_three_times_its_claim():
    with open(os.path.join(SRC, "tests", "claims.json")) as f:
        figures = json.load(f)["figures"]
    assert figures
    loose = []
    for key, c in figures.items():
        assert c["measured"] > 0 and c["limit"] > 0, key
        assert c["limit"] >= c["measured"], f"{key}: the limit is below the claim"
        if "physics" not in c and c["limit"] > 3.0 * c["measured"]:
            loose.append(f"{key}: limit {c['limit']} is {c['limit'] / c['measured']:.1f}x the claim")
        assert c.get("source"), f"{key}: say which command measured it"
    assert not loose, "\n".join(loose)


def test_the_table_in_the_docs_is_made_from_the_claims():
    tool = load_tool()
    with open(os.path.join(SRC, "docs", "figures.md")) as f:
        text = f.read()
    assert tool.page_with_table(text, tool.table()) == text, \
        "docs/figures.md's claims differ from tests/claims.json: run tools/claims --write"
