"""pendulum-mpc gain: both solvers against a numpy transcription of the paper's dense formulas
(Varga and Lantos 2005, eq. 23-29), and the exit status 2 with a message naming the key for
invalid input."""
import json
import os
import subprocess

import numpy as np
import pytest


def _binary():
    build = os.environ.get("PENDULUM_BUILD_DIR")
    if not build:
        src = os.environ.get("PENDULUM_SOURCE_DIR",
                             os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..")))
        build = os.path.join(src, "build")
    return os.path.join(build, "bin", "pendulum-mpc")


def gain(problem, *args):
    text = problem if isinstance(problem, str) else json.dumps(problem)
    return subprocess.run([_binary(), "gain", *args], input=text, capture_output=True, text=True,
                          timeout=60)


# The pendulum of the paper (Table 2) linearised at the upright equilibrium, as in model.c.
def pendulum_upright(T):
    m0, m1, ls, theta, fr, c, g = 4.0, 0.36, 0.451, 0.0111, 10.0, 0.00145, 9.81
    M, J, ml = m0 + m1, theta + m1 * ls * ls, m1 * ls
    det = M * J - ml * ml
    Ac = np.zeros((4, 4))
    Ac[0, 2] = Ac[1, 3] = 1.0
    Ac[2, :] = [0.0, -ml * ml * g / det, -J * fr / det, ml * c / det]
    Ac[3, :] = [0.0, M * ml * g / det, ml * fr / det, -M * c / det]
    Bc = np.array([0.0, 0.0, J / det, -ml / det])
    return np.eye(4) + T * Ac, T * Bc


def random_ltv(rng, N, T, unstable):
    S = rng.uniform(-2.0, 2.0, (4, 4))
    rho = np.max(np.linalg.eigvals(S).real)
    shift = rho - 2.0 if unstable else rho + 1.0
    b = 1.0 + rng.uniform(-1.0, 1.0, 4)
    A = [np.eye(4) + T * (S - shift * np.eye(4) + 0.3 * rng.uniform(-1, 1, (4, 4)))
         for _ in range(N)]
    B = [T * (b + 0.2 * rng.uniform(-1, 1, 4)) for _ in range(N)]
    return A, B


def paper_dense(case, A, B, dx0, lam, T, weights=None):
    """Khat, dU, dx_N of the paper's formulas: P, Q (eq. 23-25), L = Q^T W Q + lambda I,
    mu = (Q_N L^-1 Q_N^T)^-1 (P_N dx0 - Q_N L^-1 Q^T W P dx0) (eq. 27-28), augmentation eq. 29."""
    N = len(A)
    n = 5 if case == 4 else 4
    As, Bs = [], []
    for Ak, Bk in zip(A, B):
        Ak, Bk = np.asarray(Ak, float), np.asarray(Bk, float)
        if case == 4:
            Aa = np.zeros((5, 5))
            Aa[:4, :4] = Ak
            Aa[4, :4] = T * Ak[0]
            Aa[4, 4] = 1.0
            Ak, Bk = Aa, np.append(Bk, T * Bk[0])
        As.append(Ak)
        Bs.append(Bk)
    P = np.zeros((N * n, n))
    Q = np.zeros((N * n, N))
    Phi = np.eye(n)
    for i in range(N):
        Phi = As[i] @ Phi
        P[i * n:(i + 1) * n] = Phi
        for j in range(i + 1):
            blk = Bs[j]
            for k in range(j + 1, i + 1):
                blk = As[k] @ blk
            Q[i * n:(i + 1) * n, j] = blk
    w = np.ones(n) if weights is None else np.asarray(weights, float)
    W = np.diag(np.tile(w, N))
    lam = lam if case >= 3 else 0.0
    L = Q.T @ W @ Q + lam * np.eye(N)
    Li = np.linalg.inv(L)
    G = Q.T @ W @ P
    if case == 1:
        K = Li @ G
    else:
        QN, PN = Q[-n:], P[-n:]
        S = QN @ Li @ QN.T
        M = np.linalg.solve(S, PN - QN @ Li @ G)
        K = Li @ G + Li @ QN.T @ M
    x0 = np.asarray(dx0, float)
    dU = -K @ x0
    return K[0], dU, P[-n:] @ x0 + Q[-n:] @ dU


def problem(case, A, B, dx0, lam=0.1, T=0.04, weights=None, solver=None):
    p = {"case": case, "lambda": lam, "T": T, "A": [np.asarray(a).tolist() for a in A],
         "B": [np.asarray(b).tolist() for b in B], "dx0": list(dx0)}
    if weights is not None:
        p["weights"] = list(weights)
    if solver is not None:
        p["solver"] = solver
    return p


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def solve_both(p):
    out = {}
    for s in ("dense", "structured"):
        r = gain(dict(p, solver=s))
        assert r.returncode == 0, r.stderr
        out[s] = json.loads(r.stdout)
    return out


CASES = [
    pytest.param(case, src, w, id=f"case{case}-{src}-{'w' if w else 'I'}")
    for case in (1, 2, 3, 4) for src in ("upright", "stable", "unstable") for w in (False, True)
]


@pytest.mark.parametrize("case,src,weighted", CASES)
def test_solvers_agree_with_the_paper(case, src, weighted):
    rng = np.random.default_rng(case * 100 + len(src) + weighted)
    N, T = 30, 0.04
    if src == "upright":
        Ad, Bd = pendulum_upright(T)
        A, B = [Ad] * N, [Bd] * N
    else:
        A, B = random_ltv(rng, N, T, src == "unstable")
    n = 5 if case == 4 else 4
    dx0 = rng.uniform(-0.3, 0.3, n)
    weights = rng.uniform(0.5, 5.0, n) if weighted else None
    p = problem(case, A, B, dx0, lam=0.05, T=T, weights=weights)
    out = solve_both(p)
    Kref, Uref, xNref = paper_dense(case, A, B, dx0, 0.05, T, weights)
    d, s = out["dense"], out["structured"]
    assert len(s["Khat"]) == n and len(s["dU"]) == N and len(s["dx_N"]) == n
    assert rel(s["Khat"], d["Khat"]) < 1e-9
    assert rel(s["dU"], d["dU"]) < 1e-9
    # numpy inverts explicitly: looser, but still the same numbers to many digits.
    assert rel(s["Khat"], Kref) < 1e-7
    assert rel(s["dU"], Uref) < 1e-7
    assert abs(s["dU"][0] + np.dot(s["Khat"], dx0)) <= 1e-9 * np.max(np.abs(s["dU"]))
    if case > 1:
        scale = max(np.max(np.abs(dx0)), np.max(np.abs(Uref)))
        assert np.max(np.abs(s["dx_N"])) < 1e-8 * scale
    else:
        assert rel(s["dx_N"], xNref) < 1e-7


def test_default_solver_is_structured_and_flag_wins():
    A, B = pendulum_upright(0.04)
    p = problem(3, [A] * 10, [B] * 10, [0.1, 0.0, 0.0, 0.0])
    default = gain(p)
    structured = gain(dict(p, solver="structured"))
    assert default.returncode == 0 and default.stdout == structured.stdout
    forced = gain(dict(p, solver="structured"), "--solver", "dense")
    dense = gain(dict(p, solver="dense"))
    assert forced.stdout == dense.stdout


def test_floats_round_trip_with_17_digits():
    A, B = pendulum_upright(0.04)
    r = gain(problem(2, [A] * 12, [B] * 12, [0.1, 0.05, 0.0, 0.0]))
    assert r.returncode == 0
    out = json.loads(r.stdout)
    Kref = paper_dense(2, [A] * 12, [B] * 12, [0.1, 0.05, 0.0, 0.0], 0.0, 0.04)[0]
    assert rel(out["Khat"], Kref) < 1e-8
    # At least 15 significant digits written for a generic number.
    first = r.stdout.split("[", 1)[1].split(",", 1)[0].lstrip("-").replace(".", "")
    assert len(first.split("e")[0].lstrip("0")) >= 15


def test_help():
    r = subprocess.run([_binary(), "gain", "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    assert "usage: pendulum-mpc gain" in r.stdout and "Khat" in r.stdout


def _good():
    A, B = pendulum_upright(0.04)
    return problem(3, [A] * 6, [B] * 6, [0.1, 0.0, 0.0, 0.0])


def _with(**kw):
    p = _good()
    for k, v in kw.items():
        if v is _DROP:
            p.pop(k)
        else:
            p[k] = v
    return p


_DROP = object()

BAD = [
    ("case", _with(case=_DROP)),
    ("case", _with(case=0)),
    ("case", _with(case=5)),
    ("case", _with(case=2.5)),
    ("case", _with(case="3")),
    ("lambda", _with(**{"lambda": -0.1})),
    ("lambda", _with(**{"lambda": "big"})),
    ("lambda", _with(**{"lambda": _DROP})),
    ("T", dict(_with(case=4, dx0=[0.1, 0, 0, 0, 0]), T="x")),
    ("T", {k: v for k, v in _with(case=4, dx0=[0.1, 0, 0, 0, 0]).items() if k != "T"}),
    ("T", _with(T=-0.04)),
    ("A", _with(A=_DROP)),
    ("A", _with(A="no")),
    ("A", _with(A=[])),
    ("A", _with(A=[[[1, 0, 0, 0]] * 3] * 6)),
    ("A", _with(A=[[[1, 0, 0, "x"]] * 4] * 6)),
    ("A", _with(A=[[[1, 0, 0]] * 4] * 6)),
    ("A", _with(A=[np.eye(4).tolist()] * 201, B=[[0, 0, 0.1, -0.1]] * 201)),
    ("B", _with(B=_DROP)),
    ("B", _with(B=[[0, 0, 0.1, -0.1]] * 5)),
    ("B", _with(B=[[0, 0, 0.1]] * 6)),
    ("B", _with(B=[[0, 0, None, 0.1]] * 6)),
    ("dx0", _with(dx0=_DROP)),
    ("dx0", _with(dx0=[0.1, 0.0, 0.0])),
    ("dx0", _with(case=4)),
    ("dx0", _with(dx0=[0.1, 0.0, True, 0.0])),
    ("weights", _with(weights=[1, 1, 1])),
    ("weights", _with(weights=[1, 1, -1, 1])),
    ("weights", _with(weights="diag")),
    ("solver", _with(solver="qp")),
]


@pytest.mark.parametrize("key,p", BAD, ids=[f"{k}-{i}" for i, (k, _) in enumerate(BAD)])
def test_bad_input_names_the_key(key, p):
    r = gain(p)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert f'"{key}"' in r.stderr, r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("text", ["", "{", "[1, 2]", "3", "{\"case\": 1,}"])
def test_not_a_json_object(text):
    r = gain(text)
    assert r.returncode == 2
    assert "JSON" in r.stderr


def test_unknown_argument():
    r = gain(_good(), "--bogus")
    assert r.returncode == 2 and "--bogus" in r.stderr


def test_singular_problem_fails_with_status_1():
    A, B = pendulum_upright(0.04)
    r = gain(problem(2, [A] * 3, [B] * 3, [0.1, 0.0, 0.0, 0.0]))
    assert r.returncode == 1
    assert "singular" in r.stderr
