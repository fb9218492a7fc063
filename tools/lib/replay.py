"""Replays a recorded lockstep run's PENDULUM_Q8 samples into a fresh pendulumd in lockstep and
checks that it answers each sample with the force command it answered in the recording.

In lockstep the daemon's answers are a function of the samples alone: the loop's time is the
card's time of the sample (q8_sample_t.t_card), the staleness check on the wall clock is off,
and a period runs once per new sample. What the replay must keep for that:
  - only PENDULUM_Q8 is played (lcm-logplayer -e): the recorded PENDULUM_FORCE would be a second
    commander on the bus, and PENDULUM_DRIVE (a drive fault) is an input of its own;
  - the daemon's settings of the recording: case, T, N and lambda are read from the recorded
    PENDULUM_CTRL, anything else must be given again with --set;
  - one sample at a time: the recording's simulator waited for each answer, the player does not.
    If two samples reach the daemon within one drain it takes the newest and predicts across the
    other (samples_lost > 0 on its PENDULUM_CTRL), and its answers differ from there on. The
    player's --speed keeps them apart (the recording ran at several thousand samples a second);
    a replay that lost samples says so rather than calling its answers a mismatch.
"""
import argparse
import os
import subprocess
import sys
import time

import lcm
from pendulum import ctrl_status_t, force_cmd_t, q8_sample_t

import lcm_tools
import pendulum_hil as hil

CHANNEL_REGEX = "^PENDULUM_Q8$"


def recorded(log):
    """From the log: the first answer to each sample (seq -> (force, mode, enable)), the
    samples' sequence numbers, and the daemon's MPC settings as its last status gives them."""
    answers, samples, last_ctrl = {}, set(), None
    for ev in lcm.EventLog(log, "r"):
        try:
            if ev.channel == "PENDULUM_Q8":
                samples.add(q8_sample_t.decode(ev.data).seq)
            elif ev.channel == "PENDULUM_FORCE":
                m = force_cmd_t.decode(ev.data)
                if m.sample_seq >= 0 and m.sample_seq in samples:
                    answers.setdefault(m.sample_seq, (m.force, m.mode, m.enable))
            elif ev.channel == "PENDULUM_CTRL":
                last_ctrl = ctrl_status_t.decode(ev.data)
        except Exception:  # malformed in the recording: not a sample, not an answer
            pass
    sets = []
    if last_ctrl is not None:
        sets = [f"mpc.case={last_ctrl.mpc_case}", f"mpc.T={last_ctrl.T_pred:.17g}",
                f"mpc.horizon={last_ctrl.horizon}", f"mpc.lambda={last_ctrl.input_weight:.17g}"]
    return answers, samples, sets


def replay(log, build_dir, work_dir, speed=0.2, ctl_sets=(), url=hil.LCM_URL, timeout=300):
    """Plays the log's samples into a fresh lockstep daemon; returns a dict of the comparison."""
    want, samples, sets = recorded(log)
    if not samples:
        raise ValueError(f"no PENDULUM_Q8 in {log}")
    os.makedirs(work_dir, exist_ok=True)
    lc = lcm.LCM(url)
    got, status = {}, []

    def on_force(ch, data):
        m = force_cmd_t.decode(data)
        got.setdefault(m.sample_seq, (m.force, m.mode, m.enable))

    def on_ctrl(ch, data):
        status.append(ctrl_status_t.decode(data))

    subs = [lc.subscribe("PENDULUM_FORCE", on_force), lc.subscribe("PENDULUM_CTRL", on_ctrl)]
    for s in subs:
        s.set_queue_capacity(200000)
    env = dict(os.environ, LCM_DEFAULT_URL=url)
    args = [os.path.join(build_dir, "bin", "pendulumd"), "--lockstep"]
    for s in sets + list(ctl_sets):
        args += ["--set", s]
    daemon = hil.Process("pendulumd-replay", args, work_dir, env)
    player = None
    try:
        # Ready once its first status is out: the status side publishes it after the loop
        # thread has started, and the loop opens its receive socket (lcm_rx) first thing, in
        # microseconds; the pause below covers that. (liblcm's LCM_SELF_TEST is gone: the
        # daemon publishes through liblcm only, which then opens no receive side.)
        t_end = time.monotonic() + 10
        while not status and time.monotonic() < t_end and daemon.alive():
            lc.handle_timeout(50)
        if not status:
            raise RuntimeError("the replay daemon did not start:\n" + daemon.output()[-2000:])
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            lc.handle_timeout(20)
        player_out = open(os.path.join(work_dir, "lcm-logplayer.log"), "wb")
        player = subprocess.Popen(
            [lcm_tools.lcm_tool("lcm-logplayer"), "--lcm-url=" + url,
             "-e", CHANNEL_REGEX, "-s", "%g" % speed, log],
            stdout=player_out, stderr=subprocess.STDOUT)
        player_out.close()
        t_end = time.monotonic() + timeout
        while player.poll() is None and time.monotonic() < t_end:
            lc.handle_timeout(20)
        if player.poll() is None:
            raise RuntimeError(f"lcm-logplayer did not finish in {timeout} s")
        # The answer to the last sample is on its way.
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            lc.handle_timeout(20)
    finally:
        if player is not None and player.poll() is None:
            player.kill()
            player.wait()
        rc = daemon.stop()
        for s in subs:
            lc.unsubscribe(s)

    seqs = sorted(want)
    missing = [q for q in seqs if q not in got]
    differ = [q for q in seqs if q in got and got[q] != want[q]]
    lost = max((m.samples_lost for m in status), default=0)
    return {"log": log, "samples": len(samples), "answers_recorded": len(want),
            "answers_replayed": sum(1 for q in seqs if q in got), "missing": len(missing),
            "differ": len(differ), "first_difference": (
                {"sample_seq": differ[0], "recorded": want[differ[0]], "replayed": got[differ[0]]}
                if differ else None),
            "first_missing": missing[0] if missing else None,
            "replay_samples_lost": int(lost), "daemon_exit": rc, "settings": sets + list(ctl_sets),
            "speed": speed}


def main():
    p = argparse.ArgumentParser(prog="tools/replay", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="a recorded lockstep run (run.lcmlog of tools/demo --lockstep)")
    p.add_argument("--speed", type=float, default=0.2,
                   help="lcm-logplayer's speed against the recording (default 0.2)")
    p.add_argument("--set", dest="ctl_sets", action="append", default=[], metavar="S.K=V",
                   help="a pendulumd setting of the recording beyond case, T, N, lambda")
    p.add_argument("--build", required=True)
    p.add_argument("--out", required=True, help="folder for the replay daemon's output")
    a = p.parse_args()
    hil.setup_loopback_multicast()
    r = replay(a.log, a.build, a.out, a.speed, a.ctl_sets)
    print(f"[replay] {r['samples']} samples of {a.log} at speed {a.speed:g}, settings "
          f"{' '.join(r['settings'])}")
    print(f"[replay] {r['answers_replayed']} of {r['answers_recorded']} recorded answers came "
          f"again; {r['differ']} differ, {r['missing']} missing; the replay lost "
          f"{r['replay_samples_lost']} samples; pendulumd exit {r['daemon_exit']}")
    if r["first_difference"]:
        print(f"[replay] first difference: {r['first_difference']}")
    same = r["differ"] == 0 and r["missing"] == 0 and r["daemon_exit"] == 0
    if not same and r["replay_samples_lost"]:
        print("[replay] the daemon took two samples at once: replay again with a lower --speed")
    print("[replay] " + ("the same force commands: OK" if same else "NOT the same force commands"))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
