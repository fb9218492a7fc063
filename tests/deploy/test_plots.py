"""The paper's figures from recorded runs: `tools/demo --paper` runs each case and T of the paper's
Figs. 2-7 in lockstep and draws them, `tools/plot-run` draws a run's three kinds beside its
overview. Checked: the files, their pixel size, the axes' labels and units, the curves drawn,
and the rod angle unwrapped and on the same turn as its reference."""
import os
import struct
import subprocess
import sys

import numpy as np
import pytest
import pendulum_testlib as tl
import plot_paper

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

DURATION = 10.0  # s: the swing-up takes about 5 s, and 5 s of balancing follow
TOOLS = os.path.join(tl.source_dir(), "tools")


def png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    env = dict(os.environ)
    r = subprocess.run([sys.executable, os.path.join(TOOLS, "lib", "demo.py"), "--paper",
                        "--duration", "%g" % DURATION, "--build", tl.build_dir(), "--out", str(out)],
                       capture_output=True, text=True, timeout=1500, env=env)
    print(r.stdout[-4000:], r.stderr[-2000:])
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    return out


def test_paper_figures_2_to_7(paper_dir):
    want_px = tuple(int(round(s * plot_paper.DPI)) for s in plot_paper.FIGSIZE)
    for n in range(2, 8):
        path = paper_dir / f"fig{n}.png"
        assert path.is_file(), path
        assert png_size(path) == want_px, (path, png_size(path))
        # A plot with two curves on it is far larger than an empty frame (about 12 kB here).
        assert path.stat().st_size > 20000, (path, path.stat().st_size)
    for case, t_ms in plot_paper.PAPER_RUNS:
        run_dir = paper_dir / f"case{case}-T{t_ms}"
        for f in ("run.lcmlog", "run.png", "run-force.png", "run-angle.png", "run-cart.png"):
            assert (run_dir / f).is_file(), run_dir / f


@pytest.mark.parametrize("kind", plot_paper.KINDS)
def test_axes_labels_and_curves(paper_dir, tmp_path, kind):
    run = plot_paper.Run(str(paper_dir / "case3-T40" / "run.lcmlog"))
    assert (run.case, run.T_ms) == (3, 40)
    d = plot_paper.draw(run, kind, str(tmp_path / f"{kind}.png"), plot_paper.paper_number(kind, run))
    assert d["paper_figure"] == {"force": 2, "angle": 3, "cart": 4}[kind], d
    assert d["title"].startswith(f"Fig. {d['paper_figure']}: ") and "T = 40 ms" in d["title"], d
    assert d["xlabel"] == "time t [s]", d
    unit = {"force": "[N]", "angle": "[rad]", "cart": "[m]"}[kind]
    assert unit in d["ylabel"], d
    assert d["lines"] == 2, d  # realized and reference
    assert png_size(d["file"]) == tuple(d["size_px"]), d


def test_angle_is_unwrapped_and_on_the_reference_turn(paper_dir):
    for case, t_ms in plot_paper.PAPER_RUNS:
        run = plot_paper.Run(str(paper_dir / f"case{case}-T{t_ms}" / "run.lcmlog"))
        # A truth a control period in lockstep (5 ms): the rod turns by far less than 1 rad in
        # one (it swings at up to about 15 rad/s), so a jump of more than 1 rad is a wrap.
        assert np.max(np.abs(np.diff(run.q2))) < 1.0, (case, t_ms)
        # It starts hanging (+-pi) and ends upright, at 0 or a whole turn from it.
        assert abs(abs(run.q2[0]) - np.pi) < 0.01, run.q2[0]
        end = run.q2[-1] / (2 * np.pi)
        assert abs(end - round(end)) * 2 * np.pi < 0.1, run.q2[-1]
        # The reference is drawn on the rod's turn: while balancing the two agree.
        q2 = np.interp(run.tc, run.t, run.q2)
        late = run.tc > run.tc[-1] - 3.0
        assert np.max(np.abs(run.ref_angle()[late] - q2[late])) < 0.1, (case, t_ms)
        # --paper asks for the status at 200 Hz; in lockstep the status side publishes at most
        # one a millisecond of wall time, which is several control periods here: the reference
        # must still come far more often than the 10 Hz default (0.1 s).
        assert np.median(np.diff(run.tc)) < 0.03, np.median(np.diff(run.tc))


def test_plot_run_draws_the_kinds_beside_the_overview(paper_dir, tmp_path):
    log = str(paper_dir / "case4-T50" / "run.lcmlog")
    out = tmp_path / "x.png"
    r = subprocess.run([os.path.join(TOOLS, "plot-run"), log, "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    for f in ("x.png", "x-force.png", "x-angle.png", "x-cart.png"):
        assert (tmp_path / f).is_file(), f
    assert png_size(tmp_path / "x-cart.png") == (800, 400)
