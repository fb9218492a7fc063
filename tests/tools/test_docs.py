"""The documentation as a reader meets it: the README is a front page (at most about 200 lines,
tools/demo and tools/test its first two commands), every relative link of the README and of
docs/ leads to a file of the tree, every tools/NAME and man page named is one that exists, and
the prose holds no pasted load averages (measured figures live in docs/figures.md, made by
tools/figures)."""
import glob
import os
import re

import pendulum_testlib as tl

SRC = tl.source_dir()
README = os.path.join(SRC, "README.md")
# Pages that are made (figures.md) or hold a campaign's own measured record (campaigns.md).
MEASURED = {"figures.md", "campaigns.md"}
MAN_PAGES = {"pendulumd(8)", "pendulum-canbridge(8)", "pendulum-cpu-latency(8)", "pendulum-sim(1)",
             "pendulum-mpc(1)", "pendulum-web(1)", "pendulumd.conf(5)", "pendulum-sim.conf(5)",
             "pendulum-canbridge.conf(5)"}


def pages():
    return [README] + sorted(glob.glob(os.path.join(SRC, "docs", "*.md")))


def read(p):
    with open(p) as f:
        return f.read()


def test_the_readme_is_a_front_page():
    text = read(README)
    assert len(text.splitlines()) <= 200, len(text.splitlines())
    blocks = re.findall(r"^```\n(.*?)^```", text, re.M | re.S)
    commands = [l.split()[0] for b in blocks for l in b.splitlines() if l.strip()]
    assert commands[:2] == ["tools/demo", "tools/test"], commands[:4]
    # Its picture is in the tree, and small.
    for img in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        path = os.path.join(SRC, img)
        assert os.path.isfile(path) and os.path.getsize(path) < 200_000, img


def test_every_relative_link_leads_to_a_file():
    bad = []
    for p in pages():
        for target in re.findall(r"\]\(([^)\s]+)\)", read(p)):
            if re.match(r"^[a-z]+:", target) or target.startswith("#"):
                continue
            path = os.path.normpath(os.path.join(os.path.dirname(p), target.split("#")[0]))
            if not os.path.exists(path):
                bad.append(f"{os.path.relpath(p, SRC)}: {target}")
    assert not bad, "\n".join(bad)


def test_every_tool_and_man_page_named_exists():
    bad = []
    for p in pages():
        text = read(p)
        for tool in set(re.findall(r"(?<![\w/.-])tools/([a-z][\w-]*)(?![\w/-])(?!\.\w)", text)):
            if not os.path.isfile(os.path.join(SRC, "tools", tool)):
                bad.append(f"{os.path.relpath(p, SRC)}: tools/{tool}")
        for page in set(re.findall(r"`(pendulum[\w.-]*\([158]\))`", text)):
            if page not in MAN_PAGES:
                bad.append(f"{os.path.relpath(p, SRC)}: {page}")
    assert not bad, "\n".join(bad)
    # ... and the man pages named are the ones the build makes.
    built = {os.path.basename(f)[:-len(".x")] + "(" + f[-1] + ")"
             for f in glob.glob(os.path.join(tl.build_dir(), "man", "*.[158]"))}
    assert MAN_PAGES - {"pendulum-web(1)"} <= built, built


def test_no_load_average_in_the_prose():
    bad = []
    for p in pages():
        if os.path.basename(p) in MEASURED:
            continue
        for m in re.finditer(r"(load average|at (a )?load)[^.\n]{0,12}\d", read(p)):
            bad.append(f"{os.path.relpath(p, SRC)}: {m.group(0)}")
    assert not bad, "\n".join(bad)
