"""What a re-plan costs the loop on the wall clock: in a real-time run whose push knocks the rod
over, the daemon plans its swing-ups on a worker thread, so the periods around each plan (from
the request to the period it starts in, and half a second after) miss no deadline. Printed: the
overruns and the compute maximum of the status windows around each plan, and of the whole run."""
import time

import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import ctrl_event_t, ctrl_status_t

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

PUSH = ["push.time=8", "push.force=200", "push.duration=0.05"]
DURATION = 16.0
AROUND = 0.5  # s after a plan's request


def test_replan_costs_no_overrun(tmp_path, capsys):
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=DURATION,
                    sim_sets=PUSH) as r:
        events = []
        r.lc.subscribe("PENDULUM_EVENT", lambda ch, d: events.append(ctrl_event_t.decode(d)))
        ok = r.run(wall_timeout=DURATION + 30)
        rc = r.stop()
        assert ok and rc["pendulumd"] == 0, r.daemon.output()[-2000:]
    # Wall-clock times (utime) on both: the events' loop time and the status's card time differ
    # by the offset at the zero.
    plans = [e.utime for e in events if e.to_mode == ctrl_status_t.MODE_SWINGUP and
             e.reason.startswith("planning")]
    assert len(plans) >= 2, [(e.t, e.reason) for e in events]
    ctrl = r.rec.ctrl
    rows = []
    for t in plans:
        before = [c for c in ctrl if c.utime < t]
        after = [c for c in ctrl if c.utime >= t + AROUND * 1e6]
        window = [c for c in ctrl if t <= c.utime < t + (AROUND + 0.1) * 1e6]
        assert before and after and window, t
        rows.append(((t - ctrl[0].utime) * 1e-6, after[0].overruns - before[-1].overruns,
                     max(c.compute_max_us for c in window)))
    with capsys.disabled():
        print("\nreal time: plans at %s s (wall, from the first status); overruns within %.1f s of each: %s; compute max there "
              "%s us; whole run: %d overruns in %d periods, compute max %.0f us" % (
                  ["%.2f" % p[0] for p in rows], AROUND, [p[1] for p in rows],
                  ["%.0f" % p[2] for p in rows], ctrl[-1].overruns, ctrl[-1].periods,
                  max(c.compute_max_us for c in ctrl)))
    # A plan made in the loop took 0.4 ms (up to 3 ms when it retries) of a 5 ms period; off
    # the loop it costs none: no deadline missed around any plan.
    assert all(p[1] == 0 for p in rows), rows
