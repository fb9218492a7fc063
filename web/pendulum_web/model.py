"""What the page draws, built message by message from the bus (live) or from a recorded log: the
card's samples decoded with the card's conventions, the daemon's status, force commands and
events, the drive's status. Never PENDULUM_TRUTH: a rig has none.

Times are the messages' own `utime` (each sender's wall clock), in seconds after `base` (a
whole second near the first message) so that the page's numbers stay short.

Live, the model keeps `history` seconds and hands what is new since the last update to
`take()`; from a log (`from_log`) it keeps everything. Thread-safe: the bus thread adds, the
server's loop takes.
"""
import collections
import math
import threading
import time

import q8_decode
from pendulum import (ctrl_event_t, ctrl_status_t, drive_status_t, force_cmd_t, operator_cmd_t,
                      q8_sample_t)


def constants(cls, prefix):
    """{value: NAME} of a generated type's constants with this prefix."""
    return {getattr(cls, k): k[len(prefix):] for k in dir(cls) if k.startswith(prefix)}


MODES = constants(ctrl_status_t, "MODE_")
FAULTS = constants(ctrl_status_t, "FAULT_")
COMMANDERS = constants(ctrl_status_t, "COMMANDER_")
COMMANDS = constants(operator_cmd_t, "CMD_")
DRIVE_STATES = constants(drive_status_t, "STATE_")
BUS_STATES = constants(drive_status_t, "BUS_")
LINK_FAULTS = constants(drive_status_t, "LINK_")

# What the page shows of the daemon's status (PENDULUM_CTRL): the loop's figures and counters.
STATUS_FIELDS = (
    "mode", "mode_name", "reason", "fault_code", "t_ref", "u_ff", "u_fb", "u", "mpc_case",
    "T_pred", "horizon", "period", "latency_min_us", "latency_mean_us", "latency_p99_us",
    "latency_max_us", "compute_min_us", "compute_mean_us", "compute_p99_us", "compute_max_us",
    "periods", "overruns", "samples_received", "samples_stale", "samples_lost",
    "samples_reordered", "msgs_malformed", "swingups", "faults", "retries_left",
    "loop_allocations", "loop_page_faults", "commander", "forces_foreign", "msgs_forged",
    "msgs_replayed", "sample_to_force_p50_us", "sample_to_force_p99_us",
    "sample_to_force_max_us", "sample_age_p50_us", "sample_age_p99_us", "sample_age_max_us",
    "phase_locked", "card_period", "phase_locks")
DRIVE_FIELDS = (
    "statusword", "controlword", "state", "state_name", "op_mode", "torque_target",
    "torque_actual", "force_actual", "error_code", "frames_rx", "frames_tx", "frames_bad",
    "heartbeat_age_us", "bus_state", "link_fault", "emcy_code", "error_frames", "emcy_count",
    "recoveries", "commands_foreign", "commands_forged", "commands_replayed")

# Each series: its columns; the first is the time.
SERIES = {
    "q8": ("t", "q1", "q2"),
    "ctrl": ("t", "xr1", "xr2", "xe1", "xe2", "u_ff", "u", "mode"),
    "force": ("t", "f", "enable"),
    "drive": ("t", "fa"),
}
ROUND = {"t": 6, "q1": 6, "q2": 5, "xr1": 6, "xr2": 5, "xe1": 6, "xe2": 5, "u_ff": 3, "u": 3,
         "f": 3, "fa": 3}


def wrap(a):
    """An angle in [-pi, pi]."""
    return math.remainder(a, 2 * math.pi)


def _finite(v, digits=None):
    if isinstance(v, float):
        if not math.isfinite(v):
            return None
        return round(v, digits) if digits is not None else v
    return v


class _Series:
    def __init__(self, cols, keep):
        self.cols = cols
        self.keep = keep                       # seconds, None: everything
        self.rows = collections.deque()
        self.new = []

    def add(self, row):
        self.rows.append(row)
        if self.keep is None:
            return  # a recorded run: everything is kept, nothing is streamed
        self.new.append(row)
        t_min = row[0] - self.keep
        while self.rows and self.rows[0][0] < t_min:
            self.rows.popleft()

    @staticmethod
    def columns(rows, cols):
        out = []
        for i, c in enumerate(cols):
            d = ROUND.get(c)
            out.append([_finite(r[i], d) for r in rows])
        return out


class Model:
    """The page's picture of the rig. `add(channel, data)` for every message (any channel:
    those the page does not draw are counted only)."""

    def __init__(self, q8cfg, history=60.0, chart_period=0.004, keep_all=False):
        self.q8cfg = q8cfg
        self.chart_period = chart_period
        self.lock = threading.Lock()
        keep = None if keep_all else history
        self.series = {k: _Series(cols, keep) for k, cols in SERIES.items()}
        self.events = collections.deque(maxlen=None if keep_all else 2000)
        self.new_events = []
        self.status = None
        self.drive_status = None
        self.status_new = self.drive_new = False
        self.latest = None           # the newest card sample, as drawn
        self.counts = collections.Counter()
        self.malformed = collections.Counter()
        self.base = None
        self.last_utime = None
        self.last_arrival = None     # time.time() of the last message
        self._unwrap = None
        self._card = None
        self._last_kept = -math.inf

    # ---- input -------------------------------------------------------------------------
    def _t(self, utime):
        if self.base is None:
            self.base = int(utime // 1_000_000)
        return utime / 1e6 - self.base

    def add(self, channel, data, arrival=None):
        handler = _HANDLERS.get(channel)
        with self.lock:
            self.counts[channel] += 1
            self.last_arrival = time.time() if arrival is None else arrival
            if handler is None:
                return
            typ, fn = handler
            try:
                m = typ.decode(data)
            except Exception:  # truncated, foreign or corrupt: counted and dropped
                self.malformed[channel] += 1
                return
            if m.utime <= 0:
                self.malformed[channel] += 1
                return
            self.last_utime = m.utime
            fn(self, m)

    def _on_q8(self, m):
        # A card that started again counts from zero at its power-on: a new unwrapping.
        if self._card != m.source_id or self._unwrap is None:
            self._unwrap = q8_decode.Unwrapper(self.q8cfg)
            self._card = m.source_id
        q1, q2 = self._unwrap.step(m.enc_cart, m.enc_pend)
        q2 = wrap(q2)
        t = self._t(m.utime)
        self.latest = {"utime": int(m.utime), "t": round(t, 6), "t_card": m.t_card,
                       "seq": int(m.seq), "q1": q1, "q2": q2, "flags": int(m.flags)}
        if t - self._last_kept >= self.chart_period or t < self._last_kept:
            self._last_kept = t
            self.series["q8"].add((t, q1, q2))

    def _on_ctrl(self, m):
        t = self._t(m.utime)
        self.series["ctrl"].add((t, m.x_ref[0], wrap(m.x_ref[1]), m.x_est[0], wrap(m.x_est[1]),
                                 m.u_ff, m.u, int(m.mode)))
        st = {k: _finite(getattr(m, k)) for k in STATUS_FIELDS}
        st["utime"] = int(m.utime)
        st["t"] = round(t, 6)
        st["faults_active"] = [n for v, n in FAULTS.items() if m.fault_code & v]
        self.status = st
        self.status_new = True

    def _on_force(self, m):
        self.series["force"].add((self._t(m.utime), m.force, int(m.enable)))

    def _on_drive(self, m):
        t = self._t(m.utime)
        self.series["drive"].add((t, m.force_actual))
        st = {k: _finite(getattr(m, k)) for k in DRIVE_FIELDS}
        st["utime"] = int(m.utime)
        st["t"] = round(t, 6)
        st["bus_state_name"] = BUS_STATES.get(m.bus_state, str(m.bus_state))
        st["link_fault_name"] = LINK_FAULTS.get(m.link_fault, str(m.link_fault))
        self.drive_status = st
        self.drive_new = True

    def _on_event(self, m):
        e = {"kind": "mode", "utime": int(m.utime), "t": round(self._t(m.utime), 6),
             "loop_t": _finite(m.t), "period": int(m.period), "seq": int(m.seq),
             "from": int(m.from_mode), "to": int(m.to_mode),
             "from_name": MODES.get(m.from_mode, str(m.from_mode)),
             "to_name": MODES.get(m.to_mode, str(m.to_mode)), "reason": m.reason,
             "fault_code": int(m.fault_code),
             "faults": [n for v, n in FAULTS.items() if m.fault_code & v],
             "command": COMMANDS.get(m.command) if m.command else None, "lost": int(m.lost)}
        self._event(e)

    def _event(self, e):
        self.events.append(e)
        if self.events.maxlen is not None:
            self.new_events.append(e)

    def _on_operator(self, m):
        e = {"kind": "operator", "utime": int(m.utime), "t": round(self._t(m.utime), 6),
             "command": COMMANDS.get(m.command, str(m.command)),
             "source_id": "%016x" % (m.source_id & 0xFFFFFFFFFFFFFFFF),
             "signed": any(m.mac)}
        self._event(e)

    # ---- output ------------------------------------------------------------------------
    def _counts(self):
        return {"messages": dict(self.counts), "malformed": dict(self.malformed)}

    def snapshot(self):
        """Everything kept (a page that connects, or a recorded run)."""
        with self.lock:
            out = {"base": self.base,
                   "series": {k: {"cols": list(s.cols), "data": _Series.columns(s.rows, s.cols)}
                              for k, s in self.series.items()},
                   "events": list(self.events), "status": self.status,
                   "drive_status": self.drive_status, "latest": self.latest,
                   "counts": self._counts(), "last_utime": self.last_utime}
        return out

    def take(self):
        """What is new since the last take, or None when nothing is."""
        with self.lock:
            new = {k: s.new for k, s in self.series.items() if s.new}
            if not (new or self.new_events or self.status_new or self.drive_new):
                return None
            out = {"base": self.base,
                   "series": {k: _Series.columns(rows, SERIES[k]) for k, rows in new.items()},
                   "events": self.new_events, "latest": self.latest,
                   "counts": self._counts(), "last_utime": self.last_utime}
            if self.status_new:
                out["status"] = self.status
            if self.drive_new:
                out["drive_status"] = self.drive_status
            for s in self.series.values():
                s.new = []
            self.new_events = []
            self.status_new = self.drive_new = False
        return out


_HANDLERS = {
    "PENDULUM_Q8": (q8_sample_t, Model._on_q8),
    "PENDULUM_CTRL": (ctrl_status_t, Model._on_ctrl),
    "PENDULUM_FORCE": (force_cmd_t, Model._on_force),
    "PENDULUM_DRIVE": (drive_status_t, Model._on_drive),
    "PENDULUM_EVENT": (ctrl_event_t, Model._on_event),
    "PENDULUM_OPERATOR": (operator_cmd_t, Model._on_operator),
}


def from_log(path, q8cfg, chart_period=0.004):
    """A recorded run's model: every message of an LCM log, in its order. The log's own time
    stamps stand in for arrival."""
    import lcm
    m = Model(q8cfg, chart_period=chart_period, keep_all=True)
    log = lcm.EventLog(path, "r")
    try:
        while True:
            ev = log.read_next_event()
            if ev is None:
                break
            m.add(ev.channel, ev.data, arrival=ev.timestamp / 1e6)
    finally:
        log.close()
    return m
