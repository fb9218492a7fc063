"""What a re-plan costs the loop: the daemon's compute-time maximum in lockstep, in a run whose
push knocks the rod over (a new swing-up reference is planned mid-run) against the same run
without the push. The swing-up is planned on a worker thread, so the loop's own work in a period
with a re-plan is no longer than in any other."""
import re
import time

import pendulum_testlib as tl
import pendulum_hil as hil

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

PUSH = ["push.time=8", "push.force=120", "push.duration=0.05"]
DURATION = 25.0
RUNS = 3


def compute_max_us(tmp_path, sim_sets):
    """The whole-run compute maximum from the daemon's final summary line."""
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=True, duration=DURATION,
                    sim_sets=sim_sets) as r:
        r.start_daemon()
        time.sleep(0.3)
        r.start_sim()
        # The simulator ends the run at its duration; the daemon's own summary is the figure.
        assert r.sim.wait(120) == 0, r.sim.output()[-2000:]
        r.rec.pump(0.3)
        rc = r.stop()
        assert rc["pendulumd"] == 0, r.daemon.output()[-2000:]
        out = r.daemon.output()
        m = re.search(r"compute us: min \S+ mean \S+ p99 (\S+) max (\S+)", out)
        assert m, out[-2000:]
        n = re.search(r"(\d+) swing-ups", out)
        return float(m.group(2)), float(m.group(1)), int(n.group(1))


def test_replan_costs_the_loop_no_compute_time(tmp_path, capsys):
    # The maximum of one run is one period's worth of scheduling noise on a shared machine:
    # the smallest of three runs of each kind is compared.
    quiet, pushed, p99 = [], [], []
    for i in range(RUNS):
        c, p, n = compute_max_us(tmp_path / ("quiet%d" % i), [])
        assert n == 1
        quiet.append(c)
        c, p, n = compute_max_us(tmp_path / ("push%d" % i), PUSH)
        assert n >= 2, "the push did not make the daemon plan again"
        pushed.append(c)
        p99.append(p)
    with capsys.disabled():
        print("\nlockstep compute max us, without re-plan: %s, with re-plan: %s (min %.0f vs %.0f); "
              "p99 with re-plan %s" % (quiet, pushed, min(quiet), min(pushed), p99))
    # The limit: with re-plans within 1.5x of a run without.
    assert min(pushed) <= 1.5 * min(quiet), (quiet, pushed)
