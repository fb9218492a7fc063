"""Sample-to-force latency of a recorded run: for each PENDULUM_Q8 sample that a PENDULUM_FORCE
answers (force_cmd_t.sample_seq), the first answer's utime minus the sample's utime.

Both stamps are wall-clock publication times of two processes: on one machine (one namespace or
two) they share a clock; between two machines the figure is only as good as the two clocks'
agreement (keep them in step with chrony, and subtract nothing you cannot measure).
"""
import sys

import lcm
import numpy as np
from pendulum import force_cmd_t, q8_sample_t


def sample_to_force_us(log, modes=None):
    """The latencies in us, one per answered sample, in the order of the answers; with `modes`
    (ctrl_status_t.MODE_* values), only the answers sent in one of them (the daemon's own
    figure counts SWINGUP and BALANCE)."""
    sample_utime = {}
    answered = set()
    lat = []
    for ev in lcm.EventLog(log, "r"):
        try:
            if ev.channel == "PENDULUM_Q8":
                m = q8_sample_t.decode(ev.data)
                # A sample sent again (lockstep waits on it) keeps its first time.
                sample_utime.setdefault(m.seq, m.utime)
            elif ev.channel == "PENDULUM_FORCE":
                m = force_cmd_t.decode(ev.data)
                if m.sample_seq in sample_utime and m.sample_seq not in answered:
                    answered.add(m.sample_seq)
                    if modes is None or m.mode in modes:
                        lat.append(m.utime - sample_utime[m.sample_seq])
        except Exception:  # malformed: not a latency
            pass
    return np.array(lat, dtype=float)


def summary(lat):
    """p50, p99, max and the count, in us (None for an empty run)."""
    if len(lat) == 0:
        return {"n": 0, "p50_us": None, "p99_us": None, "max_us": None}
    return {"n": int(len(lat)), "p50_us": float(np.percentile(lat, 50)),
            "p99_us": float(np.percentile(lat, 99)), "max_us": float(np.max(lat))}


def main():
    for log in sys.argv[1:]:
        s = summary(sample_to_force_us(log))
        print(f"{log}: sample-to-force latency us: n {s['n']} p50 {s['p50_us']:.0f} "
              f"p99 {s['p99_us']:.0f} max {s['max_us']:.0f}")


if __name__ == "__main__":
    main()
