"""tools/figures: docs/figures.md, the measured figures of this machine, made in one command.

Runs each benchmark and figure-measuring test through ctest, one at a time, while it samples
the machine's load; keeps what each wrote (its JSON) with the commit, the time and the load of
its run in build/figures/NAME.json; then writes docs/figures.md from those records, stamped with
the machine (CPU model, cores, kernel, memory) and the commit. The claims the tests hold
(tests/claims.json, tools/claims) end the page. Nothing in it is typed by hand: a digest of the
measured part lets tools_figures tell an edit from a run.

  tools/figures                      run every source, then write docs/figures.md
  tools/figures --only mpc,latency   run these sources again, keep the others' last runs
  tools/figures --render-only        write docs/figures.md from the last runs, run nothing
  tools/figures --list               the sources: name, ctest test, JSON written

It measures on the machine it runs on: a shared or loaded host gives other figures than a quiet
one, which is why each section says what the load was while it ran.
"""
import argparse
import datetime
import hashlib
import json
import os
import platform
import re
import subprocess
import sys
import threading
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
OUT = os.path.join(ROOT, "docs", "figures.md")
BEGIN = "<!-- figures: made by tools/figures from the benchmarks' and tests' JSON; do not edit by hand -->"
DIGEST = "<!-- figures: sha256 %s -->"
END = "<!-- figures: end -->"
CLAIMS_BEGIN = "<!-- claims: made by tools/claims from tests/claims.json; do not edit by hand -->"
CLAIMS_END = "<!-- claims: end -->"


class Source:
    """One figure-measuring test: its ctest name, the JSON it writes (relative to the build),
    what it measures, and which of its figures head the section."""

    def __init__(self, name, test, json_path, title, what, headline):
        self.name, self.test, self.json_path = name, test, json_path
        self.title, self.what, self.headline = title, what, headline


def get(d, *path):
    """d[path[0]][path[1]]..., or None where any step is missing."""
    for p in path:
        if isinstance(d, dict) and p in d:
            d = d[p]
        elif isinstance(d, list) and isinstance(p, int) and -len(d) <= p < len(d):
            d = d[p]
        else:
            return None
    return d


def quantiles(d, unit="us", keys=("p50", "p99", "max")):
    """'p50 12 / p99 40 / max 130 us' of a timing figure (n, min, mean, p50, p99, max)."""
    if not isinstance(d, dict) or not d.get("n", 1):
        return None
    parts = []
    for k in keys:
        v = d.get(k, d.get(k + "_us"))
        if v is not None:
            parts.append("%s %s" % (k, num(v)))
    return " / ".join(parts) + " " + unit if parts else None


def num(v):
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "%.4g" % v
    return str(v)


def head_mpc(d):
    rows = []
    for x in d.get("results", []):
        rows.append(("case %s, %s solver (%s kernel): one period's online work, median / p99"
                     % (x.get("case"), x.get("solver"), x.get("kernel")),
                     "%s / %s us (Jacobians %s + solve %s)"
                     % (num(x.get("online_median_us")), num(x.get("online_p99_us")),
                        num(x.get("ltv_median_us")), num(x.get("solve_median_us")))))
    for c, v in sorted(d.get("dense_over_structured", {}).items()):
        rows.append(("case %s: dense over structured" % c,
                     "%sx online, %sx solve" % (num(v.get("online")), num(v.get("solve")))))
    return rows


def head_latency(d):
    p = d.get("pendulumd", {})
    return [("sample to force (the daemon's)", quantiles(p.get("sample_to_force_us"))),
            ("sample to force (from the log)", quantiles(d.get("log_sample_to_force_us"))),
            ("sample age at use", quantiles(p.get("sample_age_us"))),
            ("wake-up latency", quantiles(p.get("latency_us"))),
            ("cyclictest beside it", quantiles(d.get("cyclictest_us"), keys=("p99", "max"))),
            ("compute of one period", quantiles(p.get("compute_us"), keys=("mean", "p50", "p99", "max"))),
            ("control / the rest of the compute, mean",
             "%s / %s us" % (num(p.get("control_mean_us")), num(p.get("non_control_mean_us")))),
            ("phase locked, card period", "%s, %s s" % (num(p.get("phase_locks")), num(p.get("card_period"))))]


def head_realtime(d):
    f = d.get("figures", {})
    return [("daemon wake-up latency", quantiles(d.get("daemon_latency_us"), keys=("p50", "p99", "max"))),
            ("cyclictest at the same priority and period",
             quantiles(d.get("cyclictest_latency_us"), keys=("p50", "p99", "max"))),
            ("p99 latency, daemon over cyclictest", num(d.get("latency_p99_ratio_daemon_to_cyclictest"))),
            ("compute of one period", quantiles(d.get("daemon_compute_us"), keys=("mean", "p99", "max"))),
            ("swing-up time", num(f.get("swingup_time")) + " s" if f.get("swingup_time") is not None else None),
            ("rms angle, rms cart over the last 5 s",
             "%s rad, %s m" % (num(f.get("rms_angle_last")), num(f.get("rms_cart_last")))),
            ("overruns of periods", "%s of %s" % (num(f.get("overruns")), num(f.get("periods")))),
            ("loop heap allocations, page faults after start",
             "%s, %s" % (num(f.get("loop_allocations")), num(f.get("loop_page_faults"))))]


def head_campaign(d):
    return [("lockstep runs a second, 1 worker / 2 workers",
             "%s / %s" % (num(d.get("runs_per_s_1")), num(d.get("runs_per_s_2")))),
            ("scaling, 2 workers over 1", num(d.get("scaling"))),
            ("one 20 s run through pendulum-pair: control / wall",
             "%s / %s s" % (num(get(d, "pair", "control_s")), num(get(d, "pair", "wall_s"))))]


def head_can(d):
    rt, ls = d.get("realtime", {}), d.get("lockstep", {})
    cyc = d.get("cyclictest_5ms_prio45") or {}
    attacks = d.get("attacks") or []
    rows = [("cyclictest in the same guest (5 ms, FIFO 45), avg / max",
             "%s / %s us" % (num(cyc.get("avg_us")), num(cyc.get("max_us"))) if cyc else None),
            ("SYNC period, mean / std / min / max",
             " / ".join(num(get(d, "sync_period_ms", k)) for k in ("mean", "std", "min", "max")) + " ms"),
            ("PENDULUM_FORCE to the TPDO of the torque applied",
             quantiles(d.get("force_to_tpdo_us"), keys=("p50", "p99", "max"))),
            ("the drive's RPDO watchdog after the bridge died (20 ms set)",
             num(d.get("watchdog_reaction_ms")) + " ms" if d.get("watchdog_reaction_ms") else None),
            ("a dead bridge found by the daemon",
             num(d.get("dead_bridge_found_ms")) + " ms" if d.get("dead_bridge_found_ms") else None),
            ("lockstep over CAN: swing-up time, rms angle over the last 5 s",
             "%s s, %s rad" % (num(ls.get("swingup_time")), num(ls.get("rms_angle_last")))),
            ("real time over CAN: swing-up time, swing-ups", "%s s, %s" % (
                num(rt.get("swingup_time")), num(rt.get("swingups")))),
            ("real time over CAN: wake-up latency", quantiles(rt.get("latency_us"))),
            ("real time over CAN: compute", quantiles(rt.get("compute_us")))]
    for a in attacks:
        rows.append(("attack: " + str(a.get("attack")),
                     "fault after %s ms (%s SYNCs), |F| at most %s N, halted %s" % (
                         num(a.get("time_to_fault_ms")), num(a.get("syncs_to_fault")),
                         num(a.get("max_abs_force_n")), num(a.get("halted")))))
    return rows


def head_guest(d):
    j = d.get("sync_jitter") or {}
    return [("a 5 ms SYNC from SCHED_FIFO: period std, p99 and max deviation",
             "%s / %s / %s us" % (num(j.get("period_std_us")), num(j.get("period_dev_us_p99")),
                                  num(j.get("period_dev_us_max"))) if j else None),
            ("cyclictest beside it, avg / max",
             "%s / %s us" % (num(j.get("cyclictest_avg_us")), num(j.get("cyclictest_max_us")))
             if j else None),
            ("locked memory of the real-time check", num(get(d, "realtime", "vm_lck_kb")) + " kB"
             if get(d, "realtime", "vm_lck_kb") is not None else None)]


def head_web(d):
    rows = []
    for k in ("quiet", "loaded"):
        x = d.get(k) or {}
        rows += [("%s: the daemon's compute, mean / worst p99" % k,
                  "%s / %s us" % (num(x.get("compute_mean_us")), num(x.get("compute_p99_us_max")))),
                 ("%s: page latency" % k,
                  quantiles(x.get("page_latency"), unit="ms", keys=("p50_ms", "p99_ms", "max_ms"))),
                 ("%s: overruns" % k, num(x.get("overruns")))]
    return rows + [("clients", num(d.get("clients"))),
                   ("the rod's largest angle under load", num(d.get("max_angle_loaded")) + " rad"
                    if d.get("max_angle_loaded") is not None else None)]


def head_systemd(d):
    return [("pendulumd: start to active (running)", num(get(d, "start", "seconds")) + " s"
             if get(d, "start", "seconds") is not None else None),
            ("pendulumd: fork to READY=1", num(get(d, "start", "fork_to_ready_s")) + " s"
             if get(d, "start", "fork_to_ready_s") is not None else None),
            ("pendulumd: locked / resident memory while it controls",
             "%s / %s kB" % (num(get(d, "memory", "vmlck_kb")), num(get(d, "memory", "vmrss_kb")))),
            ("frozen: watchdog to a new process", num(get(d, "frozen", "to_new_fork_s")) + " s"
             if get(d, "frozen", "to_new_fork_s") is not None else None),
            ("killed: to a new process", num(get(d, "killed", "to_new_fork_s")) + " s"
             if get(d, "killed", "to_new_fork_s") is not None else None),
            ("systemctl stop", num(get(d, "stop", "unit_stop_s")) + " s"
             if get(d, "stop", "unit_stop_s") is not None else None),
            ("pendulum-canbridge: start to active (running)",
             num(get(d, "bridge", "start", "seconds")) + " s"
             if get(d, "bridge", "start", "seconds") is not None else None),
            ("the whole boot of checks", num(d.get("seconds")) + " s"
             if d.get("seconds") is not None else None)]


SOURCES = [
    Source("mpc", "control_test_bench_mpc", "mpc-figures.json",
           "The online work of one control period", "`pendulum-mpc bench`: N Jacobians along the "
           "swing-up reference and the solve, cases 3 and 4, dense and structured, on one core",
           head_mpc),
    Source("latency", "tools_bench_latency", "latency-figures.json",
           "Sample to force, in real time", "`tools/bench-latency`: the real processes in real "
           "time, cyclictest beside them at the daemon's priority and period", head_latency),
    Source("realtime", "daemon_realtime", "realtime-figures.json",
           "The real-time run beside cyclictest", "`tests/daemon/test_realtime.py`: a swing-up and "
           "balance on the wall clock, SCHED_FIFO, cyclictest at the same priority", head_realtime),
    Source("campaign", "tools_bench_campaign", "campaign-figures.json",
           "A campaign's speed", "`tools/bench-campaign`: lockstep runs on a LocalCluster of one and "
           "of two workers side by side", head_campaign),
    Source("can", "test_can_guest", "can-figures.json",
           "The drive link over CAN, in the guest kernel", "`tests/can/test_can_guest.py`: one guest "
           "boot (user-mode Linux, one CPU): judge its timing only against cyclictest in the same "
           "guest", head_can),
    Source("systemd", "systemd_unit", "systemd-checks/systemd-checks.json",
           "The units under a real systemd", "`tests/system/test_systemd_unit.py`: systemd 252 as "
           "PID 1 in the guest kernel, the daemon's and the bridge's units", head_systemd),
    Source("guest", "guest_kernel", "guest-checks.json",
           "The guest kernel", "`tests/system/test_guest.py`: one boot of the checks of tools/guest",
           head_guest),
    Source("web", "web_load", "web-figures.json",
           "The web view under load", "`tests/web/test_web_load.py`: browsers and Foxglove clients "
           "on a running demo", head_web),
]
BY_NAME = {s.name: s for s in SOURCES}
UNITS = ["pendulumd", "pendulum-cpu-latency", "pendulum-canbridge", "pendulum-web"]


# ---- the machine and the commit ----

def machine():
    cpu = "unknown"
    with open("/proc/cpuinfo") as f:
        m = re.search(r"^model name\s*:\s*(.+)$", f.read(), re.M)
        cpu = m.group(1).strip() if m else cpu
    mem_kb = 0
    with open("/proc/meminfo") as f:
        m = re.search(r"^MemTotal:\s*(\d+) kB", f.read(), re.M)
        mem_kb = int(m.group(1)) if m else 0
    return {"cpu": cpu, "cores": os.cpu_count(), "cores_usable": len(os.sched_getaffinity(0)),
            "kernel": platform.release(), "memory_gb": round(mem_kb / 2 ** 20, 1),
            "os": os_release()}


def os_release():
    try:
        with open("/etc/os-release") as f:
            m = re.search(r'^PRETTY_NAME="?([^"\n]+)"?', f.read(), re.M)
            return m.group(1) if m else "unknown"
    except OSError:
        return "unknown"


def commit():
    def git(*args):
        return subprocess.run(["git", "-C", ROOT, *args], capture_output=True, text=True).stdout
    sha = git("rev-parse", "HEAD").strip()
    # The page this tool writes is not a change of what it measures.
    dirty = any(not l.startswith("??") and not l.endswith(" docs/figures.md")
                for l in git("status", "--porcelain").splitlines())
    return {"sha": sha, "subject": git("log", "-1", "--format=%s").strip(), "dirty": dirty}


def now():
    return datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


class LoadSampler:
    """The 1-minute load average and the share of all cores in use, once a second while a
    source runs (the machine is shared: the figures of a loaded one are not a quiet one's)."""

    def __init__(self):
        self.loads, self.stop = [], threading.Event()
        self.t = threading.Thread(target=self.run, daemon=True)

    @staticmethod
    def cpu_ticks():
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        idle = v[3] + v[4]
        return sum(v) - idle, sum(v)

    def run(self):
        while not self.stop.wait(1.0):
            self.loads.append(os.getloadavg()[0])

    def __enter__(self):
        self.busy0 = self.cpu_ticks()
        self.loads.append(os.getloadavg()[0])
        self.t.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.t.join()
        b1 = self.cpu_ticks()
        total = b1[1] - self.busy0[1]
        self.busy = (b1[0] - self.busy0[0]) / total if total > 0 else None

    def figures(self):
        return {"load1_min": min(self.loads), "load1_max": max(self.loads),
                "load1_mean": sum(self.loads) / len(self.loads),
                "cores_busy": self.busy}


# ---- running a source ----

def record_path(build, name):
    return os.path.join(build, "figures", name + ".json")


def run_source(build, s, log, command=None):
    """Runs the source's test (or @p command in its place); keeps the JSON it wrote with the
    commit, the time and the load. A JSON older than the run is not taken for its figures."""
    path = os.path.join(build, s.json_path)
    t0 = time.time()
    started = now()
    command = command or ["ctest", "--test-dir", build, "-R", "^%s$" % s.test, "--output-on-failure"]
    log(f"[figures] {s.name}: {' '.join(command)} (writes {s.json_path})")
    os.makedirs(os.path.join(build, "figures"), exist_ok=True)
    with open(os.path.join(build, "figures", s.name + ".log"), "w") as out, LoadSampler() as load:
        rc = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT).returncode
    seconds = time.time() - t0
    data = None
    if os.path.exists(path) and os.path.getmtime(path) >= t0:
        with open(path) as f:
            data = json.load(f)
    rec = {"source": s.name, "test": s.test, "json": s.json_path, "started": started,
           "seconds": round(seconds, 1), "ctest_status": rc, "commit": commit(),
           "machine": machine(), "load": load.figures(), "figures": data}
    with open(record_path(build, s.name), "w") as f:
        json.dump(rec, f, indent=1)
    log(f"[figures] {s.name}: {'passed' if rc == 0 else 'FAILED (status %d)' % rc}, "
        f"{seconds:.0f} s, {'figures kept' if data is not None else 'no figures written'}")
    return rec


def security_exposure():
    """systemd-analyze security of each unit as shipped (offline): (unit, level, word)."""
    rows = []
    for u in UNITS:
        unit = os.path.join(ROOT, "daemon", "systemd", u + ".service")
        r = subprocess.run(["systemd-analyze", "security", "--offline=true", unit],
                           capture_output=True, text=True, timeout=120)
        m = re.search(r"Overall exposure level for %s.service:\s*([0-9.]+)\s*(\w+)" % re.escape(u),
                      r.stdout + r.stderr)
        rows.append((u, m.group(1), m.group(2)) if m else (u, None, None))
    return rows


def run_security(build, log):
    log("[figures] security: systemd-analyze security --offline=true of each unit")
    t0, started = time.time(), now()
    with LoadSampler() as load:
        rows = security_exposure()
    rec = {"source": "security", "started": started, "seconds": round(time.time() - t0, 1),
           "commit": commit(), "machine": machine(), "load": load.figures(),
           "figures": {u: {"exposure": lvl, "rating": word} for u, lvl, word in rows}}
    os.makedirs(os.path.join(build, "figures"), exist_ok=True)
    with open(record_path(build, "security"), "w") as f:
        json.dump(rec, f, indent=1)
    return rec


# ---- the page ----

def flatten(d, prefix=""):
    """(path, value) of every number, flag and short string of a JSON object; long lists are
    left out (a histogram, a recording), short ones of scalars joined."""
    out = []
    if isinstance(d, dict):
        for k, v in d.items():
            out += flatten(v, f"{prefix}.{k}" if prefix else str(k))
    elif isinstance(d, list):
        if all(not isinstance(x, (dict, list)) for x in d):
            if len(d) <= 8:
                out.append((prefix, ", ".join(num(x) for x in d)))
        else:
            for i, x in enumerate(d[:16]):
                out += flatten(x, f"{prefix}[{i}]")
    elif d is None or isinstance(d, (bool, int, float)) or (isinstance(d, str) and len(d) <= 80):
        out.append((prefix, "null" if d is None else num(d)))
    return out


def cell(v):
    return str(v).replace("|", "\\|").replace("\n", " ")


def stamp(rec):
    c, ld = rec["commit"], rec["load"]
    busy = ld.get("cores_busy")
    return ("Measured %s, %s s, at commit `%s`%s; the machine's 1-minute load average %s to %s "
            "(mean %s) while it ran, its cores %s busy." %
            (rec["started"], num(rec["seconds"]), c["sha"][:12],
             " (with uncommitted changes)" if c["dirty"] else "",
             "%.2f" % ld["load1_min"], "%.2f" % ld["load1_max"], "%.2f" % ld["load1_mean"],
             "%.0f %%" % (100 * busy) if busy is not None else "(not known)"))


def section(s, rec):
    lines = [f"## {s.title}", "", f"{s.what}; ctest `{s.test}`, JSON `build/{s.json_path}`.", ""]
    if rec is None:
        return lines + [f"Not measured on this machine yet: `tools/figures --only {s.name}`.", ""]
    lines += [stamp(rec), ""]
    if rec.get("ctest_status") not in (0, None):
        lines += [f"The test failed in that run (ctest status {rec['ctest_status']}): its log is "
                  f"`build/figures/{s.name}.log`.", ""]
    if rec["machine"] != machine():
        m = rec["machine"]
        lines += [f"On another machine: {m['cpu']}, {m['cores']} cores, kernel {m['kernel']}.", ""]
    data = rec.get("figures")
    if data is None:
        return lines + ["The test wrote no figures in that run.", ""]
    head = [(k, v) for k, v in s.headline(data) if v is not None and "None" not in str(v)]
    if head:
        lines += ["| figure | measured |", "|---|---|"]
        lines += ["| %s | %s |" % (cell(k), cell(v)) for k, v in head]
        lines.append("")
    rows = flatten(data)
    lines += ["<details><summary>every figure of the JSON (%d)</summary>" % len(rows), "",
              "| figure | value |", "|---|---|"]
    lines += ["| `%s` | %s |" % (cell(k), cell(v)) for k, v in rows]
    lines += ["", "</details>", ""]
    return lines


def security_section(rec):
    lines = ["## The units' exposure", "",
             "`systemd-analyze security --offline=true` of each unit as shipped (0 to 10, lower is "
             "tighter; `daemon_systemd` keeps the daemon's, the latency helper's and the web view's "
             "below 5, \"OK\").", ""]
    if rec is None:
        return lines + ["Not measured on this machine yet: `tools/figures --only security`.", ""]
    lines += [stamp(rec), "", "| unit | exposure | rating |", "|---|---|---|"]
    lines += ["| %s | %s | %s |" % (u, v.get("exposure"), v.get("rating"))
              for u, v in rec["figures"].items()]
    return lines + [""]


def measured_part(records):
    m, c = machine(), commit()
    lines = ["Made by `tools/figures` on %s at commit `%s` (%s)%s." %
             (now(), c["sha"][:12], c["subject"], ", with uncommitted changes" if c["dirty"] else ""),
             "", "The machine: %s, %d cores (%d usable here), %s GB of memory, kernel %s, %s." %
             (m["cpu"], m["cores"], m["cores_usable"], num(m["memory_gb"]), m["kernel"], m["os"]),
             "",
             "Each section is one run of one benchmark or test, with when it ran, at which commit, "
             "and how loaded the machine was meanwhile: the machines of this project are shared, "
             "and a loaded one gives longer tails than a quiet one. Benchmarks report; they do not "
             "fail on speed. Regenerate the page with `tools/figures` (a run of every source, "
             "about a quarter of an hour), one section with `tools/figures --only NAME`.", ""]
    for s in SOURCES:
        lines += section(s, records.get(s.name))
    lines += security_section(records.get("security"))
    return "\n".join(lines)


def claims_part():
    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import importlib.machinery
    import importlib.util
    loader = importlib.machinery.SourceFileLoader("claims_tool", os.path.join(ROOT, "tools", "claims"))
    spec = importlib.util.spec_from_loader("claims_tool", loader)
    tool = importlib.util.module_from_spec(spec)
    loader.exec_module(tool)
    return "\n".join([
        "## The figures the tests hold", "",
        "Every limit a test puts on a control figure comes from `tests/claims.json`, beside the "
        "figure it was measured as: at most 3x the claim, or a physical bound that says why; a "
        "deterministic test also fails when it does far better than its claim (under a third), so "
        "that a claim never goes stale ([tests.md](tests.md)). `tools/claims --write` makes this "
        "table from that file, and `tools_claims` checks that it is the one the file makes.", "",
        CLAIMS_BEGIN, tool.table(), CLAIMS_END, ""])


def digest(text):
    return hashlib.sha256(text.encode()).hexdigest()


def page(records):
    body = measured_part(records)
    return "\n".join(["# Measured figures", "", BEGIN, DIGEST % digest(body), "", body, END, "",
                      claims_part()])


def check_page(text):
    """None if the measured part of @p text is what tools/figures wrote, else the reason."""
    m = re.search(re.escape(BEGIN) + r"\n" + re.escape(DIGEST).replace("%s", "([0-9a-f]{64})") +
                  r"\n\n(.*)\n" + re.escape(END), text, re.S)
    if not m:
        return "no measured part between the markers of tools/figures"
    if digest(m.group(2)) != m.group(1):
        return "the measured part was edited after tools/figures wrote it"
    return None


def load_records(build):
    recs = {}
    for name in list(BY_NAME) + ["security"]:
        p = record_path(build, name)
        if os.path.exists(p):
            with open(p) as f:
                recs[name] = json.load(f)
    return recs


def main(argv=None):
    p = argparse.ArgumentParser(prog="tools/figures", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--build-dir", default=os.path.join(ROOT, "build"))
    p.add_argument("--only", help="comma-separated sources to run (--list names them)")
    p.add_argument("--render-only", action="store_true", help="run nothing, write the page")
    p.add_argument("--out", default=OUT, help="the page to write (docs/figures.md)")
    p.add_argument("--list", action="store_true", help="the sources, and exit")
    a = p.parse_args(argv)
    if a.list:
        for s in SOURCES:
            print("%-9s ctest %-24s %s" % (s.name, s.test, s.json_path))
        print("%-9s systemd-analyze security of each unit" % "security")
        return 0
    names = list(BY_NAME) + ["security"]
    if a.only:
        names = [n.strip() for n in a.only.split(",") if n.strip()]
        bad = [n for n in names if n not in BY_NAME and n != "security"]
        if bad:
            p.error("no source %s (tools/figures --list)" % ", ".join(bad))
    failed = 0
    if not a.render_only:
        for n in names:
            log = lambda msg: print(msg, file=sys.stderr, flush=True)
            rec = run_security(a.build_dir, log) if n == "security" else \
                run_source(a.build_dir, BY_NAME[n], log)
            failed += rec.get("ctest_status", 0) != 0
    text = page(load_records(a.build_dir))
    with open(a.out + ".tmp", "w") as f:
        f.write(text)
    os.replace(a.out + ".tmp", a.out)
    print(f"[figures] wrote {os.path.relpath(a.out)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
