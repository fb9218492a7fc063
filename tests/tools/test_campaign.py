"""tools/campaign as a user runs it: bad specs stopped before anything runs; a small campaign
(grid and random) on its own LocalCluster, its table, maps, report and summary, two of its
points run again with their tools/demo command and equal to their rows; the same kind of
campaign on a real `dask scheduler` with two `dask worker` processes this test starts on
loopback, one of them killed with SIGKILL mid-campaign, then a campaign interrupted and started
again: every point in the table once. pendulum-pair's own exits."""
import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time

import pytest
import pendulum_testlib as tl
import campaign_run
import campaign_spec as cs

CAMPAIGN = os.path.join(tl.source_dir(), "tools", "lib", "campaign.py")
DASK = os.path.join(os.path.dirname(sys.executable), "dask")

SPEC = """title = "test campaign"
duration = 10
[fixed]
"sim.noise.pend_std" = 0.001
[grid]
"sim.sim.x0_q2" = [0.05, 0.4]
"ctl.mpc.case" = [3, 4]
[random]
count = {count}
seed = {seed}
"sim.plant.fc" = {{ uniform = [0.0, 2.0] }}
"sim.plant.m1" = {{ normal = [0.36, 0.03] }}
"""

needs_netns = pytest.mark.skipif(not tl.can_make_netns(),
                                 reason="missing: netns (root and ip, for the runs' namespaces)")


def write_spec(tmp_path, name="spec.toml", count=4, seed=1, text=None):
    p = tmp_path / name
    p.write_text(text if text is not None else SPEC.format(count=count, seed=seed))
    return str(p)


def campaign(spec, out, *args, timeout=300, wait=True):
    cmd = [sys.executable, CAMPAIGN, spec, "--out", str(out), "--build", tl.build_dir(), *args]
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def rows(out):
    db = sqlite3.connect(os.path.join(out, "results.sqlite"))
    db.row_factory = sqlite3.Row
    got = [dict(r) for r in db.execute("SELECT * FROM results")]
    db.close()
    return got


def spec_points(path):
    return cs.Spec(path, cs.Programs(tl.build_dir())).points()


def leftovers():
    """Programs of a campaign's runs still alive (their summaries live in its scratch dirs)."""
    found = []
    for pid in os.listdir("/proc"):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if "pendulum-campaign-" in cmd and tl.build_dir() in cmd:
            found.append((pid, cmd))
    return found


# ---- bad specs ----

@pytest.mark.parametrize("text,line,reason", [
    ('duration = 10\n[grid]\n"sim.plant.mass" = [1, 2]\n', 3, "pendulum-sim has no setting plant.mass"),
    ('duration = 10\n[grid]\n"ctl.mpc.horizon" = [10, 500]\n', 3, "outside [2, 200]"),
    ('duration = 10\n[grid]\n"sim.plant.m1" = []\n', 3, "empty grid"),
    ('duration = 10\n[fixed]\n"sim.sim.mode" = "realtime"\n', 3, "set by the campaign itself"),
    ('duration = 10\n[random]\ncount = 3\n"sim.plant.fc" = {uniform = [-1, 1]}\n', 4,
     "outside plant.fc's range [0, 100]"),
    ('duration = 10\nspeed = 3\n', 2, "unknown key"),
    ('duration = 10\n[grid\n', 2, "not TOML"),
    ('duration = 10\n[grid]\n"ctl.mpc.T" = [0.04, 0.043]\n', 3, "not a multiple of the period"),
    ('[random]\ncount = 2\n"sim.delay.mean" = {uniform = [0.0, 0.001]}\n'
     '"sim.delay.jitter" = {uniform = [0.002, 0.003]}\n', 4, "more than the mean"),
])
def test_a_bad_spec_names_its_file_line_and_key(tmp_path, text, line, reason):
    path = write_spec(tmp_path, text=text)
    with pytest.raises(cs.SpecError) as e:
        spec = cs.Spec(path, cs.Programs(tl.build_dir()))
        spec.check_points(spec.points())
    assert e.value.line == line and reason in str(e.value), str(e.value)
    assert str(e.value).startswith(f"{path}:{line}: "), str(e.value)


def test_a_bad_spec_stops_before_anything_runs(tmp_path):
    out = tmp_path / "out"
    bad = write_spec(tmp_path, text='duration = 10\n[grid]\n"sim.plant.mass" = [1, 2]\n')
    r = campaign(bad, out)
    assert r.returncode == 78 and f"{bad}:3: grid.\"sim.plant.mass\"" in r.stderr, r.stderr
    assert not out.exists()
    # A million points: refused without --yes, with the count and the time it would take.
    huge = write_spec(tmp_path, "huge.toml", text='[grid]\n"sim.sim.x0_q2" = [0.1, 0.2]\n'
                      '[random]\ncount = 500000\n"sim.plant.fc" = {uniform = [0, 1]}\n')
    r = campaign(huge, out)
    assert r.returncode == 78 and "1000000 points" in r.stderr and "--yes" in r.stderr, r.stderr
    assert not out.exists()


def test_draws_stay_inside_the_range_and_repeat_with_the_seed(tmp_path):
    # plant.m1 is at least 0.001 kg: a normal about 0.01 with sigma 0.05 falls below it half of
    # the time, and those draws are drawn again (the table's range, not a pile at its end).
    text = ('[random]\ncount = 200\nseed = 7\n"sim.plant.m1" = {normal = [0.01, 0.05]}\n'
            '"ctl.mpc.horizon" = {uniform = [10, 20]}\n')
    pts = spec_points(write_spec(tmp_path, text=text))
    m1 = [p.values["sim.plant.m1"] for p in pts]
    hz = [p.values["ctl.mpc.horizon"] for p in pts]
    assert len(pts) == 200 and min(m1) >= 0.001 and sum(x == 0.001 for x in m1) == 0
    assert all(isinstance(h, int) and 10 <= h <= 20 for h in hz) and len(set(hz)) == 11
    again = spec_points(write_spec(tmp_path, "again.toml", text=text))
    assert [p.id for p in again] == [p.id for p in pts]


# ---- pendulum-pair ----

def pair(*args, **kw):
    return subprocess.run([tl.binary("pendulum-pair"), *args], capture_output=True, text=True,
                          timeout=60, **kw)


@needs_netns
def test_pendulum_pair_runs_one_point_and_says_where_its_time_went(tmp_path):
    task = {"id": "t", "duration": 2.0, "ctl": {"loop.realtime": "off"},
            "sim": {"sim.truth": "none"}, "values": {}}
    d, s = campaign_run.commands(tl.build_dir(), task, str(tmp_path))
    r = pair("--log-dir", str(tmp_path), "--", *d, "--", *s, env=dict(
        os.environ, LCM_DEFAULT_URL=tl.LCM_URL))
    assert r.returncode == 0, (r.stderr, (tmp_path / "pendulumd.log").read_text())
    t = json.loads(r.stdout)
    assert t["ready"] and t["daemon_status"] == 0 and t["sim_status"] == 0, t
    assert 0 < t["sim_us"] < 20e6 and t["daemon_ready_us"] > 0, t
    sim = json.loads((tmp_path / "pendulum-sim.summary.json").read_text())["pendulum-sim"]
    assert sim["t"] == pytest.approx(2.0) and sim["truth_sent"] == 0, sim
    assert sim["judge"]["samples_truth"] == 401, sim["judge"]
    # A daemon that exits at once, a command line without its second part, a timeout.
    r = pair("--", "/bin/false", "--", *s)
    assert r.returncode == 1 and not json.loads(r.stdout)["ready"], r.stdout
    assert pair("--", *d).returncode == 64
    r = pair("--timeout", "1", "--", *d, "--", s[0], "--lockstep", "--duration", "1e6")
    assert r.returncode == 124 and json.loads(r.stdout)["timed_out"], r.stdout


@needs_netns
def test_pendulum_pair_without_root():
    """An unprivileged user: a user namespace where the kernel allows one; a plain network
    namespace refused with the reason."""
    nobody = ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]
    r = subprocess.run(nobody + [tl.binary("pendulum-pair"), "--check", "--isolation", "root"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "CLONE_NEWNET" in r.stderr, r.stderr
    r = subprocess.run(nobody + [tl.binary("pendulum-pair"), "--check", "--isolation", "user"],
                       capture_output=True, text=True, timeout=30)
    if r.returncode == 2:
        pytest.skip("missing: user-namespaces (" + r.stderr.strip() + ")")
    assert r.returncode == 0, r.stderr
    # Summaries where that user may write (pytest's folders are root's alone).
    with tempfile.TemporaryDirectory(dir=campaign_run.scratch_root()) as scratch:
        os.chmod(scratch, 0o777)
        task = {"id": "t", "duration": 1.0, "ctl": {"loop.realtime": "off"},
                "sim": {"sim.truth": "none"}, "values": {}}
        d, s = campaign_run.commands(tl.build_dir(), task, scratch)
        r = subprocess.run(nobody + [tl.binary("pendulum-pair"), "--", *d, "--", *s],
                           capture_output=True, text=True, timeout=60,
                           env=dict(os.environ, LCM_DEFAULT_URL=tl.LCM_URL))
        assert r.returncode == 0 and json.loads(r.stdout)["ready"], (r.stdout, r.stderr)
        sim = json.load(open(os.path.join(scratch, "pendulum-sim.summary.json")))
        assert sim["pendulum-sim"]["t"] == pytest.approx(1.0), sim


# ---- a campaign on a LocalCluster ----

DETERMINISTIC = [k for k, _ in campaign_run.DETERMINISTIC]


@needs_netns
def test_a_campaign_on_a_local_cluster(tmp_path):
    spec = write_spec(tmp_path)
    out = tmp_path / "out"
    t0 = time.monotonic()
    r = campaign(spec, out, "--worst", "2")
    print(r.stderr[-3000:])
    assert r.returncode == 0, r.stderr
    print(f"first start: {time.monotonic() - t0:.1f} s")
    pts = spec_points(spec)
    got = rows(out)
    assert len(pts) == 16 and sorted(g["id"] for g in got) == sorted(p.id for p in pts)
    assert all(g["status"] == "ok" and g["sim_t_s"] == pytest.approx(10.0) for g in got), got
    # The spec's settings are columns, named as in the spec, with the point's values.
    by_id = {p.id: p for p in pts}
    for g in got:
        for k, v in by_id[g["id"]].values.items():
            assert g[k] == v, (k, g[k], v)
        assert g["compute_p99_us"] > 0 and g["wall_s"] > g["control_s"] > 0, g
    # Near upright it is caught by the balance alone in case 3 and 4; from 0.4 rad it swings up.
    near = [g for g in got if g["sim.sim.x0_q2"] == 0.05]
    assert all(g["caught_by_balance"] == 1 and g["swingups"] == 0 for g in near), near
    # Two points run again with their tools/demo command: the same deterministic columns.
    s = json.loads((out / "summary.json").read_text())
    assert s["schema"] == 1 and s["program"] == "tools/campaign", s
    c = s["tools/campaign"]
    assert c["points"] == 16 and c["ok"] == 16 and c["caught"] == sum(g["caught"] for g in got)
    assert c["figures"]["rms_angle_rad"]["n"] == 16, c["figures"]
    assert len(c["worst"]) == 2 and all(w["agrees"] for w in c["worst"]), c["worst"]
    for w in c["worst"]:
        assert w["command"].startswith("tools/demo --lockstep --drive lcm --duration 10.0 "), w
        demo = json.loads((out / "worst" / w["id"] / "summary.json").read_text())
        again = campaign_run.row_from_summaries(demo["pendulumd"], demo["pendulum-sim"])
        row = next(g for g in got if g["id"] == w["id"])
        assert {k: row[k] for k in DETERMINISTIC} == again, (row, again)
        # The demo's own figures from its recorded truth agree with the summary's.
        assert demo["run"]["log_complete"] and not demo["run"]["judge_disagreements"], demo["run"]
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 2 + 2 and "<img src='maps/" not in page
    assert (out / "maps" / "settings.png").exists()
    # Started again: every point done, nothing run.
    finished = {g["id"]: g["finished"] for g in got}
    r = campaign(spec, out, "--no-report")
    assert r.returncode == 0 and "16 done already, 0 to run" in r.stderr, r.stderr
    assert {g["id"]: g["finished"] for g in rows(out)} == finished
    assert leftovers() == []


# ---- a real scheduler and two workers ----

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Cluster:
    """`dask scheduler` and `dask worker`s on loopback, stopped by their PIDs."""

    def __init__(self, tmp_path):
        self.port = free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.tmp = tmp_path
        self.procs = []
        self.scheduler = self._start("scheduler", [DASK, "scheduler", "--host", "127.0.0.1",
                                                   "--port", str(self.port), "--no-dashboard"])
        self.workers = []

    def _start(self, name, cmd):
        log = open(self.tmp / f"{name}-{len(self.procs)}.log", "w")
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def add_worker(self):
        # No nanny: a worker killed stays dead, and its runs must be done by the other.
        w = self._start("worker", [DASK, "worker", self.address, "--nthreads", "1",
                                   "--no-nanny", "--no-dashboard", "--host", "127.0.0.1"])
        self.workers.append(w)
        return w

    def wait_workers(self, n, timeout=60):
        from dask.distributed import Client
        with Client(self.address, timeout="30s") as c:
            c.wait_for_workers(n, timeout=timeout)

    def close(self):
        for p in reversed(self.procs):
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def wait_rows(out, n, proc, timeout=120):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and proc.poll() is None:
        try:
            if len(rows(out)) >= n:
                return True
        except sqlite3.Error:
            pass
        time.sleep(0.1)
    return False


@needs_netns
def test_a_campaign_on_a_scheduler_and_workers_killed_and_interrupted(tmp_path):
    cluster = Cluster(tmp_path)
    try:
        a, b = cluster.add_worker(), cluster.add_worker()
        cluster.wait_workers(2)
        # 24 points of 10 s; after the first few rows one worker is killed mid-run.
        spec = write_spec(tmp_path, count=6, seed=2)
        out = tmp_path / "killed"
        p = campaign(spec, out, "--scheduler", cluster.address, "--no-report", wait=False)
        assert wait_rows(out, 4, p), p.communicate()[0]
        a.send_signal(signal.SIGKILL)
        a.wait()
        log, _ = p.communicate(timeout=300)
        print(log[-3000:])
        assert p.returncode == 0, log
        pts = spec_points(spec)
        got = rows(out)
        assert len(got) == len(pts) == 24 and {g["id"] for g in got} == {p.id for p in pts}
        assert all(g["status"] == "ok" for g in got), [g["error"] for g in got if g["error"]]
        workers = {g["worker"] for g in got}
        assert len(workers) == 2, workers  # both took runs, the survivor the rest
        assert leftovers() == []
        # The killed worker's run left its scratch folder; the next worker to start sweeps it.
        killed = [n for n in os.listdir(campaign_run.scratch_root())
                  if n.startswith(f"pendulum-campaign-{a.pid}-")]

        # Interrupted (SIGINT, as Ctrl-C) after a few rows, and started again.
        cluster.add_worker()
        cluster.wait_workers(2)
        spec = write_spec(tmp_path, "again.toml", count=6, seed=3)
        out = tmp_path / "interrupted"
        p = campaign(spec, out, "--scheduler", cluster.address, "--no-report", wait=False)
        assert wait_rows(out, 4, p), p.communicate()[0]
        p.send_signal(signal.SIGINT)
        log, _ = p.communicate(timeout=60)
        assert p.returncode == 130 and "interrupted" in log, log
        first = {g["id"]: g["finished"] for g in rows(out)}
        assert 4 <= len(first) < 24, len(first)
        r = campaign(spec, out, "--scheduler", cluster.address, "--no-report")
        assert r.returncode == 0, r.stderr
        assert f"{len(first)} done already, {24 - len(first)} to run" in r.stderr, r.stderr
        got = rows(out)
        assert len(got) == 24 and {g["id"] for g in got} == {p.id for p in spec_points(spec)}
        assert all(g["status"] == "ok" for g in got)
        # The rows of the first start were kept, not run again.
        assert all(g["finished"] == first[g["id"]] for g in got if g["id"] in first)
        assert not [n for n in killed if os.path.exists(os.path.join(campaign_run.scratch_root(), n))]
        db = sqlite3.connect(os.path.join(out, "results.sqlite"))
        sessions = db.execute("SELECT skipped, ran, interrupted FROM sessions ORDER BY started")
        assert [tuple(s) for s in sessions] == [(0, len(first), 1), (len(first), 24 - len(first), 0)]
        db.close()
        assert leftovers() == []
    finally:
        cluster.close()
