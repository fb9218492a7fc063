"""Excitation run for identification: answers every Q8 sample with a force made of a multisine
(0.2-4 Hz, through the rod's natural frequency) and a slow centring of the cart, with the rod
hanging, and records the samples and the forces to an LCM log for tools/identify.

It stands where the daemon stands on the bus (PENDULUM_Q8 in, PENDULUM_FORCE out; in lockstep
it answers each sample's seq), so the log holds exactly what a rig gives: counts and commands.
Safe by construction: |F| <= --force-max (20 N), the centring grows near the track ends, and
the multisine fades while the rod swings beyond 1.2 rad from hanging.
"""
import argparse
import math
import sys
import time

import lcm
import numpy as np
from pendulum import force_cmd_t, q8_sample_t

import q8_decode

FREQS = (0.2, 0.31, 0.45, 0.69, 0.9, 1.3, 1.9, 2.7, 4.0)


class Exciter:
    def __init__(self, amplitude, force_max, track, seed):
        rng = np.random.default_rng(seed)
        self.phase = rng.uniform(0, 2 * math.pi, len(FREQS))
        self.amp = amplitude
        self.force_max = force_max
        self.track = track
        self.unwrap_state = None
        self.prev_q1 = None
        self.v1 = 0.0
        self.fade = 1.0

    def force(self, t, q1, q2, dt):
        if self.prev_q1 is not None and dt > 0:
            self.v1 += 0.2 * ((q1 - self.prev_q1) / dt - self.v1)
        self.prev_q1 = q1
        swing = abs(math.remainder(q2 - math.pi, 2 * math.pi))
        target = 0.0 if swing > 1.2 else 1.0
        self.fade += 0.01 * (target - self.fade)
        ms = sum(math.sin(2 * math.pi * f * t + p) for f, p in zip(FREQS, self.phase))
        ms *= self.amp / math.sqrt(len(FREQS) / 2.0)
        # Centring: soft in the middle, firm near the ends, so the cart wanders over +-0.2 m.
        kp = 15.0 if abs(q1) < 0.6 * self.track else 80.0
        f = self.fade * ms - kp * q1 - 8.0 * self.v1
        return max(-self.force_max, min(self.force_max, f))


def main():
    p = argparse.ArgumentParser(prog="tools/excite", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="LCM log to write")
    p.add_argument("--duration", type=float, default=120.0,
                   help="seconds of card time (120: the rod damping c to about 1 %%; 60: 3-5 %%)")
    p.add_argument("--amplitude", type=float, default=6.0, help="multisine rms, N (6)")
    p.add_argument("--force-max", type=float, default=20.0, help="force limit, N (20)")
    p.add_argument("--track", type=float, default=0.5, help="track half-length, m (0.5)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--give-up", type=float, default=10.0,
                   help="stop with status 1 after this long without a sample, s (10)")
    p.add_argument("--lcm-url", default="")
    a = p.parse_args()
    if not (0 < a.force_max <= 40 and a.amplitude >= 0 and a.duration > 0):
        p.error("need 0 < force-max <= 40 N, amplitude >= 0, duration > 0")

    lc = lcm.LCM(a.lcm_url) if a.lcm_url else lcm.LCM()
    log = lcm.EventLog(a.out, "w", overwrite=True)
    ex = Exciter(a.amplitude, a.force_max, a.track, a.seed)
    dec = q8_decode.Unwrapper(q8_decode.Q8Config())
    st = {"t0": None, "t_prev": None, "seq_out": 0, "done": False, "n": 0,
          "last_seq": None}

    def on_q8(ch, data):
        m = q8_sample_t.decode(data)
        if st["last_seq"] is not None and m.seq <= st["last_seq"]:
            return  # a re-sent sample: answered already
        st["last_seq"] = m.seq
        log.write_event(m.utime, ch, data)
        q1, q2 = dec.step(m.enc_cart, m.enc_pend)
        st["n"] += 1
        if st["t0"] is None:
            st["t0"] = m.t_card
        t = m.t_card - st["t0"]
        dt = 0.0 if st["t_prev"] is None else m.t_card - st["t_prev"]
        st["t_prev"] = m.t_card
        f = force_cmd_t()
        f.mac = bytes(32)  # unsigned: the generated default encodes 32 bytes short
        f.utime = int(time.time() * 1e6)
        f.seq = st["seq_out"]
        st["seq_out"] += 1
        f.sample_seq = m.seq
        f.force = 0.0 if t >= a.duration else ex.force(t, q1, q2, dt)
        f.mode = 0
        f.enable = 1
        buf = f.encode()
        lc.publish("PENDULUM_FORCE", buf)
        log.write_event(f.utime, "PENDULUM_FORCE", buf)
        if t >= a.duration:
            st["done"] = True

    lc.subscribe("PENDULUM_Q8", on_q8)
    quiet = 0.0
    while not st["done"]:
        n = st["n"]
        lc.handle_timeout(500)
        quiet = quiet + 0.5 if st["n"] == n else 0.0
        if quiet >= a.give_up:
            log.close()
            print(f"excite: no Q8 sample for {a.give_up:g} s, stopping ({st['n']} recorded)",
                  file=sys.stderr)
            return 1
    log.close()
    print(f"excite: {st['n']} samples, {a.duration:g} s, log {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
