"""Whether two builds behave the same: a set of lockstep runs, each recorded from the bus, reduced
to what in lockstep is a function of the settings alone, message by message.

A reshaping commit must not change what the programs do: run this against the parent's build
and against the commit's, and compare. What is kept of each message (everything that is not a
wall-clock time, a start-up's random source id, a MAC or a measured duration):
  PENDULUM_Q8     seq, t_card, both encoder counts, flags
  PENDULUM_TRUTH  seq, t, the state, applied and commanded force, energy, flags
  PENDULUM_FORCE  sample_seq (the first answer to each), force, mode, enable
  PENDULUM_EVENT  seq, t, period, from and to mode, fault code, reason, command, lost
  PENDULUM_CTRL   by the sample it describes: mode, reason, fault code, the reference, the
                  estimate, the gains, the force parts, the settings, swing-ups, faults
Messages are matched by those keys: a sample the simulator sent again, and its second answer,
are the same message. One the recorder lost (UDP, a loaded host) is said, not counted, up to
MISSING_MAX of a channel.

  same_behaviour.py --build BUILD --out FILE.json [--only NAME]...   record one build's runs
  same_behaviour.py --compare A.json B.json                           exit 0: the same

Run it in a network namespace of its own (tools/same-behaviour does): the runs' LCM traffic
must meet no other.
"""
import argparse
import json
import os
import sys
import tempfile

from pendulum import ctrl_event_t, ctrl_status_t, force_cmd_t, plant_truth_t, q8_sample_t

import pendulum_hil as hil

# name -> (simulator settings, daemon settings, simulated seconds): between them every mode,
# the supervisor's paths into SAFE and out of it, the estimator's and the phase's corner cases.
RUNS = {
    "nominal": ([], [], 12.0),
    "friction": (["plant.fc=2", "plant.fc_vel=0.001"], [], 12.0),
    "case4": ([], ["mpc.case=4"], 10.0),
    "case1": ([], ["mpc.case=1"], 8.0),
    "noise": (["noise.pend_std=0.003", "noise.cart_std=3e-5", "sim.seed=7"], [], 10.0),
    "push": (["push.time=8", "push.force=200", "push.duration=0.05"], [], 16.0),
    "glitch": (["glitch.mode=jump", "glitch.start=7", "glitch.duration=0.05",
                "glitch.jump_counts=400"], [], 14.0),
    "stuck": (["glitch.mode=stuck", "glitch.channel=cart", "glitch.start=3",
               "glitch.duration=0.3"], [], 8.0),
    "loss": (["loss.percent=3", "loss.burst_start=6", "loss.burst_duration=0.05",
              "sim.seed=3"], [], 10.0),
    "off-centre": (["sim.x0_q1=0.3", "sim.x0_q1dot=0.4"], [], 12.0),
    "off-centre-out": (["sim.x0_q1=0.35", "sim.x0_q1dot=0.9"], [], 12.0),
    "upright": (["sim.x0_q2=0.05"], [], 6.0),
    "delay": (["delay.mean=0.003"], [], 10.0),
}

CTRL_FIELDS = ("mode", "reason", "fault_code", "t_ref", "x_ref", "u_ref", "x_est", "t_sample",
               "dx", "n_gain", "khat", "u_ff", "u_fb", "u", "mpc_case", "input_weight",
               "T_pred", "horizon", "period", "swingups", "faults", "retries_left")


def _kept(channel, data):
    """The deterministic part of one message as (key, value): the key says which message it is
    (a repeat of it, or a copy the recorder got twice, has the same), the value is a repr that
    is equal for equal values (doubles by their exact repr); None for a channel not compared."""
    if channel == "PENDULUM_Q8":
        m = q8_sample_t.decode(data)
        return m.seq, (m.t_card, m.enc_cart, m.enc_pend, m.flags)
    if channel == "PENDULUM_TRUTH":
        m = plant_truth_t.decode(data)
        return m.seq, (m.t, tuple(m.x), m.force, m.force_cmd, m.energy, m.flags)
    if channel == "PENDULUM_FORCE":
        # By the sample answered: a lockstep simulator that waits too long sends its sample
        # again and gets the same answer again, under a new seq.
        m = force_cmd_t.decode(data)
        return m.sample_seq, (m.force, m.mode, m.enable)
    if channel == "PENDULUM_EVENT":
        m = ctrl_event_t.decode(data)
        return m.seq, (m.t, m.period, m.from_mode, m.to_mode, m.fault_code, m.reason, m.command,
                       m.lost)
    if channel == "PENDULUM_CTRL":
        # Published by the status side: by the sample it describes.
        m = ctrl_status_t.decode(data)
        return m.t_sample, tuple(tuple(v) if isinstance(v, (list, tuple)) else v
                                 for v in (getattr(m, f) for f in CTRL_FIELDS))
    return None


def digest(log_path):
    """channel -> {key: value} of the kept values (the first message of each key)."""
    import lcm
    kept = {}
    for ev in lcm.EventLog(log_path, "r"):
        try:
            k = _kept(ev.channel, ev.data)
        except Exception:  # malformed: a difference of its own
            k = ("malformed", ev.data.hex())
        if k is not None:
            kept.setdefault(ev.channel, {}).setdefault(repr(k[0]), repr(k[1]))
    return kept


# More of a channel's messages than this (or than MISSING_LEAST) missing from one recording (and not the other) is a
# difference; fewer is the recorder's loss (UDP on a loaded host), said but not counted.
MISSING_MAX = 0.005
MISSING_LEAST = 2


def record(build, names, out_path):
    hil.setup_loopback_multicast()
    result = {}
    with tempfile.TemporaryDirectory(prefix="same-behaviour-") as tmp:
        for name in names:
            sim_sets, ctl_sets, duration = RUNS[name]
            log_dir = os.path.join(tmp, name)
            log = os.path.join(log_dir, "run.lcmlog")
            print(f"  {name}: {duration:g} s lockstep ...", end="", flush=True)
            with hil.HilRun(build, log_dir, lockstep=True, duration=duration, sim_sets=sim_sets,
                            ctl_sets=ctl_sets, realtime=False, log_path=log) as run:
                ok = run.run(wall_timeout=duration * 4 + 30)
                rc = run.stop()
                run.rec.close()
            result[name] = {"finished": ok, "exit": rc, "channels": digest(log)}
            print(" " + ", ".join(f"{ch[9:]} {len(d)}"
                                  for ch, d in result[name]["channels"].items()))
    with open(out_path, "w") as f:
        json.dump(result, f)


def compare(a_path, b_path):
    a, b = (json.load(open(p)) for p in (a_path, b_path))
    differ = 0
    for name in sorted(set(a) | set(b)):
        ra, rb = a.get(name), b.get(name)
        if ra is None or rb is None:
            print(f"{name}: only in {'the first' if rb is None else 'the second'}")
            differ += 1
            continue
        bad, said = [], []
        if not ra["finished"] or not rb["finished"]:
            bad.append("a run did not finish")
        for ch in sorted(set(ra["channels"]) | set(rb["channels"])):
            ca, cb = ra["channels"].get(ch, {}), rb["channels"].get(ch, {})
            both = [k for k in ca if k in cb]
            changed = [k for k in both if ca[k] != cb[k]]
            missing = len(ca) + len(cb) - 2 * len(both)
            if changed:
                k = changed[0]
                bad.append(f"{ch}: {len(changed)} of {len(both)} differ, the first at {k}: "
                           f"{ca[k][:120]} vs {cb[k][:120]}")
            if missing > max(MISSING_LEAST, MISSING_MAX * max(len(ca), len(cb))):
                bad.append(f"{ch}: {len(ca)} vs {len(cb)} messages")
            elif missing:
                only = sorted(set(ca) ^ set(cb))[:3]
                said.append(f"{ch}: {missing} recorded in one run only (the recorder's loss: "
                            f"{', '.join(only)})")
        print(f"{name}: " + ("the same" if not bad else "DIFFERS") +
              "".join("\n    " + x for x in bad + said))
        differ += bool(bad)
    print(f"{len(set(a) | set(b)) - differ} of {len(set(a) | set(b))} runs the same")
    return 1 if differ else 0


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--build", help="the build folder whose bin/ runs")
    p.add_argument("--out", help="where the digests go (JSON)")
    p.add_argument("--only", action="append", choices=sorted(RUNS), help="one run (repeatable)")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"))
    a = p.parse_args()
    if a.compare:
        return compare(*a.compare)
    if not a.build or not a.out:
        p.error("--build and --out, or --compare")
    record(os.path.abspath(a.build), a.only or list(RUNS), a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
