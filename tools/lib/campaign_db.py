"""A campaign's results table: DIR/results.sqlite, one row per point keyed by the hash of its
settings (`id`), written as each result comes in.

SQLite rather than Parquet: a row is committed the moment its run ends (write-ahead log), so
a campaign interrupted, or a client killed, keeps every run that finished, and starting it
again skips them; the primary key makes a point's row unique however often it ran (a retry
replaces it). Parquet files are written whole, which would mean rewriting the table or a file
per row. The standard library reads it (sqlite3), as does any SQLite tool, and pandas
(`read_sql`). Schema: docs/campaigns.md.
"""
import json
import sqlite3
import time

from campaign_run import DETERMINISTIC, MEASURED, STATUS


def _q(name):
    return '"' + name.replace('"', '""') + '"'


class ResultsDB:
    """results (one row per point), sessions (one row per start of the campaign), spec (the
    spec text of each start)."""

    def __init__(self, path):
        self.path = path
        self.db = sqlite3.connect(path, timeout=30)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        cols = ", ".join(f"{_q(n)} {t}" for n, t in DETERMINISTIC + MEASURED + STATUS)
        self.db.execute(f"CREATE TABLE IF NOT EXISTS results (id TEXT PRIMARY KEY, {cols})")
        self.db.execute("CREATE TABLE IF NOT EXISTS sessions (started REAL, finished REAL, "
                        "spec_sha256 TEXT, points INTEGER, skipped INTEGER, ran INTEGER, "
                        "failed INTEGER, workers INTEGER, scheduler TEXT, wall_s REAL, "
                        "runs_per_s REAL, interrupted INTEGER)")
        self.db.execute("CREATE TABLE IF NOT EXISTS spec (sha256 TEXT PRIMARY KEY, path TEXT, "
                        "text TEXT, keys TEXT)")
        self.db.commit()

    def columns(self):
        return [r[1] for r in self.db.execute("PRAGMA table_info(results)")]

    def add_setting_columns(self, keys, types):
        """A column per setting of the spec (named as in the spec), added when new."""
        have = set(self.columns())
        for k in keys:
            if k not in have:
                self.db.execute(f"ALTER TABLE results ADD COLUMN {_q(k)} {types.get(k, '')}")
        self.db.commit()

    def record_spec(self, spec):
        self.db.execute("INSERT OR REPLACE INTO spec VALUES (?, ?, ?, ?)",
                        (spec.sha256, spec.path, spec.text, json.dumps(spec.keys())))
        self.db.commit()

    def done(self):
        """The ids of the points with a good row (a failed one runs again)."""
        return {r[0] for r in self.db.execute("SELECT id FROM results WHERE status = 'ok'")}

    def ran_since(self, t):
        """(rows, failed rows) finished since `t` (s since the epoch)."""
        n, bad = self.db.execute("SELECT count(*), coalesce(sum(status != 'ok'), 0) FROM results "
                                 "WHERE finished >= ?", (t,)).fetchone()
        return n, bad

    def put(self, row):
        cols = list(row)
        self.db.execute(f"INSERT OR REPLACE INTO results ({', '.join(map(_q, cols))}) VALUES "
                        f"({', '.join('?' * len(cols))})", [row[c] for c in cols])
        self.db.commit()

    def start_session(self, spec, points, skipped, workers, scheduler):
        cur = self.db.execute("INSERT INTO sessions (started, spec_sha256, points, skipped, ran, "
                              "failed, workers, scheduler, interrupted) VALUES (?, ?, ?, ?, 0, 0, "
                              "?, ?, 1)", (time.time(), spec.sha256, points, skipped, workers,
                                           scheduler))
        self.db.commit()
        return cur.lastrowid

    def end_session(self, sid, ran, failed, wall_s, interrupted):
        self.db.execute("UPDATE sessions SET finished = ?, ran = ?, failed = ?, wall_s = ?, "
                        "runs_per_s = ?, interrupted = ? WHERE rowid = ?",
                        (time.time(), ran, failed, wall_s, ran / wall_s if wall_s > 0 else None,
                         int(interrupted), sid))
        self.db.commit()

    def rows(self, where="", args=()):
        cur = self.db.execute(f"SELECT * FROM results {where}", args)
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r)) for r in cur]

    def sessions(self):
        cur = self.db.execute("SELECT rowid, * FROM sessions ORDER BY started")
        names = [d[0] for d in cur.description]
        return [dict(zip(names, r)) for r in cur]

    def close(self):
        self.db.close()
