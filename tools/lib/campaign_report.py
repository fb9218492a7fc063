"""A campaign's report, from its results table: the maps (DIR/maps/*.png), DIR/report.html
(self-contained, the images inlined) and DIR/summary.json (the schema of the run summaries:
{"schema", "program": "tools/campaign", "tools/campaign": {...}}).

Maps: the region of attraction over the start state (rod angle against rate, cart position
against rate), of the balance ("caught by balance": no swing-up) and of the swing-up (caught,
the time to up as colour); the robustness over pairs of the other varied settings as heat
maps of the share caught; each varied setting alone. The worst points are run again with the
`tools/demo` command the report shows for each, and their plot inlined.
"""
import base64
import html
import json
import math
import os
import shlex
import subprocess
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import campaign_db  # noqa: E402
import campaign_run  # noqa: E402
from campaign_run import DETERMINISTIC, MEASURED  # noqa: E402

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
# The start state's planes: (x, y, what), and the keys that are the start state.
PLANES = (("sim.sim.x0_q2", "sim.sim.x0_q2dot", "rod angle against rate"),
          ("sim.sim.x0_q1", "sim.sim.x0_q1dot", "cart position against velocity"))
START_KEYS = {k for x, y, _ in PLANES for k in (x, y)}
LABELS = {"sim.sim.x0_q2": "initial rod angle [rad] (0 upright)",
          "sim.sim.x0_q2dot": "initial rod rate [rad/s]",
          "sim.sim.x0_q1": "initial cart position [m]",
          "sim.sim.x0_q1dot": "initial cart velocity [m/s]"}
FIGURES = [n for n, t in DETERMINISTIC + MEASURED if t in ("REAL", "INTEGER")]
BINS = 10


def label(key):
    return LABELS.get(key, key)


def column(rows, key):
    out = []
    for r in rows:
        v = r.get(key)
        out.append(float(v) if isinstance(v, (int, float)) and v is not None else math.nan)
    return np.array(out)


def numeric(rows, key):
    return all(isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)
               for r in rows)


def varied(rows, keys):
    return [k for k in keys if len({repr(r.get(k)) for r in rows}) > 1]


def stats(x):
    x = x[np.isfinite(x)]
    if not len(x):
        return {"n": 0, "min": None, "mean": None, "p50": None, "p99": None, "max": None}
    return {"n": int(len(x)), "min": float(x.min()), "mean": float(x.mean()),
            "p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(x.max())}


# ---- maps ----

def _cells(rows, xk, yk):
    """{(x, y): [rows]} when both take few values (a grid), else None."""
    xs, ys = {r[xk] for r in rows}, {r[yk] for r in rows}
    if len(xs) > 100 or len(ys) > 100:
        return None
    cells = {}
    for r in rows:
        cells.setdefault((r[xk], r[yk]), []).append(r)
    return cells


def _share_map(ax, rows, xk, yk, what, cmap="RdYlGn"):
    """The share of `what` (a row -> bool) over the plane: per grid cell, or per bin of
    continuous values; the number of runs in each written in it."""
    cells = _cells(rows, xk, yk)
    if cells is not None:
        xs, ys = sorted({k[0] for k in cells}), sorted({k[1] for k in cells})
        grid = np.full((len(ys), len(xs)), np.nan)
        count = np.zeros_like(grid)
        for (x, y), rs in cells.items():
            i, j = ys.index(y), xs.index(x)
            grid[i, j] = np.mean([what(r) for r in rs])
            count[i, j] = len(rs)
        im = ax.imshow(grid, origin="lower", cmap=cmap, vmin=0, vmax=1, aspect="auto")
        ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs], rotation=45 if len(xs) > 8 else 0)
        ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys])
        if grid.size <= 150:
            for i in range(len(ys)):
                for j in range(len(xs)):
                    if count[i, j]:
                        ax.text(j, i, f"{grid[i, j]:.0%}\n{int(count[i, j])}", ha="center",
                                va="center", fontsize=7)
        return im
    x, y = column(rows, xk), column(rows, yk)
    ex = np.linspace(np.nanmin(x), np.nanmax(x), BINS + 1)
    ey = np.linspace(np.nanmin(y), np.nanmax(y), BINS + 1)
    hit = np.array([what(r) for r in rows], dtype=float)
    n, _, _ = np.histogram2d(x, y, [ex, ey])
    s, _, _ = np.histogram2d(x, y, [ex, ey], weights=hit)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(n > 0, s / n, np.nan)
    im = ax.pcolormesh(ex, ey, share.T, cmap=cmap, vmin=0, vmax=1)
    return im


def _scatter_roa(ax, rows, xk, yk, panel):
    """One point a run: caught or not, the time to up as colour (panel "swing-up"); caught by
    the balance alone or not (panel "balance")."""
    x, y = column(rows, xk), column(rows, yk)
    caught = column(rows, "caught") == 1
    size = max(6.0, min(60.0, 6000.0 / max(len(rows), 1)))
    if panel == "balance":
        bal = column(rows, "caught_by_balance") == 1
        ax.scatter(x[bal], y[bal], s=size, c="#2a9d3a", marker="s", label="caught by balance")
        ax.scatter(x[caught & ~bal], y[caught & ~bal], s=size, c="#8fb8e8", marker="o",
                   label="not by balance (swung up)")
        ax.scatter(x[~caught], y[~caught], s=size, c="#d04040", marker="x", label="not caught")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3)
        return None
    t = column(rows, "swingup_time_s")
    sc = ax.scatter(x[caught], y[caught], s=size, c=t[caught], cmap="viridis", marker="s")
    ax.scatter(x[~caught], y[~caught], s=size, c="#d04040", marker="x", label="not caught")
    if (~caught).any():
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13))
    return sc


def _edges(v):
    """Cell edges around sorted grid values (half way between neighbours)."""
    v = np.asarray(v, dtype=float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _grid_roa(ax, cells, xk, yk, panel):
    """A full grid of one run a cell, drawn as cells: the balance's three outcomes, or the
    time to up with the runs not caught in red."""
    from matplotlib.colors import ListedColormap
    xs, ys = sorted({k[0] for k in cells}), sorted({k[1] for k in cells})
    z = np.full((len(ys), len(xs)), np.nan)
    for (x, y), (r,) in cells.items():
        i, j = ys.index(y), xs.index(x)
        if panel == "balance":
            z[i, j] = 2 if r["caught_by_balance"] == 1 else 1 if r["caught"] == 1 else 0
        else:
            z[i, j] = r["swingup_time_s"] if r["caught"] == 1 else np.nan
    ex, ey = _edges(xs), _edges(ys)
    if panel == "balance":
        cmap = ListedColormap(["#d04040", "#8fb8e8", "#2a9d3a"])
        ax.pcolormesh(ex, ey, z, cmap=cmap, vmin=-0.5, vmax=2.5)
        handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in ("#2a9d3a", "#8fb8e8", "#d04040")]
        ax.legend(handles, ["caught by balance", "not by balance (swung up)", "not caught"],
                  fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3)
        return None
    for (x, y), (r,) in cells.items():
        if r["caught"] != 1:
            i, j = xs.index(x), ys.index(y)
            ax.add_patch(plt.Rectangle((ex[i], ey[j]), ex[i + 1] - ex[i], ey[j + 1] - ey[j],
                                       color="#d04040"))
    return ax.pcolormesh(ex, ey, z, cmap="viridis")


def roa_map(rows, xk, yk, what, path, title):
    """The region of attraction over one plane of the start state, two panels."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    per_cell = _cells(rows, xk, yk)
    many = per_cell is not None and max(len(v) for v in per_cell.values()) > 1
    full = (per_cell is not None and not many and len(per_cell) ==
            len({k[0] for k in per_cell}) * len({k[1] for k in per_cell}))
    for ax, panel in zip(axes, ("balance", "swing-up")):
        if many:
            # Several runs a start state (other settings varied): the share caught.
            key = "caught_by_balance" if panel == "balance" else "caught"
            im = _share_map(ax, rows, xk, yk, lambda r, k=key: r.get(k) == 1)
            fig.colorbar(im, ax=ax, label="share " + ("caught by balance" if panel == "balance"
                                                      else "caught"))
        else:
            sc = (_grid_roa(ax, per_cell, xk, yk, panel) if full
                  else _scatter_roa(ax, rows, xk, yk, panel))
            if sc is not None:
                fig.colorbar(sc, ax=ax, label="time to up [s] (came up and stayed; red: "
                                              "not caught)")
        ax.set_xlabel(label(xk))
        ax.set_ylabel(label(yk))
        ax.set_title("balance: caught with no swing-up" if panel == "balance"
                     else "swing-up: caught at the end, time to up")
    fig.suptitle(f"{title}: region of attraction over the start state, {what} "
                 f"({len(rows)} runs)" if what not in title else
                 f"{title}: region of attraction ({len(rows)} runs)")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _median_map(ax, rows, xk, yk, key):
    """The median of `key` over the runs caught, per grid cell (None: not a grid)."""
    cells = _cells(rows, xk, yk)
    if cells is None:
        return None
    xs, ys = sorted({k[0] for k in cells}), sorted({k[1] for k in cells})
    grid = np.full((len(ys), len(xs)), np.nan)
    for (x, y), rs in cells.items():
        v = [r[key] for r in rs if r.get("caught") == 1 and r.get(key) is not None]
        if v:
            grid[ys.index(y), xs.index(x)] = float(np.median(v))
    im = ax.imshow(grid, origin="lower", cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs], rotation=45 if len(xs) > 8 else 0)
    ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys])
    return im


def pair_map(rows, xk, yk, path, title):
    """The share caught over a pair of settings, and beside it the share caught by balance
    where any start was, else the median time to up of the runs caught."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    im = _share_map(axes[0], rows, xk, yk, lambda r: r.get("caught") == 1)
    fig.colorbar(im, ax=axes[0], label="share caught")
    axes[0].set_title("caught at the end (share of the cell's runs, and their number)")
    im = None
    if not any(r.get("caught_by_balance") == 1 for r in rows):
        im = _median_map(axes[1], rows, xk, yk, "swingup_time_s")
        if im is not None:
            fig.colorbar(im, ax=axes[1], label="time to up [s], median of the runs caught")
            axes[1].set_title("time to up (blank: none caught)")
    if im is None:
        im = _share_map(axes[1], rows, xk, yk, lambda r: r.get("caught_by_balance") == 1)
        fig.colorbar(im, ax=axes[1], label="share caught by balance")
        axes[1].set_title("caught by balance (no swing-up)")
    for ax in axes:
        ax.set_xlabel(label(xk))
        ax.set_ylabel(label(yk))
    fig.suptitle(f"{title}: robustness over {xk} and {yk} ({len(rows)} runs)")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def single_map(rows, keys, path, title):
    n = len(keys)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n), constrained_layout=True, squeeze=False)
    for ax, k in zip(axes[:, 0], keys):
        x = column(rows, k)
        caught = column(rows, "caught") == 1
        t = column(rows, "swingup_time_s")
        ax.scatter(x[caught], t[caught], s=10, c="#2a9d3a", label="caught: time to up")
        top = np.nanmax(t[caught]) if caught.any() and np.isfinite(t[caught]).any() else 1.0
        ax.scatter(x[~caught], np.full((~caught).sum(), top * 1.1 + 0.1), s=14, c="#d04040",
                   marker="x", label="not caught")
        ax.set_xlabel(label(k))
        ax.set_ylabel("time to up [s]")
        ax.legend(fontsize=7)
    fig.suptitle(f"{title}: each varied setting alone ({len(rows)} runs)")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def draw_maps(rows, keys, maps_dir, title):
    """Every map the varied settings allow. @return [(png, caption)]."""
    os.makedirs(maps_dir, exist_ok=True)
    out = []
    num = [k for k in varied(rows, keys) if numeric(rows, k)]
    for xk, yk, what in PLANES:
        if xk in num and yk in num:
            p = os.path.join(maps_dir, "roa-" + ("angle" if "q2" in xk else "cart") + ".png")
            roa_map(rows, xk, yk, what, p, title)
            out.append((p, f"Region of attraction over the start state, {what}: left, the runs "
                           "the balance caught at once (no swing-up); right, the runs caught at "
                           "the end, coloured by the time the rod came up and stayed."))
    params = [k for k in num if k not in START_KEYS]
    pairs = [(params[i], params[j]) for i in range(len(params)) for j in range(i + 1, len(params))]
    for xk, yk in pairs[:6]:
        p = os.path.join(maps_dir, f"pair-{xk}-{yk}.png".replace("/", "_"))
        pair_map(rows, xk, yk, p, title)
        out.append((p, f"Robustness over {xk} and {yk}: the share of runs caught in each cell "
                       "(its number of runs below), all other settings as the spec has them."))
    if num:
        p = os.path.join(maps_dir, "settings.png")
        single_map(rows, num, p, title)
        out.append((p, "Each varied setting alone: the time to up of the runs caught, and the "
                       "runs not caught (crosses, at the top)."))
    return out


# ---- worst points, run again ----

def worst_rows(rows, n):
    """Not caught first, then the largest angle over the last seconds, then the rms angle."""
    ok = [r for r in rows if r.get("status") == "ok"]
    ok.sort(key=lambda r: (r["caught"], -(r["max_angle_rad"] or 0), -(r["rms_angle_rad"] or 0)))
    return ok[:n]


def rerun(point, out_dir, build_dir, log):
    """The point run again as its `tools/demo` command runs it (demo.py in a network namespace
    of its own, with this campaign's build), recorded and plotted; the deterministic columns of
    its summary.json against the table's row."""
    cmd = point.demo_command()
    ns = ["unshare", "--net"] if os.geteuid() == 0 else ["unshare", "-rn"]
    t0 = time.monotonic()
    r = subprocess.run(ns + ["--", sys.executable, os.path.join(ROOT, "tools", "lib", "demo.py"),
                             "--build", build_dir, "--out", out_dir] + cmd[1:],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    res = {"command": shlex.join(cmd), "exit": r.returncode, "wall_s": time.monotonic() - t0,
           "png": None, "agrees": None, "differences": []}
    png = os.path.join(out_dir, "run.png")
    if os.path.exists(png):
        res["png"] = png
    try:
        with open(os.path.join(out_dir, "summary.json")) as fh:
            s = json.load(fh)
        res["row"] = campaign_run.row_from_summaries(s["pendulumd"], s["pendulum-sim"])
    except (OSError, KeyError, ValueError) as e:
        res["error"] = f"{type(e).__name__}: {e}\n{r.stdout[-1500:]}{r.stderr[-1500:]}"
    log(f"ran {point.id} again as tools/demo does in {res['wall_s']:.1f} s (exit {r.returncode})")
    return res


# ---- the report ----

def _img(path):
    with open(path, "rb") as fh:
        return "data:image/png;base64," + base64.b64encode(fh.read()).decode()


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return html.escape(str(v))


def throughput(db, rows):
    """Each start of the campaign: runs, wall time, runs per second; and where a run's time
    went (medians of the rows)."""
    sess = db.sessions()
    ok = [r for r in rows if r.get("status") == "ok"]
    parts = {k: stats(column(ok, k)) for k in ("wall_s", "control_s", "setup_ms", "ready_ms",
                                               "stop_ms")}
    for s in sess:
        if s["ran"] and s["wall_s"]:
            # The engine's share: a worker's time per run beyond the run's own wall time.
            per_run = s["wall_s"] * (s["workers"] or 1) / s["ran"]
            s["worker_s_per_run"] = per_run
            s["engine_overhead_s"] = per_run - (parts["wall_s"]["p50"] or 0.0)
    return sess, parts


def write(out, build_dir, spec=None, points=None, worst=3, log=print):
    """Maps, report.html and summary.json of DIR. @return 0, or 1 when nothing could be read
    or a rerun disagreed with its row."""
    path = os.path.join(out, "results.sqlite")
    if not os.path.exists(path):
        log(f"error: no {path}")
        return 1
    db = campaign_db.ResultsDB(path)
    rows = db.rows()
    if spec is not None:
        keys = spec.keys()
        title = spec.title
        ids = {p.id for p in points}
        rows = [r for r in rows if r["id"] in ids]
        by_id = {p.id: p for p in points}
    else:
        last = db.db.execute("SELECT keys, path FROM spec").fetchall()
        keys = list(dict.fromkeys(k for ks, _ in last for k in json.loads(ks)))
        title = os.path.basename(last[-1][1]) if last else out
        by_id = {}
    good = [r for r in rows if r.get("status") == "ok"]
    failed = [r for r in rows if r.get("status") != "ok"]
    maps = draw_maps(good, keys, os.path.join(out, "maps"), title) if good else []
    sess, parts = throughput(db, rows)

    # The worst points, run again as tools/demo runs them.
    reruns = []
    for r in worst_rows(good, worst):
        p = by_id.get(r["id"])
        entry = {"row": r, "point": p, "rerun": None}
        if p is not None:
            entry["rerun"] = rerun(p, os.path.join(out, "worst", r["id"]), build_dir, log)
            got = entry["rerun"].get("row")
            if got is not None:
                diff = [(k, r.get(k), got[k]) for k, _ in DETERMINISTIC if r.get(k) != got[k]]
                entry["rerun"]["differences"] = diff
                entry["rerun"]["agrees"] = not diff
        reruns.append(entry)

    figures = {k: stats(column(good, k)) for k in FIGURES}
    n_caught = sum(r["caught"] == 1 for r in good)
    n_bal = sum(r["caught_by_balance"] == 1 for r in good)
    summary = {"schema": 1, "program": "tools/campaign", "tools/campaign": {
        "title": title, "points": len(rows), "ok": len(good), "failed": len(failed),
        "caught": n_caught, "caught_by_balance": n_bal, "settings": keys,
        "varied": varied(good, keys), "figures": figures, "run_parts": parts,
        "sessions": sess,
        "worst": [{"id": e["row"]["id"], "command": e["rerun"]["command"] if e["rerun"] else
                   (shlex.join(e["point"].demo_command()) if e["point"] else None),
                   "agrees": e["rerun"]["agrees"] if e["rerun"] else None,
                   **{k: e["row"].get(k) for k, _ in DETERMINISTIC}} for e in reruns],
        "maps": [os.path.relpath(p, out) for p, _ in maps]}}
    tmp = os.path.join(out, "summary.json.tmp")
    with open(tmp, "w") as fh:
        json.dump(summary, fh, indent=1)
    os.replace(tmp, os.path.join(out, "summary.json"))

    page = _html(title, out, rows, good, failed, keys, figures, maps, sess, parts, reruns,
                 n_caught, n_bal)
    tmp = os.path.join(out, "report.html.tmp")
    with open(tmp, "w") as fh:
        fh.write(page)
    os.replace(tmp, os.path.join(out, "report.html"))
    db.close()
    log(f"{len(good)} runs: {n_caught} caught ({n_bal} by balance), {len(failed)} failed; "
        f"report {os.path.join(out, 'report.html')}, {len(maps)} maps in {os.path.join(out, 'maps')}")
    bad = [e for e in reruns if e["rerun"] and e["rerun"]["agrees"] is False]
    for e in bad:
        log(f"error: tools/demo's run of {e['row']['id']} differs from its row: "
            f"{e['rerun']['differences']}")
    return 1 if bad else 0


def _table(headers, body):
    h = "".join(f"<th>{html.escape(x)}</th>" for x in headers)
    b = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in body)
    return f"<table><tr>{h}</tr>{b}</table>"


def _html(title, out, rows, good, failed, keys, figures, maps, sess, parts, reruns, n_caught,
          n_bal):
    e = html.escape
    h = [f"<!doctype html><html><head><meta charset='utf-8'><title>{e(title)}</title><style>"
         "body{font-family:sans-serif;max-width:1250px;margin:2em auto;color:#222}"
         "table{border-collapse:collapse;margin:1em 0;font-size:13px}"
         "td,th{border:1px solid #ccc;padding:3px 7px;text-align:right}th{background:#eee}"
         "code,pre{background:#f4f4f4;padding:2px 4px;font-size:12px;white-space:pre-wrap}"
         "img{max-width:100%;border:1px solid #ddd}</style></head><body>",
         f"<h1>Campaign: {e(title)}</h1>",
         f"<p>{len(rows)} points: <b>{n_caught}</b> caught at the end ({n_bal} by the balance "
         f"alone, no swing-up), {len(good) - n_caught} not caught, {len(failed)} failed runs. "
         f"Settings: {', '.join(f'<code>{e(k)}</code>' for k in keys)}. Table "
         f"<code>{e(os.path.join(out, 'results.sqlite'))}</code> (docs/campaigns.md).</p>"]
    h.append("<h2>Throughput</h2>")
    h.append(_table(["start", "points run", "failed", "workers", "scheduler", "wall s",
                     "runs/s", "worker s per run", "engine overhead s per run", "interrupted"],
                    [[time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(s["started"])),
                      s["ran"], s["failed"], s["workers"], e(str(s["scheduler"])),
                      _fmt(s["wall_s"]), _fmt(s["runs_per_s"]), _fmt(s.get("worker_s_per_run")),
                      _fmt(s.get("engine_overhead_s")), "yes" if s["interrupted"] else "no"]
                     for s in sess]))
    h.append("<p>Where one run's wall time went (medians over the good rows): "
             + ", ".join(f"{k} {_fmt(v['p50'])}" for k, v in parts.items())
             + " (wall_s and control_s in s, the rest in ms; control is pendulum-sim started to "
               "its exit, the lockstep run itself).</p>")
    h.append("<h2>Maps</h2>")
    for p, caption in maps:
        h.append(f"<figure><img src='{_img(p)}'><figcaption>{e(caption)}</figcaption></figure>")
    h.append("<h2>The table's figures</h2>")
    h.append(_table(["column", "n", "min", "mean", "p50", "p99", "max"],
                    [[k] + [_fmt(v[s]) for s in ("n", "min", "mean", "p50", "p99", "max")]
                     for k, v in figures.items()]))
    h.append("<h2>The worst points</h2><p>Not caught first, then by the largest angle over the "
             "last seconds. Each command runs the point again, recorded and plotted.</p>")
    for en in reruns:
        r, p, rr = en["row"], en["point"], en["rerun"]
        settings = ", ".join(f"<code>{e(k)} = {_fmt(r.get(k))}</code>" for k in keys)
        h.append(f"<h3>{e(r['id'])}: {'caught' if r['caught'] else 'not caught'}</h3>"
                 f"<p>{settings}</p>")
        h.append(_table([k for k, _ in DETERMINISTIC], [[_fmt(r.get(k)) for k, _ in DETERMINISTIC]]))
        if p is not None:
            h.append(f"<pre>{e(shlex.join(p.demo_command()))}</pre>")
        if rr:
            verdict = ("its figures equal the row's" if rr["agrees"] else
                       f"differs from the row: {e(str(rr['differences']))}" if rr["agrees"] is False
                       else f"no summary: {e(rr.get('error', ''))}")
            h.append(f"<p>Run again ({rr['wall_s']:.1f} s, exit {rr['exit']}: tools/demo exits 1 "
                     f"when the rod is not balanced at the end): {verdict}</p>")
            if rr["png"]:
                h.append(f"<img src='{_img(rr['png'])}'>")
        else:
            h.append("<p>Not run again: the spec is needed for its settings (the report of a "
                     "campaign run, not --report-only).</p>")
    if failed:
        h.append("<h2>Failed runs</h2>")
        h.append(_table(["id", "error"], [[e(r["id"]), f"<pre>{e(str(r.get('error')))}</pre>"]
                                           for r in failed[:50]]))
    h.append("</body></html>")
    return "\n".join(h)
