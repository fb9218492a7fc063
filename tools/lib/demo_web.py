"""tools/demo --web: pendulum-web beside the run, serving the host (where a browser is) while
it listens to the demo's bus (inside the demo's network namespace); a login token made for the
run; and, when the run is over (or, over CAN in the guest kernel, when the guest is back), the
recorded run served until Ctrl-C."""
import json
import os
import secrets
import signal
import sys
import time

import pendulum_hil as hil

ROOT = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
INI = os.path.join(ROOT, "web", "pendulum-web.ini")


def make_token(run_dir):
    """A login token for this run only, in the run folder (mode 600, as pendulum-web wants)."""
    path = os.path.join(run_dir, "web.token")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(secrets.token_urlsafe(24) + "\n")
    os.chmod(path, 0o600)
    return path


class Web:
    """pendulum-web as a child of the demo: `url`, `login_url`, `foxglove_port` once ready."""

    def __init__(self, run_dir, runs_dir, sets=(), demo=None, port=0, preexec=None,
                 daemon_ini=None):
        token_file = make_token(run_dir)
        self.token = open(token_file).read().strip()
        self.ready = os.path.join(run_dir, "web.ready")
        if os.path.exists(self.ready):
            os.unlink(self.ready)
        args = [sys.executable, "-m", "pendulum_web", "--config", INI,
                "--set", f"web.port={port}", "--set", "web.foxglove_port=0",
                "--set", f"web.token_file={token_file}", "--set", f"web.runs={runs_dir}",
                "--set", "web.daemon_config=" + (daemon_ini or
                                                 os.path.join(ROOT, "daemon", "pendulumd.ini")),
                "--ready-file", self.ready]
        if demo is not None:
            args.append(f"--demo={demo}")
        for s in sets:
            args += ["--set", s]
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([os.path.join(ROOT, "web")] +
                                            env.get("PYTHONPATH", "").split(os.pathsep))
        self.proc = hil.Process("pendulum-web", args, run_dir, env, preexec=preexec)
        self.url = self.login_url = self.foxglove_port = None

    def wait_ready(self, timeout=30.0):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if os.path.exists(self.ready):
                with open(self.ready) as fh:
                    r = json.load(fh)
                self.url = r["url"]
                self.login_url = f"{self.url}login?token={self.token}"
                self.foxglove_port = r["foxglove_port"]
                return self
            if not self.proc.alive():
                break
            time.sleep(0.05)
        raise RuntimeError("pendulum-web did not start:\n" + self.proc.output()[-2000:])

    def stop(self):
        return self.proc.stop()


def print_lines(web, run_name=None, recorded=False):
    if recorded:
        print(f"[demo] recorded run: {web.url}#run={run_name}", flush=True)
    else:
        print(f"[demo] live view: {web.url}", flush=True)
    print(f"[demo] login (console buttons): {web.login_url}", flush=True)
    if web.foxglove_port and not recorded:
        print(f"[demo] Foxglove: ws://127.0.0.1:{web.foxglove_port} (Open connection, "
              "Foxglove WebSocket)", flush=True)


def hold(seconds):
    """Serves on for `seconds` (< 0: until Ctrl-C or SIGTERM)."""
    if seconds == 0:
        return
    msg = "until Ctrl-C" if seconds < 0 else f"for {seconds:g} s (--web-hold)"
    print(f"[demo] serving the recorded run {msg}", flush=True)
    try:
        if seconds < 0:
            while True:
                signal.pause()
        time.sleep(seconds)
    except KeyboardInterrupt:
        pass


def serve_recorded(run_dir, seconds, port=0):
    """After a run in the guest kernel: its recording, served on the host."""
    run_dir = os.path.abspath(run_dir)
    web = Web(run_dir, os.path.dirname(run_dir), port=port,
              sets=["web.foxglove_port=-1"]).wait_ready()
    try:
        print_lines(web, os.path.basename(run_dir), recorded=True)
        hold(seconds)
    finally:
        web.stop()
    return 0
