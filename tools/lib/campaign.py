"""tools/campaign: thousands of lockstep runs of the real processes, scheduled by Dask, into one
results table, with maps of where the controller holds and a report.

    tools/campaign SPEC --out DIR [--scheduler tcp://HOST:8786] [--workers N] [--yes] ...

The spec (TOML, campaign_spec.py) is read and every point checked against the programs' own
settings tables before anything runs. Each point is one `pendulum-pair` run on a Dask worker
(campaign_run.py): fresh `pendulumd` and `pendulum-sim` in lockstep, in a network namespace of
their own. Rows go into DIR/results.sqlite as they come (campaign_db.py); started again, the
campaign skips the points that are done. At the end: DIR/report.html, DIR/summary.json and the
maps in DIR/maps/ (campaign_report.py). docs/campaigns.md is the manual.
"""
import argparse
import logging
import math
import os
import signal
import sys
import time

import campaign_spec as cs

EXIT_USAGE, EXIT_CONFIG, EXIT_UNAVAILABLE, EXIT_INTERRUPTED = 64, 78, 69, 130


class Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"{self.prog}: {message}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def options(argv=None):
    p = Parser(prog="tools/campaign", description=__doc__.split("\n\n")[0],
               formatter_class=argparse.RawDescriptionHelpFormatter, epilog="""\
exit status: 0 every point ran and has its row; 1 some runs failed (their rows say why; run
the campaign again to retry them); 64 bad command line; 69 no worker can run a point (no
network namespace, no build, scheduler unreachable); 78 bad spec (file:line: key: reason);
130 interrupted (the rows so far are kept: start it again to go on).

An existing Dask cluster (workers need this checkout's build at the same path, or
PENDULUM_BUILD_DIR, and root or unprivileged user namespaces):
  .venv/bin/dask scheduler --host 127.0.0.1 --port 8786
  PYTHONPATH=$PWD/build/python:$PWD/tools/lib .venv/bin/dask worker tcp://127.0.0.1:8786 \\
      --nworkers 2 --nthreads 1
  tools/campaign SPEC --out DIR --scheduler tcp://127.0.0.1:8786
The spec (TOML; the manual has it all):
  title = "..."                        optional, the report's title
  duration = 10                        s of plant time per run (default 20)
  scenario = "friction"                optional, a row of tools/lib/scenarios.py to start from
  [fixed]   "sim.noise.pend_std" = 0.001            the same in every point
  [grid]    "sim.sim.x0_q2" = [0.05, 0.2, 0.4]      every combination of the lists
  [random]  count = 50  seed = 1                    count draws, crossed with the grid
            "sim.plant.fc" = { uniform = [0.0, 3.0] }   also normal = [mean, sigma],
            "sim.plant.m1" = { normal = [0.36, 0.03] }  loguniform = [lo, hi], choice = [...]
Keys: ctl.SECTION.KEY (pendulumd --set) and sim.SECTION.KEY (pendulum-sim --set), checked
against both programs' tables before anything runs; a draw outside its setting's range is
drawn again. Rows: DIR/results.sqlite, one per point keyed by the hash of its settings.
The manual: docs/campaigns.md.""")
    p.add_argument("spec", help="the campaign, a TOML file (docs/campaigns.md)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="results.sqlite, report.html, summary.json and maps/ go here; a DIR "
                        "with results already skips the points that are done")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: a LocalCluster of its own)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="LocalCluster workers, one run each at a time (default: one per core, "
                        "%(default)s here)")
    p.add_argument("--yes", action="store_true",
                   help=f"run a campaign of more than {cs.POINTS_WITHOUT_YES} points")
    p.add_argument("--check", action="store_true",
                   help="check the spec and every point, print how many, run nothing")
    p.add_argument("--isolation", choices=("auto", "root", "user"), default="auto",
                   help="each run's network namespace: root (CAP_SYS_ADMIN), user (an "
                        "unprivileged user namespace), auto (root when root; default)")
    p.add_argument("--run-timeout", type=float, default=None, metavar="S",
                   help="wall-time limit of one run (default 60 s + 3 x its duration)")
    p.add_argument("--retries", type=int, default=2, metavar="N",
                   help="Dask retries of a run that timed out or found no namespace (default "
                        "2; a run on a worker that died is moved to another one anyway)")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: the maps, report and summary of the spec's points that "
                        "DIR holds")
    p.add_argument("--no-report", action="store_true", help="no maps, report or summary.json")
    p.add_argument("--worst", type=int, default=3, metavar="N",
                   help="worst points in the report, each run again with tools/demo for its "
                        "plot (default 3; 0: none)")
    p.add_argument("--build", default=None, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def log(msg):
    print(f"[campaign] {msg}", file=sys.stderr, flush=True)


class Progress:
    """Runs done, runs per second and the time left: a bar on a terminal (tqdm), a line every
    few seconds elsewhere (a log)."""

    def __init__(self, total):
        self.total, self.n, self.t0, self.last = total, 0, time.monotonic(), 0.0
        self.caught = self.failed = 0
        self.bar = None
        if sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="run", file=sys.stderr, smoothing=0.05,
                            dynamic_ncols=True)

    def update(self, row):
        self.n += 1
        self.caught += bool(row.get("caught"))
        self.failed += row.get("status") != "ok"
        post = f"caught {self.caught}, failed {self.failed}"
        if self.bar:
            self.bar.set_postfix_str(post, refresh=False)
            self.bar.update(1)
            return
        now = time.monotonic()
        if now - self.last >= 2.0 or self.n == self.total:
            self.last = now
            rate = self.n / max(now - self.t0, 1e-9)
            left = (self.total - self.n) / rate if rate > 0 else math.inf
            log(f"{self.n}/{self.total} runs, {rate:.2f} runs/s, {left:.0f} s left ({post})")

    def close(self):
        if self.bar:
            self.bar.close()


def setting_types(spec, points):
    types = {}
    for k in spec.keys():
        vals = [p.values[k] for p in points]
        if all(isinstance(v, bool) for v in vals) or all(isinstance(v, int) and
                                                         not isinstance(v, bool) for v in vals):
            types[k] = "INTEGER"
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            types[k] = "REAL"
        else:
            types[k] = "TEXT"
    return types


def start_engine(a):
    """The Dask client: an existing scheduler's, or a LocalCluster's of one worker per core."""
    from dask.distributed import Client, LocalCluster
    if a.scheduler:
        try:
            client = Client(a.scheduler, timeout="15s")
            client.wait_for_workers(1, timeout=60)
        except Exception as e:  # OSError, TimeoutError: nothing to run on
            log(f"error: no Dask scheduler with a worker at {a.scheduler}: {e}")
            sys.exit(EXIT_UNAVAILABLE)
        return client, None
    cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def check_workers(client, a):
    """Every worker can isolate a run (and has the build), or the campaign refuses to run."""
    import campaign_run
    try:
        res = client.run(campaign_run.probe, a.build, a.isolation)
    except ModuleNotFoundError as e:
        log(f"error: the workers cannot import the campaign's code ({e}): start them with "
            "PYTHONPATH=BUILD/python:CHECKOUT/tools/lib (docs/campaigns.md)")
        sys.exit(EXIT_UNAVAILABLE)
    bad = {w: why for w, (host, why) in res.items() if why}
    if bad:
        for w, why in bad.items():
            log(f"error: worker {w} cannot run a point: {why}")
        sys.exit(EXIT_UNAVAILABLE)
    return len(res)


def run_points(client, a, todo, db, progress):
    """Each point a Dask task (retried on a timeout; moved on a lost worker), a bounded number
    in flight; each row committed as it comes. @return (ran, failed)."""
    import campaign_run
    from dask.distributed import as_completed
    timeout = a.run_timeout or 60.0 + 3.0 * todo[0].duration
    window = max(64, 8 * a.n_workers)
    pending = iter(todo)
    by_key = {}
    ac = as_completed()

    def submit_next():
        p = next(pending, None)
        if p is None:
            return
        f = client.submit(campaign_run.run_point, p.as_task(), a.build, timeout, a.isolation,
                          key=f"pendulum-point-{p.id}", retries=a.retries, pure=False)
        by_key[f.key] = p
        ac.add(f)

    for _ in range(window):
        submit_next()
    ran = failed = 0
    for f in ac:
        p = by_key.pop(f.key)
        try:
            row = f.result()
        except Exception as e:  # the run's own error after its retries, or KilledWorker
            row = {"id": p.id, **p.values, "status": "failed",
                   "error": f"{type(e).__name__}: {e}", "finished": time.time()}
        f.release()
        db.put(row)
        ran += 1
        failed += row["status"] != "ok"
        progress.update(row)
        submit_next()
    return ran, failed


def main(argv=None):
    a = options(argv)
    a.build = os.path.abspath(a.build or os.path.join(os.path.dirname(__file__), "..", "..",
                                                      "build"))
    t0 = time.monotonic()
    try:
        programs = cs.Programs(a.build)
        spec = cs.Spec(a.spec, programs)
        n = spec.size()
        if n > cs.POINTS_WITHOUT_YES and not a.yes:
            raise cs.SpecError(a.spec, None, None,
                               f"{n} points, more than {cs.POINTS_WITHOUT_YES} (at about 5 runs a "
                               f"second, {n / 5 / 3600:.1f} hours here): pass --yes to run them")
        points = spec.points()
        if spec.repeated:
            log(f"{spec.repeated} draws repeated a point: {len(points)} points, each once")
    except cs.SpecError as e:
        print(f"tools/campaign: {e}", file=sys.stderr)
        return EXIT_CONFIG
    except RuntimeError as e:
        print(f"tools/campaign: {e}", file=sys.stderr)
        return EXIT_UNAVAILABLE

    if a.report_only:
        import campaign_report
        return campaign_report.write(a.out, a.build, spec=spec, points=points, worst=a.worst,
                                     log=log)

    import campaign_db
    db = None
    if not a.check:
        os.makedirs(a.out, exist_ok=True)
        db = campaign_db.ResultsDB(os.path.join(a.out, "results.sqlite"))
    done = db.done() if db else set()
    todo = [p for p in points if p.id not in done]
    try:
        checked = spec.check_points(todo)
    except cs.SpecError as e:
        print(f"tools/campaign: {e}", file=sys.stderr)
        return EXIT_CONFIG
    log(f"{spec.path}: {len(points)} points of {spec.duration:g} s ({len(spec.grid_cells())} grid "
        f"cells x {spec.count} draws), settings checked ({checked} distinct sets) in "
        f"{time.monotonic() - t0:.1f} s; {len(points) - len(todo)} done already, {len(todo)} to run")
    if a.check:
        return 0

    db.add_setting_columns(spec.keys(), setting_types(spec, points))
    db.record_spec(spec)
    failed = 0
    if todo:
        def on_term(sig, frame):
            raise KeyboardInterrupt
        signal.signal(signal.SIGTERM, on_term)
        client = cluster = None
        progress = None
        sid = None
        ran = 0
        interrupted = True
        try:
            client, cluster = start_engine(a)
            a.n_workers = check_workers(client, a)
            if cluster is not None:
                import campaign_run
                client.run(campaign_run.ignore_sigint)
            where = a.scheduler or f"a LocalCluster of {a.n_workers} workers"
            log(f"running {len(todo)} points on {where}")
            sid = db.start_session(spec, len(points), len(points) - len(todo), a.n_workers,
                                   a.scheduler or "local")
            progress = Progress(len(todo))
            t_run, t_started = time.monotonic(), time.time()
            ran, failed = run_points(client, a, todo, db, progress)
            interrupted = False
        except KeyboardInterrupt:
            pass
        finally:
            if progress:
                progress.close()
            if sid is not None:
                wall = time.monotonic() - t_run
                # What this start put in the table, counted there (an interrupt may come
                # between a row and its count).
                ran, failed = db.ran_since(t_started)
                db.end_session(sid, ran, failed, wall, interrupted)
                if ran:
                    log(f"{ran} runs in {wall:.1f} s: {ran / wall:.2f} runs/s on "
                        f"{a.n_workers} workers")
            if client:
                client.close()
            if cluster:
                cluster.close()
        if interrupted:
            log(f"interrupted: {len(db.done())} of {len(points)} points done; start it again "
                "to run the rest")
            db.close()
            return EXIT_INTERRUPTED
    db.close()
    rc = 1 if failed else 0
    if not a.no_report:
        import campaign_report
        rc = max(rc, campaign_report.write(a.out, a.build, spec=spec, points=points,
                                           worst=a.worst, log=log))
    return rc


if __name__ == "__main__":
    sys.exit(main())
