"""tools/figures: docs/figures.md is what the tool wrote (a digest of its measured part), stamped
with a commit of this repository; and a page made from a real run (pendulum-mpc bench, the mpc
source's own measure) shows that run's figures, this machine and this commit, and says which
sources were not measured."""
import json
import os
import platform
import re
import subprocess
import sys

import pendulum_testlib as tl

sys.path.insert(0, os.path.join(tl.source_dir(), "tools", "lib"))
import figures  # noqa: E402

PAGE = os.path.join(tl.source_dir(), "docs", "figures.md")


def git(*args):
    return subprocess.run(["git", "-C", tl.source_dir(), *args], capture_output=True, text=True)


def test_the_committed_page_is_what_tools_figures_wrote():
    with open(PAGE) as f:
        text = f.read()
    assert figures.check_page(text) is None, figures.check_page(text)
    for sha in set(re.findall(r"at commit `([0-9a-f]{12})`", text)):
        assert git("cat-file", "-e", sha + "^{commit}").returncode == 0, f"{sha}: not a commit here"
    assert re.search(r"^The machine: .+, \d+ cores .*kernel \S+", text, re.M), text[:800]
    # Every source has its section, measured or not.
    for s in figures.SOURCES:
        assert "## " + s.title in text, s.name
    # An edit by hand is told from a run.
    edited = text.replace("Each section is one run", "Each section is one rum", 1)
    assert edited != text and figures.check_page(edited) is not None


def test_a_page_from_a_real_run(tmp_path):
    build = str(tmp_path)
    src = figures.BY_NAME["mpc"]
    out = os.path.join(build, src.json_path)
    bench = [tl.binary("pendulum-mpc"), "bench", "--runs", "300", "--warmup", "30"]
    # In the place of its ctest test, the same measure writing the same file.
    cmd = [sys.executable, "-c", "import subprocess, sys; "
           "r = subprocess.run(%r, capture_output=True, text=True, check=True); "
           "open(%r, 'w').write(r.stdout)" % (bench, out)]
    rec = figures.run_source(build, src, lambda m: None, command=cmd)
    assert rec["ctest_status"] == 0 and rec["figures"], rec
    data = json.load(open(out))
    assert rec["figures"] == data
    load = rec["load"]
    assert 0 <= load["load1_min"] <= load["load1_mean"] <= load["load1_max"], load
    text = figures.page(figures.load_records(build))
    assert figures.check_page(text) is None

    # Stamped with this commit and this machine.
    head = git("rev-parse", "HEAD").stdout.strip()
    assert f"at commit `{head[:12]}`" in text
    cpu = re.search(r"^model name\s*:\s*(.+)$", open("/proc/cpuinfo").read(), re.M).group(1).strip()
    assert f"The machine: {cpu}, {os.cpu_count()} cores" in text, text[:600]
    assert f"kernel {platform.release()}" in text
    # The section's table holds the run's own figures.
    for x in data["results"]:
        row = re.search(r"^\| case %d, %s solver .*\| %s / %s us " % (
            x["case"], x["solver"], re.escape(figures.num(x["online_median_us"])),
            re.escape(figures.num(x["online_p99_us"]))), text, re.M)
        assert row, (x, text[:3000])
    assert "| `results[0].online_median_us` | %s |" % figures.num(data["results"][0]["online_median_us"]) in text
    # The other sources: not measured in this build folder, and said so.
    for s in figures.SOURCES:
        if s.name != "mpc":
            assert f"`tools/figures --only {s.name}`" in text, s.name
    # A JSON left from before the run is not taken for its figures.
    os.utime(out, (0, 0))
    stale = figures.run_source(build, src, lambda m: None, command=["true"])
    assert stale["figures"] is None
