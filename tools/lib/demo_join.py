"""A running tools/demo that other terminals can join (tools/spy, tools/ctl and pendulum-web with
`--demo [RUN]`).

Each demo puts its bus in a network namespace of its own, named `pendulum-RUN` (`ip netns add`,
so `ip netns list` shows it), and registers itself in REGISTRY (/run/pendulum/demos): RUN.json
says where its run folder is, its LCM URL, its bus key file and its web view; RUN.lock is held
with flock(2) for as long as the demo lives. The lock is what tells a live demo from a dead one:
the kernel releases it however the demo ends, SIGKILL included, so a namespace whose lock is free
is stale and the next demo's start removes it; one whose lock is held is never touched.

Joining: a tool either runs inside the namespace (`nsenter --net=/run/netns/pendulum-RUN`, as
tools/spy does), or, like pendulum-web, opens its LCM sockets there and serves its own sockets
(HTTP) from where it was started: `open_lcm` enters the namespace for the one thread that creates
the LCM instance, and comes back.
"""
import ctypes
import fcntl
import json
import os
import re
import subprocess
import sys
import time

REGISTRY = os.environ.get("PENDULUM_DEMO_REGISTRY", "/run/pendulum/demos")
NETNS_DIR = "/run/netns"
PREFIX = "pendulum-"
_CLONE_NEWNET = 0x40000000


class JoinError(RuntimeError):
    """No demo to join (or not the one named): the message says what is running."""


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def setns(fd):
    """Moves the calling thread into the network namespace open as `fd`."""
    if _libc().setns(fd, _CLONE_NEWNET) != 0:
        err = ctypes.get_errno()
        raise OSError(err, "setns(CLONE_NEWNET): " + os.strerror(err))


def netns_path(name):
    return os.path.join(NETNS_DIR, name)


def _lock_free(path):
    """True when nobody holds the lock file `path` (its demo is gone)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC)
    except FileNotFoundError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


def _processes_in(path):
    """PIDs of processes whose network namespace is the one bound at `path`."""
    try:
        ino = os.stat(path).st_ino
    except OSError:
        return []
    pids = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                if os.stat(f"/proc/{pid}/ns/net").st_ino == ino:
                    pids.append(int(pid))
            except OSError:
                pass
    return pids


def _remove(name, registry=REGISTRY):
    subprocess.run(["ip", "netns", "delete", PREFIX + name], stderr=subprocess.DEVNULL)
    for ext in (".json", ".lock"):
        try:
            os.unlink(os.path.join(registry, name + ext))
        except FileNotFoundError:
            pass


def reap_stale(registry=REGISTRY):
    """Removes the namespaces and registrations of demos that are gone (a SIGKILLed demo's),
    never one whose demo lives. @return the run names removed."""
    removed = []
    names = set()
    if os.path.isdir(registry):
        names |= {f[:-5] for f in os.listdir(registry) if f.endswith(".lock")}
        names |= {f[:-5] for f in os.listdir(registry) if f.endswith(".json")}
    if os.path.isdir(NETNS_DIR):
        names |= {f[len(PREFIX):] for f in os.listdir(NETNS_DIR) if f.startswith(PREFIX)}
    for name in sorted(names):
        lock = os.path.join(registry, name + ".lock")
        if os.path.exists(lock):
            if _lock_free(lock):
                _remove(name, registry)
                removed.append(name)
        elif not _processes_in(netns_path(PREFIX + name)):
            # No registration: a namespace of this name that nothing lives in (a demo killed
            # between creating it and registering) is stale too; one with processes is left.
            _remove(name, registry)
            removed.append(name)
    return removed


def running(registry=REGISTRY):
    """The live demos' registrations, newest first."""
    out = []
    if not os.path.isdir(registry):
        return out
    for f in os.listdir(registry):
        if not f.endswith(".json"):
            continue
        name = f[:-5]
        if _lock_free(os.path.join(registry, name + ".lock")):
            continue
        try:
            with open(os.path.join(registry, f)) as fh:
                info = json.load(fh)
        except (OSError, ValueError):
            continue
        if os.path.exists(info.get("netns_path", "")):
            out.append(info)
    out.sort(key=lambda i: i.get("started", 0), reverse=True)
    return out


def find(name=None, registry=REGISTRY):
    """The registration of the demo `name` (a run name, or its namespace's), or of the newest
    running one; JoinError says what runs otherwise."""
    live = running(registry)
    if name:
        for info in live:
            if name in (info["run"], info["netns"]):
                return info
    elif live:
        return live[0]
    listed = ", ".join(i["run"] for i in live) or "none"
    if name:
        raise JoinError(f"no running demo '{name}' (running: {listed})")
    raise JoinError("no running demo to join (start one with tools/demo --drive lcm; a demo over "
                    "CAN in the guest kernel cannot be joined)")


def _name_for(run_dir, registry):
    base = re.sub(r"[^A-Za-z0-9._-]", "-", os.path.basename(os.path.normpath(run_dir)))[:40]
    base = base.strip(".-") or "run"
    name, n = base, 1
    while (os.path.exists(os.path.join(registry, name + ".lock")) or
           os.path.exists(netns_path(PREFIX + name))):
        n += 1
        name = f"{base}-{n}"
    return name


class Demo:
    """The demo's side: its named namespace, entered by this process, and its registration.
    `create()`, then `publish(**info)` once it knows its URLs, `close()` at the end (also from
    a finally: after Ctrl-C or SIGTERM)."""

    def __init__(self, run_dir, registry=REGISTRY):
        self.run_dir = os.path.abspath(run_dir)
        self.registry = registry
        self.name = None
        self.lock_fd = None
        self.host_netns_fd = None
        self.info = {}

    @property
    def netns(self):
        return PREFIX + self.name

    def create(self):
        """Removes stale demos, registers this one (lock first, so that no other start takes it
        for stale), makes its namespace and moves this process into it, with LCM-ready
        loopback. @return the names of the stale demos removed."""
        os.makedirs(self.registry, mode=0o755, exist_ok=True)
        removed = reap_stale(self.registry)
        self.name = _name_for(self.run_dir, self.registry)
        # Locked before it appears under its name: no other start can find it free.
        lock = os.path.join(self.registry, self.name + ".lock")
        self.lock_fd = os.open(f"{lock}.{os.getpid()}", os.O_RDWR | os.O_CREAT | os.O_CLOEXEC,
                               0o644)
        fcntl.flock(self.lock_fd, fcntl.LOCK_EX)
        os.replace(f"{lock}.{os.getpid()}", lock)
        subprocess.run(["ip", "netns", "add", self.netns], check=True)
        self.host_netns_fd = os.open("/proc/self/ns/net", os.O_RDONLY | os.O_CLOEXEC)
        fd = os.open(netns_path(self.netns), os.O_RDONLY | os.O_CLOEXEC)
        try:
            setns(fd)
        finally:
            os.close(fd)
        import pendulum_bus
        pendulum_bus.setup_loopback_multicast()
        self.info = {"run": self.name, "netns": self.netns, "netns_path": netns_path(self.netns),
                     "run_dir": self.run_dir, "pid": os.getpid(), "started": time.time()}
        return removed

    def publish(self, **info):
        """Writes the registration (atomically) with `info` added: lcm_url, key_file, web."""
        self.info.update(info)
        path = os.path.join(self.registry, self.name + ".json")
        with open(path + ".tmp", "w") as fh:
            json.dump(self.info, fh, indent=1)
        os.replace(path + ".tmp", path)

    def in_host_netns(self):
        """A preexec_fn for a child that serves the host (pendulum-web): back in the namespace
        the demo was started from, where a browser on this host can reach it."""
        fd = self.host_netns_fd
        return lambda: setns(fd)

    def close(self):
        """Deletes the namespace and the registration. The processes still in it keep it until
        they end; nobody can join it any more."""
        if self.name is None:
            return
        _remove(self.name, self.registry)
        if self.lock_fd is not None:
            os.close(self.lock_fd)
            self.lock_fd = None
        if self.host_netns_fd is not None:
            os.close(self.host_netns_fd)
            self.host_netns_fd = None
        self.name = None


def join_lines(info, web_url=None):
    """What the demo prints first: how to join it from another terminal."""
    run = info["run"]
    lines = [f"[demo] join this run from another terminal (run {run}, network namespace "
             f"{info['netns']}; `ip netns list` shows it):",
             f"[demo]   tools/spy --demo={run}          lcm-spy on its bus",
             f"[demo]   tools/ctl --demo={run} stop     arm, disarm, stop, start, fault-reset; "
             f"`events` prints its events",
             f"[demo]   tools/web --demo={run}          a web view of its own (pendulum-web)",
             "[demo]   (--demo alone: the newest running demo)"]
    return lines


class _Joined:
    def __init__(self, path):
        self.path = path
        self.back = None

    def __enter__(self):
        self.back = os.open("/proc/thread-self/ns/net", os.O_RDONLY | os.O_CLOEXEC)
        fd = os.open(self.path, os.O_RDONLY | os.O_CLOEXEC)
        try:
            setns(fd)
        finally:
            os.close(fd)
        return self

    def __exit__(self, *exc):
        try:
            setns(self.back)
        finally:
            os.close(self.back)


def joined(netns):
    """Context manager: this thread inside `netns` (a name or a path), back after."""
    return _Joined(netns if "/" in netns else netns_path(netns))


def open_lcm(url, netns=None, subscribe=None):
    """An lcm.LCM on `url` whose sockets live in `netns` (None: here). `subscribe`, a list of
    (channel regex, handler), is subscribed inside too: liblcm opens its receive socket at the
    first subscription. @return (lc, subscriptions)."""
    import lcm
    if netns is None:
        lc = lcm.LCM(url) if url else lcm.LCM()
        return lc, [lc.subscribe(ch, h) for ch, h in (subscribe or ())]
    with joined(netns):
        lc = lcm.LCM(url) if url else lcm.LCM()
        subs = [lc.subscribe(ch, h) for ch, h in (subscribe or ())]
    return lc, subs


def split_demo_option(argv, commands=()):
    """Takes `--demo`, `--demo=RUN` or `--demo RUN` out of argv. A word after a bare --demo is
    its RUN unless it is an option or one of `commands` (tools/ctl's). @return (argv, RUN):
    RUN None without --demo, "" for the newest."""
    out, run = [], None
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--demo":
            run = ""
            nxt = argv[i + 1] if i + 1 < len(argv) else None
            if nxt is not None and not nxt.startswith("-") and nxt not in commands:
                run = nxt
                i += 1
        elif a.startswith("--demo="):
            run = a[len("--demo="):]
        else:
            out.append(a)
        i += 1
    return out, run


def main(argv):
    """`demo_join.py resolve [RUN]`: the shell words NETNS=... LCM_URL=... KEY_FILE=... of a running
    demo (tools/spy); `demo_join.py list`: the running demos."""
    if argv[:1] == ["list"]:
        for info in running():
            print(f"{info['run']}\t{info['netns']}\t{info['run_dir']}\t"
                  f"{(info.get('web') or {}).get('url', '-')}")
        return 0
    if argv[:1] == ["resolve"]:
        import shlex
        try:
            info = find(argv[1] if len(argv) > 1 else None)
        except JoinError as e:
            print(str(e), file=sys.stderr)
            return 1
        for k, v in (("NETNS_PATH", info["netns_path"]), ("LCM_URL", info.get("lcm_url", "")),
                     ("KEY_FILE", info.get("key_file", "")), ("RUN", info["run"])):
            print(f"{k}={shlex.quote(v)}")
        return 0
    print("usage: demo_join.py resolve [RUN] | list", file=sys.stderr)
    return 64


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
