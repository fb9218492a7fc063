"""Fits the cart-pole's parameters from a recorded excitation run (tools/excite): only the Q8
samples (encoder counts) and the force commands of the log are read, never PENDULUM_TRUTH.

What the dynamics tell apart (eq. 30-31 of the model, control/src/model.c), with gravity and
the amplifier's gain known (the force command is the force):
    M q1dd + ml (cos q2 q2dd - sin q2 q2d^2) + fr q1d + fc sign(q1d) = F
    ml cos q2 q1dd + J q2dd + c q2d - ml g sin q2                   = 0
with M = m0 + m1 the total mass, ml = m1 ls, J = theta + m1 ls^2 the rod's inertia about the
pivot. Both rows are linear in (M, ml, J, fr, c, fc): integrated over short windows they need
velocities only (regressors()), and one weighted least-squares fit takes them all, the cart
row only over windows where the cart slides throughout (|q1d| above --v-min: stuck, the
friction is not fc sign(q1d)). m1, ls and theta
on their own do not enter the dynamics, only through ml and J: the [model] block keeps ls at
the value given (--ls) and derives m1, m0 and theta from it.

Uncertainty: the spread of the same fit over six equal parts of the run, divided by sqrt(6)
(the residuals of smoothed signals are correlated, so the textbook LS covariance would be too
small).
"""
import argparse
import math
import sys

import lcm
import numpy as np
from scipy.signal import savgol_filter
from pendulum import force_cmd_t, q8_sample_t

import q8_decode

NAMES = ("M", "ml", "J", "fr", "c", "fc")
UNITS = ("kg", "kg m", "kg m^2", "kg/s", "kg m^2/s", "N")


def read_log(path):
    """Samples (seq, t_card, counts) and the force answering each sample, in seq order."""
    samples, forces = {}, {}
    for ev in lcm.EventLog(path, "r"):
        if ev.channel == "PENDULUM_Q8":
            try:
                m = q8_sample_t.decode(ev.data)
            except ValueError:
                continue
            samples.setdefault(m.seq, (m.t_card, m.enc_cart, m.enc_pend))
        elif ev.channel == "PENDULUM_FORCE":
            try:
                f = force_cmd_t.decode(ev.data)
            except ValueError:
                continue
            forces[f.sample_seq] = f.force if f.enable else 0.0
    seqs = sorted(s for s in samples if s in forces)
    if len(seqs) < 200:
        raise ValueError(f"{path}: only {len(seqs)} samples with a force command (need 200)")
    seqs = np.array(seqs)
    # One unbroken stretch: the first gap ends it (the fit needs evenly spaced samples).
    gap = np.nonzero(np.diff(seqs) != 1)[0]
    if len(gap):
        seqs = seqs[:gap[0] + 1]
    t = np.array([samples[s][0] for s in seqs])
    enc = np.array([samples[s][1:] for s in seqs], dtype=np.int64)
    F = np.array([forces[s] for s in seqs])
    return t, enc, F


def regressors(t, q1, q2, F, g, window, v_min):
    """The two rows integrated over windows of `window` seconds, so that no acceleration is
    needed (a second derivative of counts is noise, and smoothing it biases the fit):
      M dq1d + ml d(cos q2 q2d) + fr dq1 + fc int sign(q1d)                 = int F
      ml d(cos q2 q1d) + J dq2d + int ml sin q2 q1d q2d + c dq2 - ml g int sin q2 = 0
    (d: the change over the window), velocities from a short Savitzky-Golay fit."""
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(0.05 / dt)) | 1)
    v1 = savgol_filter(q1, w, 2, deriv=1, delta=dt)
    v2 = savgol_filter(q2, w, 2, deriv=1, delta=dt)
    L = max(2, int(round(window / dt)))
    # F[k] acts from t_k to t_k+1: its integral over a window is a plain sum.
    cF = np.concatenate([[0.0], np.cumsum(F[:-1] * np.diff(t))])

    def integral(x):
        return np.concatenate([[0.0], np.cumsum(0.5 * (x[1:] + x[:-1]) * np.diff(t))])

    s, c = np.sin(q2), np.cos(q2)
    I_sgn = integral(np.sign(v1))
    I_s = integral(s)
    I_x = integral(s * v1 * v2)
    a = np.arange(w, len(t) - w - L, L // 2)
    b = a + L
    d = lambda x: x[b] - x[a]
    z = np.zeros(len(a))
    R1 = np.column_stack([d(v1), d(c * v2), z, d(q1), z, d(I_sgn)])
    R2 = np.column_stack([z, d(c * v1) + d(I_x) - g * d(I_s), d(v2), z, d(q2), z])
    slow = np.array([np.min(np.abs(v1[i:j + 1])) for i, j in zip(a, b)])
    slide = slow > v_min
    return R1[slide], d(cF)[slide], R2, z, a[slide], a


def fit(R1, y1, R2, y2):
    """Weighted LS over both rows; the weight of the rod row balances the residual sizes."""
    wt = 1.0
    for _ in range(3):
        A = np.vstack([R1, wt * R2])
        y = np.concatenate([y1, wt * y2])
        th, *_ = np.linalg.lstsq(A, y, rcond=None)
        e1 = np.std(R1 @ th - y1)
        e2 = np.std(R2 @ th - y2)
        wt = e1 / e2 if e2 > 0 else 1.0
    return th


def identify(path, g=9.81, window=0.2, v_min=0.02, parts=6):
    t, enc, F = read_log(path)
    q1, q2 = q8_decode.decode(enc[:, 0], enc[:, 1])
    R1, y1, R2, y2, i1, i2 = regressors(t, q1, q2, F, g, window, v_min)
    th = fit(R1, y1, R2, y2)
    edges = np.linspace(0, len(t), parts + 1)
    sub = []
    for k in range(parts):
        m1 = (i1 >= edges[k]) & (i1 < edges[k + 1])
        m2 = (i2 >= edges[k]) & (i2 < edges[k + 1])
        sub.append(fit(R1[m1], y1[m1], R2[m2], y2[m2]))
    sd = np.std(np.array(sub), axis=0, ddof=1) / math.sqrt(parts)
    info = {"samples": int(len(t)), "seconds": float(t[-1] - t[0]), "sliding": int(len(i1)),
            "max_swing": float(np.max(np.abs(np.remainder(q2 - np.pi + np.pi, 2 * np.pi) - np.pi))),
            "max_cart": float(np.max(np.abs(q1)))}
    return dict(zip(NAMES, th)), dict(zip(NAMES, sd)), info


def model_block(p, ls, g):
    m1 = p["ml"] / ls
    m0 = p["M"] - m1
    theta = p["J"] - p["ml"] * ls
    if theta < 0 or m0 <= 0:
        raise ValueError("the fit gives a negative theta or m0 for ls = %g m: try another --ls" % ls)
    return ("[model]\n"
            f"; fitted: M = m0 + m1, ml = m1 ls and J = theta + m1 ls^2; ls = {ls:g} m given\n"
            f"m0 = {m0:.5g}\nm1 = {m1:.5g}\nls = {ls:.5g}\ntheta = {theta:.5g}\n"
            f"fr = {max(p['fr'], 0.0):.5g}\nc = {max(p['c'], 0.0):.5g}\n"
            f"fc = {max(p['fc'], 0.0):.5g}\ng = {g:g}\n")


def main():
    ap = argparse.ArgumentParser(prog="tools/identify", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", help="LCM log of an excitation run (tools/excite)")
    ap.add_argument("--g", type=float, default=9.81, help="gravity, m/s^2 (9.81)")
    ap.add_argument("--ls", type=float, default=0.451,
                    help="pivot to centre of gravity, m, for the [model] block (0.451)")
    ap.add_argument("--window", type=float, default=0.2, help="integration window, s (0.2)")
    ap.add_argument("--v-min", type=float, default=0.02,
                    help="cart speed below which the cart row is left out, m/s (0.02)")
    a = ap.parse_args()
    try:
        p, sd, info = identify(a.log, a.g, a.window, a.v_min)
        block = model_block(p, a.ls, a.g)
    except (OSError, ValueError) as e:
        print(f"identify: {e}", file=sys.stderr)
        return 65
    print(f"; {info['samples']} samples over {info['seconds']:.1f} s, cart sliding in "
          f"{info['sliding']}; max |cart| {info['max_cart']:.3f} m, max swing "
          f"{info['max_swing']:.2f} rad")
    for n, u in zip(NAMES, UNITS):
        print(f"; {n:3s} = {p[n]:.5g} +- {sd[n]:.2g} {u}")
    print(block, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
