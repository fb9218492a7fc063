"""The paper's figures from a recorded run (Varga and Lantos 2005, section 4, Figs. 2-7).

The paper shows, for its experiment from hanging at rest:
  Fig. 2  the control force, realized against the reference force, T = 40 ms, case 3
  Fig. 3  the rod angle, realized against the reference, T = 40 ms, case 3
  Fig. 4  the cart position against its reference, case 3 (no integrator), T = 40 ms
  Fig. 5  the same, case 3, T = 50 ms
  Fig. 6  the cart position against its reference, case 4 (with integrator), T = 40 ms
  Fig. 7  the same, case 4, T = 50 ms
Each run gives the three kinds of figure (force, angle, cart) for its own case and T, which the
run's PENDULUM_CTRL says; `paper_figures` puts the four runs' figures together as Figs. 2-7.

The realized curves are the simulator's true state and applied force (PENDULUM_TRUTH), the
reference is the daemon's (PENDULUM_CTRL: x_ref, u_ref, published at status.rate; in lockstep at
most one a millisecond of wall time), both on the simulation's time. The rod angle is unwrapped, so that a full turn is no jump of 2 pi, and the
reference is drawn on the same turn as the rod.
"""
import os

import lcm
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from pendulum import ctrl_status_t, plant_truth_t  # noqa: E402

# (kind, case, T in ms) -> the paper's figure number.
PAPER_FIGURES = {
    ("force", 3, 40): 2,
    ("angle", 3, 40): 3,
    ("cart", 3, 40): 4,
    ("cart", 3, 50): 5,
    ("cart", 4, 40): 6,
    ("cart", 4, 50): 7,
}
# The runs the figures need: (case, T in ms).
PAPER_RUNS = sorted({(c, t) for (_, c, t) in PAPER_FIGURES})
KINDS = ("force", "angle", "cart")
FIGSIZE = (8.0, 4.0)   # inches; at DPI, 800 x 400 pixels
DPI = 100
MODE_ACTIVE = (ctrl_status_t.MODE_SWINGUP, ctrl_status_t.MODE_BALANCE)


class Run:
    """The arrays of one recorded run that the figures need, on the simulation's time."""

    def __init__(self, path):
        truth, ctrl = [], []
        for ev in lcm.EventLog(path, "r"):
            try:
                if ev.channel == "PENDULUM_TRUTH":
                    truth.append((ev.timestamp, plant_truth_t.decode(ev.data)))
                elif ev.channel == "PENDULUM_CTRL":
                    ctrl.append((ev.timestamp, ctrl_status_t.decode(ev.data)))
            except Exception:  # a malformed message is not the plot's business
                pass
        if not truth:
            raise ValueError(f"no PENDULUM_TRUTH in {path}")
        self.path = path
        truth.sort(key=lambda e: e[1].t)
        self.t = np.array([m.t for _, m in truth])
        x = np.array([m.x for _, m in truth])
        self.q1 = x[:, 0]
        self.q2 = np.unwrap(x[:, 1])
        self.force = np.array([m.force for _, m in truth])
        # A status is placed at the card time of the sample its period used (t_sample): the
        # simulation's time, on which the truth is too.
        active = [m for _, m in ctrl if m.mode in MODE_ACTIVE]
        self.tc = np.array([m.t_sample for m in active])
        self.x_ref = np.array([m.x_ref for m in active]) if active else np.zeros((0, 4))
        self.u_ref = np.array([m.u_ref for m in active]) if active else np.zeros(0)
        last = ctrl[-1][1] if ctrl else None
        self.case = int(last.mpc_case) if last else None
        self.T_ms = int(round(last.T_pred * 1000)) if last else None
        self.horizon = int(last.horizon) if last else None

    def ref_angle(self):
        """The reference angle on the rod's own turn: the nearest of x_ref[1] + 2 pi k to the rod
        at the same time."""
        q2 = np.interp(self.tc, self.t, self.q2)
        r = self.x_ref[:, 1]
        return r + 2 * np.pi * np.round((q2 - r) / (2 * np.pi))

    def label(self):
        what = {3: "case 3, no integrator", 4: "case 4, with integrator"}.get(
            self.case, f"case {self.case}")
        return f"{what}, T = {self.T_ms} ms, N = {self.horizon}"


def paper_number(kind, run):
    return PAPER_FIGURES.get((kind, run.case, run.T_ms))


def draw(run, kind, out, number=None):
    """One figure of `kind` (force, angle, cart) of `run` to the PNG `out`; returns the figure's
    description (axes labels, size) for a caller that checks it."""
    fig, ax = plt.subplots(figsize=FIGSIZE)
    if kind == "force":
        ax.plot(run.t, run.force, "-", lw=0.8, label="realized (applied force)")
        ax.plot(run.tc, run.u_ref, "--", lw=1.0, label="reference u0")
        ax.set_ylabel("force F [N]")
        what = "Control signal"
    elif kind == "angle":
        ax.plot(run.t, run.q2, "-", lw=1.0, label="realized")
        ax.plot(run.tc, run.ref_angle(), "--", lw=1.0, label="reference")
        ax.set_ylabel("rod angle q2 [rad] (0 upright, unwrapped)")
        what = "Angle of the pendulum"
    elif kind == "cart":
        ax.plot(run.t, run.q1, "-", lw=1.0, label="realized")
        ax.plot(run.tc, run.x_ref[:, 0], "--", lw=1.0, label="reference")
        ax.set_ylabel("cart position q1 [m]")
        what = "Cart position"
    else:
        raise ValueError(kind)
    ax.set_xlabel("time t [s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    title = f"{what}, {run.label()}"
    if number:
        title = f"Fig. {number}: " + title
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=DPI)
    desc = {"file": out, "kind": kind, "paper_figure": number, "title": title,
            "xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(),
            "lines": len(ax.get_lines()), "size_px": [int(round(s * DPI)) for s in FIGSIZE]}
    plt.close(fig)
    return desc


def run_figures(log, out_dir, stem=None):
    """The three figures of one run beside its log: STEM-force.png, -angle.png, -cart.png."""
    run = Run(log)
    stem = stem or os.path.splitext(os.path.basename(log))[0]
    return [draw(run, k, os.path.join(out_dir, f"{stem}-{k}.png"), paper_number(k, run))
            for k in KINDS]


def paper_figures(logs, out_dir):
    """Figs. 2-7 as fig2.png ... fig7.png in out_dir from the runs' logs (any order; each run's
    case and T are read from it). Returns the descriptions; a missing combination raises."""
    runs = {}
    for log in logs:
        r = Run(log)
        runs[(r.case, r.T_ms)] = r
    out = []
    for (kind, case, t_ms), n in sorted(PAPER_FIGURES.items(), key=lambda e: e[1]):
        r = runs.get((case, t_ms))
        if r is None:
            raise ValueError(f"no run with case {case} and T = {t_ms} ms for Fig. {n}")
        out.append(draw(r, kind, os.path.join(out_dir, f"fig{n}.png"), n))
    return out
