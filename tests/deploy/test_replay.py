"""Replay: a recorded lockstep run's PENDULUM_Q8 samples, played by lcm-logplayer into a fresh
pendulumd in lockstep, give the recorded force commands again, bit for bit; a daemon with
another setting does not."""
import os

import pytest
import pendulum_testlib as tl
import pendulum_hil as hil
import demo_deploy
import replay

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

DURATION = 10.0  # s: the swing-up, its switch to balancing, and balance
SPEED = 0.2      # lcm-logplayer's pace against the recording's


def record(out):
    log = str(out / "run.lcmlog")
    logger = demo_deploy.start_logger(hil.LCM_URL, log)
    try:
        with hil.HilRun(tl.build_dir(), str(out), lockstep=True, duration=DURATION,
                        ctl_sets=["mpc.case=4"]) as r:
            assert r.run(wall_timeout=120)
            assert r.stop() == {"pendulumd": 0, "pendulum-sim": 0}
            f = r.figures()
    finally:
        demo_deploy.stop_logger(logger)
    assert f["swingups"] == 1 and f["upright_at_end"], f
    return log


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A lockstep run as lcm-logger recorded it. The simulator waits for every answer, so each
    sample has one on the bus; lcm-logger (liblcm's receive queue) may still drop a datagram
    on a loaded host (under a spinning process beside the run: one answer of 2000 missing, or
    10 samples), which says nothing of the daemon: such a recording is made again."""
    for attempt in (1, 2, 3):
        log = record(tmp_path_factory.mktemp("rec"))
        answers, samples, _ = replay.recorded(log)
        lost = max(samples) + 1 - len(samples) if samples else 0
        if samples and lost == 0 and len(answers) == len(samples):
            return log
        print(f"recording {attempt}: lcm-logger lost {lost} samples and kept {len(answers)} "
              f"answers of {len(samples)} (unanswered: {sorted(samples - set(answers))[:5]}); "
              f"recording again")
    return log


def test_replay_gives_the_recorded_commands(recording, tmp_path):
    # The player waits for no answer; each sample still gets a period of its own. At 0.2 of the
    # recording's pace (a few hundred samples a second) a host stall must last 30 samples, the
    # daemon's LCM queue, before a sample is dropped; at 1x one was, under a load average of 15
    # (the replay then says how many it lost, as replay_samples_lost).
    r = replay.replay(recording, tl.build_dir(), str(tmp_path), speed=SPEED)
    print(r)
    assert "mpc.case=4" in r["settings"], r
    assert r["samples"] > 0.99 * DURATION / 0.005, r  # the recording is whole
    assert r["answers_recorded"] == r["samples"], r
    assert r["missing"] == 0 and r["differ"] == 0 and r["replay_samples_lost"] == 0, r
    assert r["daemon_exit"] == 0, r


def test_another_setting_gives_other_commands(recording, tmp_path):
    # The comparison can fail: a heavier input weight changes the gain from the first period
    # of the swing-up on.
    r = replay.replay(recording, tl.build_dir(), str(tmp_path), speed=SPEED,
                      ctl_sets=["mpc.lambda=0.2"])
    print(r)
    assert r["differ"] > 0.5 * r["answers_replayed"] > 0, r
