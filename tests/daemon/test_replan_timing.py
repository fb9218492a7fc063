"""What a re-plan costs the loop: the daemon's compute time in lockstep, in runs whose push knocks
the rod over (new swing-up references are planned mid-run) and in runs without the push. The
swing-up is planned on a worker thread, so a period with a plan costs the loop no more than any
other; planned in the loop it cost 0.4 ms (up to 3 ms when it retries) against about 0.1 ms.

Printed: the whole-run compute maximum of each run (the daemon's summary), and the compute
maximum of the status windows (20 periods each) around each plan against all windows. The
whole-run maximum of a 5000-period run on a shared two-core host is one scheduling hiccup of the
host, not the loop's work, so the limit is on the windows: the median over the plans' windows
within 1.5x of the median over the swing-up's windows (a plan made in the loop put its windows
at 4-6x). It is a timing figure of a shared host, so it is reported, not asserted: a benchmark
does not fail CI on noise (one quiet CI-like run gave 3.8x, the runs beside it 1.1-1.6x). What
is asserted is that the plans happened and that no plan's window reached a whole period."""
import time

import numpy as np
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import ctrl_status_t

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

PUSH = ["push.time=8", "push.force=200", "push.duration=0.05"]
DURATION = 25.0
RUNS = 3


def one_run(tmp_path, sim_sets):
    """(whole-run compute max, [compute max of the windows holding a plan], [of all windows])."""
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=True, duration=DURATION,
                    sim_sets=sim_sets) as r:
        r.start_daemon()
        time.sleep(0.3)
        r.start_sim()
        end = time.monotonic() + 120
        while r.sim.alive() and time.monotonic() < end:
            r.rec.pump(0.1)
        assert r.sim.wait(1) == 0, r.sim.output()[-2000:]
        rc = r.stop()
        assert rc["pendulumd"] == 0, r.daemon.output()[-2000:]
        # Through the backlog of a lockstep run's messages to the daemon's last status.
        end = time.monotonic() + 20
        while (not r.rec.ctrl or r.rec.ctrl[-1].mode != ctrl_status_t.MODE_STOPPED) and \
                time.monotonic() < end:
            r.rec.pump(0.1)
        out = r.daemon.output()
        summary = r.summaries().get("pendulumd")
    assert summary, out[-2000:]
    # A plan runs from its request (the window whose swing-up count went up) to the period it
    # starts in, two periods later: that window and the next. (The swing-up counter, not the
    # events, so that the same test measures a daemon that planned in its loop.)
    windows = sorted((c.periods, c.swingups, c.compute_max_us, c.mode) for c in r.rec.ctrl
                     if c.periods > 0)
    # The first plan is asked for start_delay (50 ms) into the run: it may be in the first window.
    held = []
    for k in range(len(windows)):
        if windows[k][1] > (windows[k - 1][1] if k else 0):
            held.append(max(w[2] for w in windows[k:k + 2]))
    # The yardstick: the other windows of a swing-up (the gain along a moving reference costs
    # more than along the upright one).
    swingup = [w[2] for w in windows if w[3] == ctrl_status_t.MODE_SWINGUP]
    return float(summary["compute_us"]["max"]), held, swingup


def test_replan_costs_the_loop_no_compute_time(tmp_path, capsys):
    quiet, pushed, held, every = [], [], [], []
    for i in range(RUNS):
        c, h, w = one_run(tmp_path / ("quiet%d" % i), [])
        assert len(h) == 1, h  # the first swing-up
        quiet.append(c)
        held += h
        every += w
        c, h, w = one_run(tmp_path / ("push%d" % i), PUSH)
        assert len(h) >= 2, "the push did not make the daemon plan again"
        pushed.append(c)
        held += h
        every += w
    with capsys.disabled():
        print("\nlockstep compute max us, whole runs without re-plan: %s, with: %s; "
              "windows with a plan: median %.0f (%s), swing-up windows: median %.0f, p90 %.0f"
              % (quiet, pushed, np.median(held), ["%.0f" % x for x in held], np.median(every),
                 np.percentile(every, 90)))
    ratio = np.median(held) / np.median(every)
    with capsys.disabled():
        print("re-plan windows against swing-up windows: %.2fx (target 1.5x)" % ratio)
    # A period is 5000 us: a plan that stalled the loop for one would show here whatever the host.
    assert max(held) < 5000.0, held
