"""pendulum-mpc model and reference: the C model against an independent NumPy writing of the
paper's eq. 30, the Jacobians against central differences, the reference's CSV and JSON, and
the exit status 2 with a message on invalid input."""
import csv
import io
import json
import math
import os
import subprocess

import numpy as np
import pytest

import pendulum_testlib as tl

DEFAULT = dict(m0=4.0, m1=0.36, ls=0.451, theta=0.0111, fr=10.0, c=0.00145, fc=0.0, fc_vel=0.01,
               g=9.81)


def mpc():
    return tl.binary("pendulum-mpc")


def run(args, stdin=""):
    return subprocess.run([mpc()] + args, input=stdin, capture_output=True, text=True,
                          timeout=60)


def f_numpy(x, u, p):
    """Eq. 30 solved for the accelerations: H qdd = (F - friction + m1 ls sin q2 q2d^2,
    m1 ls g sin q2 - c q2d)."""
    q1, q2, q1d, q2d = x
    ml = p["m1"] * p["ls"]
    H = np.array([[p["m0"] + p["m1"], ml * math.cos(q2)],
                  [ml * math.cos(q2), p["theta"] + p["m1"] * p["ls"] ** 2]])
    r = np.array([u + ml * math.sin(q2) * q2d ** 2 - p["fr"] * q1d
                  - p["fc"] * math.tanh(q1d / p["fc_vel"]),
                  ml * p["g"] * math.sin(q2) - p["c"] * q2d])
    qdd = np.linalg.solve(H, r)
    return np.array([q1d, q2d, qdd[0], qdd[1]])


def model(x, u, params=None):
    req = {"x": list(x), "u": u}
    if params is not None:
        req["params"] = params
    r = run(["model"], json.dumps(req))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_model_matches_numpy_and_differences(seed):
    rng = np.random.default_rng(seed)
    p = dict(DEFAULT)
    params = None
    if seed == 3:
        params = {"m1": 0.43, "fc": 2.0, "fc_vel": 0.5}
        p.update(params)
    for _ in range(5):
        x = [rng.uniform(-0.5, 0.5), rng.uniform(-7, 7), rng.uniform(-2, 2), rng.uniform(-10, 10)]
        u = rng.uniform(-40, 40)
        out = model(x, u, params)
        f = np.array(out["f"])
        A = np.array(out["A"])
        B = np.array(out["B"])
        assert A.shape == (4, 4) and f.shape == (4,) and B.shape == (4,)
        np.testing.assert_allclose(f, f_numpy(x, u, p), rtol=1e-12, atol=1e-12)
        An = np.zeros((4, 4))
        for j in range(4):
            h = 1e-6 * (1 + abs(x[j]))
            xp = np.array(x, float); xm = np.array(x, float)
            xp[j] += h; xm[j] -= h
            An[:, j] = (f_numpy(xp, u, p) - f_numpy(xm, u, p)) / (2 * h)
        Bn = (f_numpy(x, u + 1e-4, p) - f_numpy(x, u - 1e-4, p)) / 2e-4
        scale = np.maximum(np.abs(An).max(axis=1, keepdims=True), 1e-3)
        assert np.all(np.abs(A - An) <= 1e-6 * scale), (A, An)
        np.testing.assert_allclose(B, Bn, rtol=1e-6, atol=1e-9)


def test_model_output_is_full_precision():
    r = run(["model"], json.dumps({"x": [0, 0.1, 0, 0], "u": 1.0}))
    assert r.returncode == 0
    # %.17g: the doubles round-trip exactly.
    out = json.loads(r.stdout)
    assert out["f"][2] == float(repr(out["f"][2]))
    assert len(repr(out["f"][3]).replace("-", "").replace(".", "")) >= 15


@pytest.mark.parametrize("stdin, word", [
    ("", "JSON"),
    ("[1,2]", "object"),
    ('{"u": 1}', '"x"'),
    ('{"x": [0, 0, 0], "u": 1}', '"x"'),
    ('{"x": [0, 0, "a", 0], "u": 1}', '"x"[2]'),
    ('{"x": [0, 0, 0, 0]}', '"u"'),
    ('{"x": [0, 0, 0, 0], "u": "1"}', '"u"'),
    ('{"x": [0, 0, 0, 0], "u": 1, "params": {"m0": -1}}', "m0"),
    ('{"x": [0, 0, 0, 0], "u": 1, "params": {"mass": 1}}', "mass"),
    ('{"x": [0, 0, 0, 0], "u": 1, "extra": 1}', "extra"),
])
def test_model_invalid_input(stdin, word):
    r = run(["model"], stdin)
    assert r.returncode == 2
    assert word in r.stderr
    assert r.stdout == ""


def test_help():
    for cmd in ("model", "reference"):
        r = run([cmd, "--help"])
        assert r.returncode == 0
        assert "usage" in r.stdout


def rk4(x, u, h, p):
    k1 = f_numpy(x, u, p)
    k2 = f_numpy(x + 0.5 * h * k1, u, p)
    k3 = f_numpy(x + 0.5 * h * k2, u, p)
    k4 = f_numpy(x + h * k3, u, p)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_reference_csv_from_hanging():
    r = run(["reference"])
    assert r.returncode == 0, r.stderr
    rows = list(csv.reader(io.StringIO(r.stdout)))
    assert rows[0] == ["t", "q1", "q2", "q1dot", "q2dot", "u"]
    d = np.array(rows[1:], float)
    assert d[0, 1:5].tolist() == [0.0, math.pi, 0.0, 0.0]
    t_end = d[-1, 0]
    assert t_end < 6.0
    assert np.abs(d[:, 1]).max() < 0.5
    assert np.abs(d[:, 5]).max() <= 40.0
    # Figures on stderr.
    assert "status ok" in r.stderr and "t_end" in r.stderr
    # A ZOH trajectory of the sampled model (the NumPy model rounds differently: 1e-9).
    Tc = d[1, 0] - d[0, 0]
    assert abs(Tc - 0.005) < 1e-12
    for k in range(0, len(d) - 1, 7):
        nxt = rk4(d[k, 1:5], d[k, 5], 0.005, DEFAULT)
        np.testing.assert_allclose(nxt, d[k + 1, 1:5], rtol=0, atol=1e-9)


def test_reference_json_and_out_file(tmp_path):
    out = tmp_path / "ref.json"
    r = run(["reference", "--format", "json", "--x0", "0.1,3.0,0,1", "--out", str(out)])
    assert r.returncode == 0, r.stderr
    j = json.loads(out.read_text())
    assert j["status"] == "ok"
    assert len(j["t"]) == len(j["x"]) == len(j["u"])
    assert j["x"][0] == [0.1, 3.0, 0.0, 1.0]
    assert abs(j["t_end"] - j["t"][-1]) < 1e-12
    assert j["max_abs_force"] == max(abs(u) for u in j["u"])
    assert j["max_abs_q1"] == max(abs(x[0]) for x in j["x"])
    assert j["x_end"][0] == 0 and abs(math.remainder(j["x_end"][1], 2 * math.pi)) < 1e-12


def test_reference_json_stdout_and_input(tmp_path):
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"x0": [0, math.pi, 0, 0], "params": {"m1": 0.4},
                               "config": {"t_max": 12}}))
    r = run(["reference", "--format", "json", "--input", str(inp)])
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    assert j["status"] == "ok" and j["t_end"] < 8


def test_reference_failure_status():
    r = run(["reference", "--track_half", "0.1"])
    assert r.returncode == 1
    assert "status track" in r.stderr


@pytest.mark.parametrize("args, word", [
    (["--format", "xml"], "--format"),
    (["--x0", "1,2,3"], "--x0"),
    (["--x0", "0,pi,0,0"], "--x0"),
    (["--bogus", "1"], "--bogus"),
    (["--n_accel", "abc"], "--n_accel"),
    (["--x0"], "--x0"),
    (["--x0", "0.7,3.14,0,0"], "track"),
    (["--input", "/nonexistent/x.json"], "/nonexistent"),
])
def test_reference_invalid_input(args, word):
    r = run(["reference"] + args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert word in r.stderr
