"""A campaign's spec (TOML, read with the standard library's tomllib): its settings checked
against the programs' own settings tables before anything runs, and expanded into points, each
keyed by the hash of its settings.

    duration = 10                      # s of plant time per run
    scenario = "friction"              # optional: a row of tools/lib/scenarios.py to start from
    [fixed]
    "sim.noise.pend_std" = 0.001
    [grid]                             # every combination of the lists
    "sim.sim.x0_q2" = [0.05, 0.2, 0.4]
    "ctl.mpc.case" = [3, 4]
    [random]                           # count points drawn with the seed, crossed with the grid
    count = 50
    seed = 1
    "sim.plant.fc" = { uniform = [0.0, 3.0] }
    "sim.plant.m1" = { normal = [0.36, 0.03] }

A key is a setting as `pendulumd --set` (prefix `ctl.`) or `pendulum-sim --set` (prefix `sim.`)
takes it. The tables are the programs' own: `--help` for the ranges, `--check-config` for every
value and, per point, for the checks across keys. A draw outside its setting's range is drawn
again (the distribution truncated to the range, not piled up at its ends).
"""
import hashlib
import itertools
import json
import math
import os
import re
import subprocess
import tomllib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from scenarios import DURATION, SCENARIOS

PROGRAMS = {"ctl": "pendulumd", "sim": "pendulum-sim"}

# What the campaign sets for every run itself; a spec may not.
RESERVED = {
    "sim.sim.mode": "every run of a campaign is lockstep",
    "ctl.loop.lockstep": "every run of a campaign is lockstep",
    "sim.sim.duration": "the spec's top-level duration says how long each run is",
    "sim.lcm.url": "each run has a bus of its own, in a network namespace of its own",
    "ctl.lcm.url": "each run has a bus of its own, in a network namespace of its own",
    "sim.drive.source": "a campaign's runs take the force over LCM (the CAN link needs a guest "
                        "kernel here: tools/demo --drive can)",
}

# Set for every run before the spec's own settings (a spec may set them otherwise): lockstep
# needs no SCHED_FIFO or locked memory (the daemon starts in 5 ms instead of 15-18), and a run
# is judged by the simulator's summary, not by its truth messages.
HARNESS = {"ctl": {"loop.realtime": "off"}, "sim": {"sim.truth": "none"}}

TOP_KEYS = ("duration", "scenario", "title", "fixed", "grid", "random")
DISTRIBUTIONS = ("uniform", "normal", "loguniform", "choice")
# More points than this need --yes (at 5 runs a second, 100000 are 5.5 hours).
POINTS_WITHOUT_YES = 100000
REDRAWS = 1000


class SpecError(Exception):
    """A spec that cannot run: `file:line: key.path: reason` (the line where it is known)."""

    def __init__(self, path, line, keypath, reason):
        self.path, self.line, self.keypath, self.reason = path, line, keypath, reason
        where = f"{path}:{line}" if line else path
        super().__init__(f"{where}: {keypath}: {reason}" if keypath else f"{where}: {reason}")


# ---- the programs' settings tables ----

class Setting:
    """One row of a program's table, as its --help prints it."""

    def __init__(self, name, help_text, default, rng):
        self.name, self.help, self.default = name, help_text, default
        self.kind, self.lo, self.hi, self.unit, self.names = "text", None, None, "", ()
        self.integer = None  # numbers only: found by probing (probe_integer)
        m = re.match(r"^\[(\S+), (\S+)\](?: (.*))?$", rng)
        if m:
            self.kind, self.lo, self.hi = "number", float(m.group(1)), float(m.group(2))
            self.unit = m.group(3) or ""
        elif rng == "true|false":
            self.kind = "bool"
        elif "|" in rng:
            self.kind, self.names = "enum", tuple(rng.split("|"))

    def describe(self):
        if self.kind == "number":
            return f"[{self.lo:g}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")
        if self.kind == "bool":
            return "true or false"
        if self.kind == "enum":
            return "one of " + ", ".join(self.names)
        return "text"


_HELP_ROW = re.compile(r"^  (\S+)\s+(.*) \(default (.*?); ([^;]*)\)$")


def read_table(binary):
    """{section.key: Setting} from `binary --help` (the table that drives the file, --set,
    --help and --check-config)."""
    out = subprocess.run([binary, "--help"], capture_output=True, text=True, check=True).stdout
    table, section = {}, None
    for line in out.splitlines():
        s = re.match(r"^\[(\S+)\]$", line)
        if s:
            section = s.group(1)
            continue
        m = _HELP_ROW.match(line)
        if m and section:
            name = f"{section}.{m.group(1)}"
            table[name] = Setting(name, m.group(2), m.group(3), m.group(4))
    if not table:
        raise RuntimeError(f"{binary} --help listed no settings")
    return table


class Programs:
    """The two programs of a run, their tables, and --check-config on a set of settings."""

    def __init__(self, build_dir):
        self.build_dir = build_dir
        self.bins = {p: os.path.join(build_dir, "bin", name) for p, name in PROGRAMS.items()}
        for p, b in self.bins.items():
            if not os.access(b, os.X_OK):
                raise RuntimeError(f"no {b}: build first (tools/test, or cmake --build build)")
        self.tables = {p: read_table(b) for p, b in self.bins.items()}
        self._checked = {}

    def check(self, prog, sets):
        """`--check-config` with `sets` ({section.key: text}). @return None, or the reason."""
        key = (prog, tuple(sorted(sets.items())))
        if key not in self._checked:
            args = [self.bins[prog], "--check-config"]
            if prog == "ctl":
                args.append("--lockstep")
            else:
                args += ["--set", "sim.mode=lockstep"]
            for k, v in sets.items():
                args += ["--set", f"{k}={v}"]
            r = subprocess.run(args, capture_output=True, text=True)
            self._checked[key] = None if r.returncode == 0 else (
                r.stderr.strip().splitlines() or [f"exit status {r.returncode}"])[-1]
        return self._checked[key]

    def probe_integer(self, prog, setting):
        """Whether a number setting takes integers only: an integral value inside its range is
        taken, and the same plus a half, also inside it, is refused as a value (the error's
        place is that --set itself, file:line style, not a check across keys)."""
        if setting.integer is None:
            try:
                v0 = float(setting.default)
            except ValueError:
                v0 = setting.lo
            setting.integer = False
            if v0 == int(v0):
                half = v0 + 0.5 if v0 + 0.5 <= setting.hi else v0 - 0.5
                if setting.lo <= half and self.check(prog, {setting.name: fmt(int(v0))}) is None:
                    why = self.check(prog, {setting.name: fmt(half)})
                    setting.integer = why is not None and \
                        f": --set {setting.name}={fmt(half)}: " in why
        return setting.integer


def fmt(v):
    """A value as --set takes it: the shortest text that reads back to the same number."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


# ---- where in the file ----

_KEY = re.compile(r"""^\s*("(?:[^"\\]|\\.)*"|'[^']*'|[A-Za-z0-9_\-.]+)\s*=""")


def _line_index(text):
    """{(table, key): line} for every `key = ...` of the file (table "" at the top), and
    {table: line} for the headers. Dotted bare keys are read as the dotted name."""
    keys, tables, table = {}, {}, ""
    for n, line in enumerate(text.splitlines(), 1):
        h = re.match(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$", line)
        if h:
            table = h.group(1)
            tables.setdefault(table, n)
            continue
        m = _KEY.match(line)
        if m:
            k = m.group(1)
            if k[0] in "\"'":
                k = k[1:-1]
            else:
                k = ".".join(part.strip() for part in k.split("."))
            keys.setdefault((table, k), n)
    return keys, tables


def keypath(table, key):
    if not table:
        return key
    return f'{table}."{key}"' if "." in key else f"{table}.{key}"


# ---- the spec ----

class Point:
    """One run: its settings for each program (after the scenario's and the harness's), the
    spec's own keys with their values (the table's columns), and its id."""

    def __init__(self, duration, ctl, sim, values):
        self.duration, self.ctl, self.sim, self.values = duration, ctl, sim, values
        canon = json.dumps({"duration": duration, "ctl": sorted(ctl.items()),
                            "sim": sorted(sim.items())}, separators=(",", ":"))
        self.id = hashlib.sha256(canon.encode()).hexdigest()[:16]

    def sets(self, prog):
        """Every --set of one program, the harness's first (the spec may override them)."""
        out = dict(HARNESS[prog])
        out.update(self.ctl if prog == "ctl" else self.sim)
        return out

    def demo_command(self):
        """The `tools/demo` command that runs this point again, recorded and plotted."""
        args = ["tools/demo", "--lockstep", "--drive", "lcm", "--duration", fmt(self.duration)]
        args += [a for k, v in sorted(self.ctl.items()) for a in ("--set", f"{k}={v}")]
        args += [a for k, v in sorted(self.sim.items()) for a in ("--sim-set", f"{k}={v}")]
        return args

    def as_task(self):
        return {"id": self.id, "duration": self.duration, "ctl": self.sets("ctl"),
                "sim": self.sets("sim"), "values": self.values}


class Spec:
    """A campaign spec, read and checked (SpecError otherwise), with its points."""

    def __init__(self, path, programs):
        self.path = path
        self.programs = programs
        with open(path, "rb") as fh:
            raw = fh.read()
        self.text = raw.decode("utf-8", errors="replace")
        self.lines, self.table_lines = _line_index(self.text)
        try:
            self.doc = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as e:
            m = re.search(r"\(at line (\d+), column \d+\)", str(e))
            raise SpecError(path, int(m.group(1)) if m else None, None,
                            "not TOML: " + re.sub(r"\s*\(at line.*\)$", "", str(e)))
        self.sha256 = hashlib.sha256(raw).hexdigest()
        self._read()

    def fail(self, table, key, reason):
        line = self.lines.get((table, key)) if key is not None else None
        if line is None:
            line = self.table_lines.get(table)
        raise SpecError(self.path, line, keypath(table, key) if key is not None else table or None,
                        reason)

    # -- reading --

    def _flatten(self, table, d, prefix="", leaf=None):
        out = {}
        for k, v in d.items():
            name = prefix + k
            if isinstance(v, dict) and not (leaf and leaf(v)):
                out.update(self._flatten(table, v, name + ".", leaf))
            else:
                out[name] = v
        return out

    def _read(self):
        doc = self.doc
        for k in doc:
            if k not in TOP_KEYS:
                self.fail("", k, "unknown key (a spec has " + ", ".join(TOP_KEYS) +
                          "; settings go in [fixed], [grid] or [random])")
        self.title = doc.get("title", os.path.basename(self.path))
        self.scenario = doc.get("scenario")
        if self.scenario is not None and self.scenario not in SCENARIOS:
            self.fail("", "scenario", f"no scenario {self.scenario!r} (tools/lib/scenarios.py "
                      "has " + ", ".join(sorted(SCENARIOS)) + ")")
        sc = SCENARIOS.get(self.scenario)
        d = doc.get("duration", sc.duration if sc else DURATION)
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0:
            self.fail("", "duration", f"{d!r} is not a number of seconds above 0")
        self.duration = float(d)
        why = self.programs.check("sim", {"sim.duration": fmt(self.duration)})
        if why:
            self.fail("", "duration", why)
        self.base = {"ctl": {}, "sim": {}}
        if sc:
            for prog, sets in (("ctl", sc.ctl_sets), ("sim", sc.sim_sets)):
                for s in sets:
                    k, v = s.split("=", 1)
                    self.base[prog][k] = v
        for t in ("fixed", "grid", "random"):
            if t in doc and not isinstance(doc[t], dict):
                self.fail("", t, "must be a table ([" + t + "])")
        self.fixed = self._flatten("fixed", doc.get("fixed", {}))
        self.grid = self._flatten("grid", doc.get("grid", {}))
        rnd = dict(doc.get("random", {}))
        self.count = rnd.pop("count", None)
        self.seed = rnd.pop("seed", 1)
        self.random = self._flatten("random", rnd,
                                    leaf=lambda v: any(k in v for k in DISTRIBUTIONS))
        seen = {}
        for t, d in (("fixed", self.fixed), ("grid", self.grid), ("random", self.random)):
            for k in d:
                if k in seen:
                    self.fail(t, k, f"set in [{seen[k]}] already")
                seen[k] = t
                self._setting(t, k)
        self._check_grid()
        self._check_random()
        self._check_values()

    def _setting(self, table, key):
        prog, _, name = key.partition(".")
        if prog not in PROGRAMS or not name:
            self.fail(table, key, "a setting is named ctl.SECTION.KEY (pendulumd) or "
                      "sim.SECTION.KEY (pendulum-sim)")
        if key in RESERVED:
            self.fail(table, key, "set by the campaign itself: " + RESERVED[key])
        s = self.programs.tables[prog].get(name)
        if s is None:
            self.fail(table, key, f"{PROGRAMS[prog]} has no setting {name} "
                      f"({PROGRAMS[prog]} --help lists them)")
        return prog, name, s

    def _scalar(self, table, key, v):
        if isinstance(v, (dict, list)) or v is None:
            self.fail(table, key, f"{v!r} is not a value (a number, true or false, or text)")
        if isinstance(v, float) and not math.isfinite(v):
            self.fail(table, key, f"{v!r} is not a finite number")
        return v

    def _check_grid(self):
        for k, v in self.grid.items():
            if not isinstance(v, list):
                self.fail("grid", k, "a grid setting is a list of values")
            if not v:
                self.fail("grid", k, "empty grid: the list has no value, so there is no point")
            for x in v:
                self._scalar("grid", k, x)
            if len({fmt(x) for x in v}) != len(v):
                self.fail("grid", k, "a value is listed twice")

    def _check_random(self):
        if not self.random:
            if self.count is not None:
                self.fail("random", "count", "no setting to draw ([random] has only count)")
            self.count = 1
            return
        if self.count is None:
            self.fail("random", None, "[random] needs count (points drawn, crossed with the grid)")
        for name, v in (("count", self.count), ("seed", self.seed)):
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "count" else 0):
                self.fail("random", name, f"{v!r}: a whole number" + (" above 0" if name == "count"
                                                                       else ", 0 or more"))
        for k, v in self.random.items():
            prog, name, s = self._setting("random", k)
            if not isinstance(v, dict) or len(v) != 1 or next(iter(v)) not in DISTRIBUTIONS:
                self.fail("random", k, "a draw is one of " +
                          ", ".join(f"{{ {d} = [...] }}" for d in DISTRIBUTIONS))
            dist, args = next(iter(v.items()))
            if not isinstance(args, list) or (dist != "choice" and (
                    len(args) != 2 or not all(isinstance(a, (int, float)) and
                                              not isinstance(a, bool) for a in args))):
                self.fail("random", k, f"{dist} takes " + ("a list of values" if dist == "choice"
                                                           else "[two numbers]"))
            if dist == "choice":
                if not args:
                    self.fail("random", k, "choice of an empty list")
                for x in args:
                    self._scalar("random", k, x)
                continue
            if s.kind != "number":
                self.fail("random", k, f"{dist} draws numbers; {name} is {s.describe()} "
                          "(draw it with choice)")
            a, b = float(args[0]), float(args[1])
            if dist in ("uniform", "loguniform") and not a < b:
                self.fail("random", k, f"{dist} = [{a:g}, {b:g}]: the low end first")
            if dist == "loguniform" and not a > 0:
                self.fail("random", k, "loguniform needs a low end above 0")
            if dist == "normal" and not b > 0:
                self.fail("random", k, "normal = [mean, sigma] with sigma above 0")
            ends = [a, b] if dist != "normal" else [a]
            for x in ends:
                if not s.lo <= x <= s.hi:
                    self.fail("random", k, f"{x:g} is outside {name}'s range {s.describe()}")
            self.programs.probe_integer(prog, s)

    def _check_values(self):
        """Every value a point can take, alone, against its program's table (the error's place
        is the value's own --set: a refusal of that value, not of a check across keys)."""
        for t, d in (("fixed", self.fixed), ("grid", self.grid), ("random", self.random)):
            for k, v in d.items():
                prog, name = k.split(".", 1)
                if t == "grid":
                    values = v
                elif t == "random":
                    dist, args = next(iter(v.items()))
                    s = self.programs.tables[prog][name]
                    values = args if dist == "choice" else [self._as_setting(s, float(x))
                                                            for x in args[:1 if dist == "normal"
                                                                          else 2]]
                else:
                    values = [v]
                for x in values:
                    # A refusal of the value itself (its range, its type); the checks across
                    # keys are the points' (check_points), with the other values they go with.
                    why = self.programs.check(prog, {**HARNESS[prog], name: fmt(x)})
                    if why and f": --set {name}={fmt(x)}: " in why:
                        self.fail(t, k, why)

    @staticmethod
    def _as_setting(s, x):
        return int(round(x)) if s.integer else x

    # -- points --

    def grid_cells(self):
        keys = list(self.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.grid[k] for k in keys))]

    def draws(self):
        """`count` draws of every [random] setting (numpy's PCG64 from `seed`), each inside its
        setting's range: a draw outside is drawn again."""
        rng = np.random.default_rng(self.seed)
        out = []
        for _ in range(self.count):
            d = {}
            for k, v in self.random.items():
                prog, name = k.split(".", 1)
                s = self.programs.tables[prog][name]
                dist, args = next(iter(v.items()))
                if dist == "choice":
                    d[k] = args[int(rng.integers(len(args)))]
                    continue
                for _ in range(REDRAWS):
                    a, b = float(args[0]), float(args[1])
                    if dist == "uniform":
                        x = int(rng.integers(math.ceil(a), math.floor(b) + 1)) if s.integer \
                            else float(rng.uniform(a, b))
                    elif dist == "loguniform":
                        x = float(np.exp(rng.uniform(np.log(a), np.log(b))))
                    else:
                        x = float(rng.normal(a, b))
                    x = self._as_setting(s, x)
                    if s.lo <= x <= s.hi:
                        break
                else:
                    self.fail("random", k, f"{REDRAWS} draws in a row fell outside {name}'s "
                              f"range {s.describe()}")
                d[k] = x
            out.append(d)
        return out

    def size(self):
        n = self.count
        for v in self.grid.values():
            n *= len(v)
        return n

    def points(self):
        """Every point: the grid's cells crossed with the draws, in that order, each once
        (`repeated` says how many repeated an earlier one)."""
        fixed = dict(self.fixed)
        out = []
        draws = self.draws()
        for cell in self.grid_cells():
            for d in draws:
                values = {**fixed, **cell, **d}
                sets = {"ctl": dict(self.base["ctl"]), "sim": dict(self.base["sim"])}
                for k, v in values.items():
                    prog, name = k.split(".", 1)
                    sets[prog][name] = fmt(v)
                out.append(Point(self.duration, sets["ctl"], sets["sim"], values))
        # A draw of choice (or a rounded integer) may give a point again: one row per point.
        unique = {}
        for p in out:
            unique.setdefault(p.id, p)
        self.repeated = len(out) - len(unique)
        return list(unique.values())

    def keys(self):
        """The spec's settings, in its order: the table's columns."""
        return list(self.fixed) + list(self.grid) + list(self.random)

    def varied(self):
        return list(self.grid) + list(self.random)

    def check_points(self, points, progress=None, jobs=None):
        """Every point's settings together against --check-config (the checks across keys),
        each distinct set of a program once, in parallel. SpecError at the first refused."""
        todo = {}
        for p in points:
            for prog in ("ctl", "sim"):
                todo.setdefault((prog, tuple(sorted(p.sets(prog).items()))), p)
        items = list(todo.items())
        jobs = jobs or 2 * (os.cpu_count() or 1)

        def one(item):
            (prog, sets), p = item
            return prog, p, self.programs.check(prog, dict(sets))

        with ThreadPoolExecutor(jobs) as ex:
            for prog, p, why in ex.map(one, items):
                if progress:
                    progress()
                if why:
                    self._fail_point(p, prog, why)
        return len(items)

    def _fail_point(self, p, prog, why):
        shown = ", ".join(f"{k}={fmt(v)}" for k, v in p.values.items() if k in self.varied())
        # The setting the program names, when it is one of the spec's.
        for k in self.keys():
            if k.startswith(prog + ".") and re.search(r"\b" + re.escape(k.split(".", 1)[1]) +
                                                      r"\b", why):
                t = "fixed" if k in self.fixed else "grid" if k in self.grid else "random"
                self.fail(t, k, f"the point {shown or '(fixed settings)'}: {why}")
        raise SpecError(self.path, None, None, f"the point {shown or '(fixed settings)'}: {why}")
