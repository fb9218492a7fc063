"""pendulum-web's start and stop, in order: the command line, the settings and their checks, the
bus (inside a demo's network namespace with --demo), the page's model, the Foxglove server, the
HTTP server; then serve until SIGTERM or SIGINT, and the same list in reverse."""
import argparse
import asyncio
import json
import os
import signal
import socket
import sys
import time

import demo_join
import lcm_json
import pendulum_ini
from pendulum_ini import EX_CONFIG, EX_USAGE, ConfigError
from pendulum_web import model as M
from pendulum_web import settings as S

HERE = os.path.dirname(os.path.abspath(__file__))
STATIC_DIRS = [os.path.join(HERE, "..", "static")]
# uPlot, fetched from the npm registry at set-up (tools/lib/setup.sh) or installed beside the
# page by the package.
VENDOR_ENV = "PENDULUM_WEB_VENDOR"

USAGE = """usage: pendulum-web [--config FILE] [--set section.key=value]... [--demo [RUN]]
                    [--netns NAME] [--ready-file FILE] [--check-config] [--help]

The live web view and operator console of a pendulum rig, and its Foxglove WebSocket server:
an ordinary LCM subscriber (every PENDULUM_* channel), serving a page that draws the cart and
the rod from the card's samples (PENDULUM_Q8) and the daemon's messages (PENDULUM_CTRL,
PENDULUM_FORCE, PENDULUM_EVENT, PENDULUM_DRIVE), strip charts against the reference, the
mode and its events, the drive's state and the loop's figures; buttons that send operator
commands (PENDULUM_OPERATOR, signed with the bus key) after a login; recorded runs of a runs
folder, scrubbed with the same charts. See docs/web.md.

  -c, --config FILE     read settings from an INI file (see web/pendulum-web.ini)
  -s, --set S.K=V       override one setting (repeatable; applied after the file)
      --demo [RUN]      join a running tools/demo (the newest without RUN): its bus (inside
                        its network namespace), its bus key, its runs folder
      --netns NAME      open the LCM sockets inside this named network namespace (ip netns)
      --ready-file FILE write {"url", "port", "foxglove_port", "pid"} as JSON once serving
      --check-config    validate, print the effective settings, exit 0 or 78
  -h, --help            this text and every setting

Exit status: 0 stopped by SIGTERM/SIGINT, 1 start-up failure (a port taken, the bus not
reachable), 64 bad command line, 78 invalid configuration (file:line and reason on stderr).

Trust: the page is read-only for anyone who can reach web.listen (loopback by default);
commands need the token of web.token_file (log in on the page, or open /login?token=TOKEN),
then an HTTP-only session cookie; requests from another origin or naming another host are
refused (403), commands without a login (401), and nothing reaches the bus. Under systemd the
token is a credential: LoadCredential=pendulum-web-token:/etc/pendulum/web.token and
web.token_file = pendulum-web-token.

Settings ([section] key: meaning, default, range):
"""


class Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f"pendulum-web: {message} (see --help)", file=sys.stderr)
        sys.exit(EX_USAGE)


def parse_args(argv):
    argv, demo = demo_join.split_demo_option(argv)
    p = Parser(prog="pendulum-web", add_help=False)
    p.add_argument("-c", "--config")
    p.add_argument("-s", "--set", dest="sets", action="append", default=[])
    p.add_argument("--netns")
    p.add_argument("--ready-file")
    p.add_argument("--check-config", action="store_true")
    p.add_argument("-h", "--help", action="store_true")
    a = p.parse_args(argv)
    a.demo = demo
    return a


def vendor_dir():
    for d in (os.environ.get(VENDOR_ENV), os.path.join(HERE, "..", "static", "vendor"),
              os.path.join(HERE, "..", "..", ".cache", "web", "vendor")):
        if d and os.path.exists(os.path.join(d, "uPlot.iife.min.js")):
            return os.path.normpath(d)
    return None


def sd_notify(text):
    """One message to systemd's notification socket, when started as a Type=notify unit."""
    path = os.environ.get("NOTIFY_SOCKET")
    if not path:
        return
    if path.startswith("@"):
        path = "\0" + path[1:]
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as s:
        try:
            s.sendto(text.encode(), path)
        except OSError:
            pass


def demo_sets(a):
    """What --demo changes: the demo's bus, key and runs folder, before the command line's
    --set (which still win)."""
    info = demo_join.find(a.demo or None)
    sets = ["web.lcm_url=" + info.get("lcm_url", "")]
    if info.get("key_file"):
        sets.append("web.key_file=" + info["key_file"])
    sets.append("web.runs=" + os.path.dirname(info["run_dir"]))
    if info.get("daemon_config"):
        sets.append("web.daemon_config=" + info["daemon_config"])
    return info, sets


async def serve(s, r, netns, ready_file, run_name):
    from pendulum_web.bus import Bus
    from pendulum_web.server import Server, log

    model = M.Model(r.q8, history=s["web.history"], chart_period=s["web.chart_period"])
    fox = None
    sinks = [model.add]
    if s["web.foxglove_port"] >= 0:
        from pendulum_web.foxglove_live import FoxgloveBridge
        fox = FoxgloveBridge(s["web.listen"], s["web.foxglove_port"], s["web.foxglove_backlog"],
                             lcm_json.load_schemas())
        sinks.append(fox.on_message)
    try:
        bus = Bus(s["web.lcm_url"], netns, sinks, key=r.key)
    except (OSError, RuntimeError) as e:
        if fox:
            fox.close()
        log(f"cannot open LCM ({s['web.lcm_url'] or 'default URL'}): {e}")
        return 1
    static = os.path.normpath(STATIC_DIRS[0])
    server = Server(s, r, model, bus, static, vendor_dir(),
                    foxglove_port=fox.port if fox else None, run_name=run_name)
    try:
        port = await server.start(s["web.listen"], s["web.port"])
    except OSError as e:
        log(f"cannot listen on {s['web.listen']}:{s['web.port']}: {e.strerror}")
        bus.close()
        if fox:
            fox.close()
        return 1
    bus.start()
    host = s["web.listen"] if ":" not in s["web.listen"] else f"[{s['web.listen']}]"
    url = f"http://{host}:{port}/"
    if server.vendor_dir is None:
        log("warning: no uPlot (run tools/test or tools/demo once: set-up fetches it); the "
            "charts are not drawn")
    log(f"serving {url}" + (f" (Foxglove ws://{host}:{fox.port})" if fox else "") +
        (f", the bus of demo {run_name}" if netns else ""))
    if ready_file:
        with open(ready_file + ".tmp", "w") as fh:
            json.dump({"url": url, "port": port, "foxglove_port": fox.port if fox else None,
                       "pid": os.getpid()}, fh)
        os.replace(ready_file + ".tmp", ready_file)
    sd_notify(f"READY=1\nSTATUS=serving {url}")
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    watchdog = int(os.environ.get("WATCHDOG_USEC", "0")) / 1e6
    try:
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), timeout=watchdog / 2 if watchdog else 3600)
            except asyncio.TimeoutError:
                pass
            if watchdog:
                sd_notify("WATCHDOG=1")
    finally:
        sd_notify("STOPPING=1")
        await server.stop()
        bus.close()
        if fox:
            fox.close()
    return 0


def main(argv):
    a = parse_args(argv)
    if a.help:
        sys.stdout.write(USAGE + S.TABLE.help())
        return 0
    demo_info, extra = None, []
    if a.demo is not None:
        try:
            demo_info, extra = demo_sets(a)
        except demo_join.JoinError as e:
            print(f"pendulum-web: {e}", file=sys.stderr)
            return 1
    try:
        s = S.TABLE.load(a.config, extra + a.sets)
        r = S.check(s)
    except ConfigError as e:
        print(f"pendulum-web: {e}", file=sys.stderr)
        return EX_CONFIG
    if a.check_config:
        sys.stdout.write(s.write())
        print("pendulum-web: configuration is valid", file=sys.stderr)
        return 0
    netns = demo_info["netns"] if demo_info else a.netns
    run_name = demo_info["run"] if demo_info else None
    if netns and not os.path.exists(demo_join.netns_path(netns) if "/" not in netns else netns):
        print(f"pendulum-web: no network namespace {netns}", file=sys.stderr)
        return 1
    return asyncio.run(serve(s, r, netns, a.ready_file, run_name))
