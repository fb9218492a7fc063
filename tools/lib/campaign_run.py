"""One point of a campaign, where a Dask worker runs it: `pendulum-pair` starts fresh
`pendulumd --lockstep` and `pendulum-sim --lockstep` in a network namespace of their own, and the
point's row of the results table is made from the two programs' summaries (the simulator's
"judge": figures from its true state), never from a recording of the bus.

A worker needs the build (`build/bin`, the generated Python types in `build/python`) and this
folder on its PYTHONPATH; PENDULUM_BUILD_DIR in the worker's environment names its build when
it is not at the client's path (docs/campaigns.md).
"""
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time

import pendulum_bus

# The columns made from a run's summaries, in the table's order, with their SQL types; all but
# the last group are a function of the point's settings alone (lockstep is deterministic).
DETERMINISTIC = (
    ("caught", "INTEGER"),            # the rod up and balanced at the end (judge.upright_at_end)
    ("caught_by_balance", "INTEGER"),  # caught with no swing-up (pendulumd swingups == 0)
    ("swingup_time_s", "REAL"),       # came within judge.up_band of upright then and stayed
    ("first_up_s", "REAL"),           # first within judge.up_band (tools/demo's swing-up time)
    ("rms_angle_rad", "REAL"),        # over the last judge.last s (5 s)
    ("max_angle_rad", "REAL"),
    ("rms_cart_m", "REAL"),
    ("rms_force_n", "REAL"),          # the applied force, about zero
    ("max_travel_m", "REAL"),         # max |cart position|, the whole run
    ("max_force_n", "REAL"),
    ("endstop_hits", "INTEGER"),      # impacts on an end stop (pendulum-sim)
    ("endstop_samples", "INTEGER"),   # samples with the cart against a stop
    ("swingups", "INTEGER"),          # swing-ups planned (pendulumd)
    ("faults", "INTEGER"),            # entries into SAFE (pendulumd)
    ("sim_t_s", "REAL"),              # plant time reached
)
MEASURED = (
    ("compute_p99_us", "REAL"),       # pendulumd's work of one period, p99 (upper bin edge)
    ("compute_mean_us", "REAL"),
    ("wall_s", "REAL"),               # the point's run on its worker, start to row
    ("setup_ms", "REAL"),             # pendulum-pair: namespace, lo, route
    ("ready_ms", "REAL"),             # pendulumd started to READY=1
    ("control_s", "REAL"),            # pendulum-sim started to exit: the lockstep run itself
    ("stop_ms", "REAL"),              # SIGTERM to pendulumd's exit, summary written
    ("worker", "TEXT"),               # host:pid of the Dask worker
    ("build", "TEXT"),                # the binaries' hash (build_id)
    ("finished", "REAL"),             # wall clock, s since the epoch
)
STATUS = (("status", "TEXT"), ("error", "TEXT"))   # "ok" | "failed", and why


class IsolationError(RuntimeError):
    """No network namespace for a run on this worker (the reason says why)."""


class RunTimeout(RuntimeError):
    """The run did not end within its wall-time limit (retried by Dask)."""


def build_dir(client_build):
    return os.environ.get("PENDULUM_BUILD_DIR") or client_build


_build_ids = {}


def build_id(bdir):
    """A short hash of the two programs' binaries: which build made a row."""
    key = tuple((os.path.getmtime(os.path.join(bdir, "bin", b)), b)
                for b in ("pendulumd", "pendulum-sim"))
    if (bdir, key) not in _build_ids:
        h = hashlib.sha256()
        for b in ("pendulumd", "pendulum-sim"):
            with open(os.path.join(bdir, "bin", b), "rb") as fh:
                h.update(fh.read())
        _build_ids[(bdir, key)] = h.hexdigest()[:12]
    return _build_ids[(bdir, key)]


def scratch_root():
    """Where a run's summaries and logs go while it runs: memory, where there is /dev/shm (the
    summaries are fsync'd)."""
    return "/dev/shm" if os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


_swept = False


def sweep_scratch(root):
    """Once a worker process: the scratch folders of runs whose worker was killed mid-run
    (named by its pid), removed."""
    global _swept
    if _swept:
        return
    _swept = True
    for name in os.listdir(root):
        parts = name.split("-")
        if name.startswith("pendulum-campaign-") and len(parts) > 3 and parts[2].isdigit():
            if not os.path.exists(f"/proc/{parts[2]}"):
                shutil.rmtree(os.path.join(root, name), ignore_errors=True)


def row_from_summaries(d, s):
    """The deterministic columns from pendulumd's and pendulum-sim's summary objects (the
    programs' own `--summary`, or tools/demo's summary.json, which holds both)."""
    j = s["judge"]
    caught = bool(j["upright_at_end"])
    return {
        "caught": int(caught),
        "caught_by_balance": int(caught and d["swingups"] == 0),
        "swingup_time_s": j["up_time"],
        "first_up_s": j["swingup_time"],
        "rms_angle_rad": j["rms_angle_last"],
        "max_angle_rad": j["max_angle_last"],
        "rms_cart_m": j["rms_cart_last"],
        "rms_force_n": j["rms_force_last"],
        "max_travel_m": j["max_abs_cart"],
        "max_force_n": j["max_abs_force"],
        "endstop_hits": s["endstop_hits"],
        "endstop_samples": j["endstop_samples"],
        "swingups": d["swingups"],
        "faults": d["faults"],
        "sim_t_s": s["t"],
    }


def commands(bdir, task, scratch):
    """The two programs' command lines for one point."""
    d = [os.path.join(bdir, "bin", "pendulumd"), "--lockstep",
         "--summary", os.path.join(scratch, "pendulumd.summary.json")]
    for k, v in task["ctl"].items():
        d += ["--set", f"{k}={v}"]
    s = [os.path.join(bdir, "bin", "pendulum-sim"), "--lockstep",
         "--duration", repr(float(task["duration"])),
         "--summary", os.path.join(scratch, "pendulum-sim.summary.json")]
    for k, v in task["sim"].items():
        s += ["--set", f"{k}={v}"]
    return d, s


def _tail(path, n=1500):
    try:
        with open(path, errors="replace") as fh:
            return fh.read()[-n:]
    except OSError:
        return ""


def run_point(task, client_build, timeout, isolation="auto"):
    """Runs one point (`Point.as_task()`), returns its row: the point's id and values, the
    columns above. A run that ended badly is a row with status "failed" and the reason; one
    that could not be isolated or timed out raises, so that Dask retries it elsewhere."""
    t0 = time.monotonic()
    bdir = build_dir(client_build)
    sweep_scratch(scratch_root())
    scratch = tempfile.mkdtemp(prefix=f"pendulum-campaign-{os.getpid()}-", dir=scratch_root())
    try:
        d, s = commands(bdir, task, scratch)
        env = dict(os.environ, LCM_DEFAULT_URL=pendulum_bus.LCM_URL)
        pair = [os.path.join(bdir, "bin", "pendulum-pair"), "--isolation", isolation,
                "--timeout", repr(float(timeout)), "--log-dir", scratch, "--", *d, "--", *s]
        # A session of its own: a terminal's Ctrl-C is the client's to handle, not the run's
        # (it goes with its worker anyway: PR_SET_PDEATHSIG).
        r = subprocess.run(pair, capture_output=True, text=True, env=env, timeout=timeout + 30,
                           start_new_session=True)
        if r.returncode == 2:
            raise IsolationError(r.stderr.strip())
        if r.returncode == 124:
            raise RunTimeout(f"point {task['id']}: no end within {timeout:g} s of wall time")
        times = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {}
        row = {"id": task["id"], **task["values"]}
        row.update({
            "setup_ms": times.get("setup_us", 0) / 1e3, "ready_ms": times.get("daemon_ready_us", 0) / 1e3,
            "control_s": times.get("sim_us", 0) / 1e6, "stop_ms": times.get("stop_us", 0) / 1e3,
            "worker": f"{socket.gethostname()}:{os.getpid()}", "build": build_id(bdir)})
        sums = {}
        for prog in ("pendulumd", "pendulum-sim"):
            try:
                with open(os.path.join(scratch, prog + ".summary.json")) as fh:
                    sums[prog] = json.load(fh)[prog]
            except (OSError, ValueError, KeyError):
                pass
        if r.returncode == 0 and len(sums) == 2:
            row.update(row_from_summaries(sums["pendulumd"], sums["pendulum-sim"]))
            c = sums["pendulumd"]["compute_us"]
            row.update({"compute_p99_us": c["p99"], "compute_mean_us": c["mean"],
                        "status": "ok", "error": None})
        else:
            why = [r.stderr.strip()] + [f"{p}: {_tail(os.path.join(scratch, p + '.log'))}"
                                        for p in ("pendulumd", "pendulum-sim")]
            row.update({"status": "failed",
                        "error": f"pendulum-pair exit {r.returncode}, statuses {times}: " +
                                 "\n".join(w for w in why if w)})
        row["wall_s"] = time.monotonic() - t0
        row["finished"] = time.time()
        return row
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def probe(client_build, isolation="auto"):
    """On a worker: whether a run can be isolated there. @return (host, None) or (host, why)."""
    bdir = build_dir(client_build)
    pair = os.path.join(bdir, "bin", "pendulum-pair")
    host = f"{socket.gethostname()}:{os.getpid()}"
    if not os.access(pair, os.X_OK):
        return host, f"no {pair} on this worker (build there, or set PENDULUM_BUILD_DIR)"
    r = subprocess.run([pair, "--check", "--isolation", isolation], capture_output=True, text=True)
    return host, None if r.returncode == 0 else r.stderr.strip()


def ignore_sigint():
    """On a LocalCluster's worker: a terminal's Ctrl-C is the client's (it stops the workers
    itself), not a traceback from each worker."""
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the worker's main thread: leave it
        return False
    return True
