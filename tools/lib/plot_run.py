"""Plots a recorded run (an LCM log of PENDULUM_* channels) to a PNG: rod angle and cart position
against the reference, the force with its feedforward part, and the controller's mode; beside it
the paper's three kinds of figure (force, rod angle, cart against their references) as PNGs of
their own."""
import argparse
import os
import sys

import lcm
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pendulum import ctrl_status_t, force_cmd_t, plant_truth_t  # noqa: E402
from pendulum_bus import MODES  # noqa: E402  (ctrl_status_t.MODE_*)

MODE_COLOURS = {"WAITING": "#bbbbbb", "SWINGUP": "#f0a030", "BALANCE": "#40a040",
                "SAFE": "#d04040", "FAULT": "#800000", "STOPPED": "#404040",
                "HOMING": "#4070d0"}


def wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def read_log(path):
    truth, ctrl, force = [], [], []
    for ev in lcm.EventLog(path, "r"):
        try:
            if ev.channel == "PENDULUM_TRUTH":
                truth.append((ev.timestamp, plant_truth_t.decode(ev.data)))
            elif ev.channel == "PENDULUM_CTRL":
                ctrl.append((ev.timestamp, ctrl_status_t.decode(ev.data)))
            elif ev.channel == "PENDULUM_FORCE":
                force.append((ev.timestamp, force_cmd_t.decode(ev.data)))
        except Exception:
            pass  # a malformed message in the log is not the plot's business
    return truth, ctrl, force


def plot(path, out, title=None):
    truth, ctrl, force = read_log(path)
    if not truth:
        raise SystemExit(f"plot-run: no PENDULUM_TRUTH in {path}")
    # One time axis for all, the simulation's: the truth carries it, and every other message is
    # placed by its receive time between truths (works in real time and in lockstep alike).
    ts_truth = np.array([ts for ts, _ in truth], dtype=float)
    tt = np.array([m.t for _, m in truth])
    order = np.argsort(ts_truth, kind="stable")
    ts_truth, tt = ts_truth[order], tt[order]
    x = np.array([truth[i][1].x for i in order])
    fa = np.array([truth[i][1].force for i in order])

    def sim_time(stamps):
        return np.interp(np.array(stamps, dtype=float), ts_truth, tt)

    tc = sim_time([ts for ts, _ in ctrl]) if ctrl else np.zeros(0)
    xr = np.array([m.x_ref for _, m in ctrl]) if ctrl else np.zeros((0, 4))
    uff = np.array([m.u_ff for _, m in ctrl]) if ctrl else np.zeros(0)
    active = (np.array([m.mode in (MODES["SWINGUP"], MODES["BALANCE"]) for _, m in ctrl])
              if ctrl else np.zeros(0, bool))
    tf = sim_time([ts for ts, _ in force]) if force else np.zeros(0)
    modes = np.array([m.mode for _, m in force])

    fig, ax = plt.subplots(4, 1, figsize=(11, 10), sharex=True,
                           gridspec_kw={"height_ratios": [3, 3, 3, 1]})
    ax[0].plot(tt, wrap(x[:, 1]), lw=1, label="rod angle (true)")
    if ctrl:
        ax[0].plot(tc[active], wrap(xr[active, 1]), "--", lw=1, label="reference")
    ax[0].set_ylabel("q2 [rad], 0 upright")
    ax[0].axhline(0, color="k", lw=0.5)
    ax[1].plot(tt, x[:, 0], lw=1, label="cart (true)")
    if ctrl:
        ax[1].plot(tc[active], xr[active, 0], "--", lw=1, label="reference")
    ax[1].set_ylabel("q1 [m]")
    ax[2].plot(tt, fa, lw=0.8, label="applied force")
    if ctrl:
        ax[2].plot(tc[active], uff[active], "--", lw=1, label="feedforward u0")
    ax[2].set_ylabel("F [N]")
    by_value = sorted((v, n) for n, v in MODES.items())
    for v, n in by_value:
        sel = modes == v
        if np.any(sel):
            ax[3].scatter(tf[sel], np.full(np.count_nonzero(sel), v), s=4,
                          c=MODE_COLOURS.get(n, "#000000"), label=n)
    ax[3].set_yticks([v for v, _ in by_value])
    ax[3].set_yticklabels([n for _, n in by_value], fontsize=7)
    ax[3].set_xlabel("simulation time [s]")
    for a in ax[:3]:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    fig.suptitle(title or os.path.basename(path))
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("log", help="LCM log file (lcm-logger)")
    p.add_argument("-o", "--output", help="PNG to write (default: beside the log)")
    p.add_argument("--title")
    a = p.parse_args()
    out = a.output or os.path.splitext(a.log)[0] + ".png"
    print(plot(a.log, out, a.title))
    for path in plot_paper_kinds(a.log, out):
        print(path)


def plot_paper_kinds(log, overview):
    """The paper's three kinds of figure (force, angle, cart: tools/lib/plot_paper.py) beside the
    overview PNG, named after it: run-force.png, run-angle.png, run-cart.png."""
    import plot_paper
    stem = os.path.splitext(os.path.basename(overview))[0]
    return [d["file"] for d in plot_paper.run_figures(log, os.path.dirname(overview) or ".", stem)]


if __name__ == "__main__":
    sys.exit(main())
