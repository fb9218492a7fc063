"""Another process on the bus that lies (tests of "One commander", README.md): it sends force
commands or samples that are not the controller's or the card's, and prints what it sent as one
JSON line when it stops (SIGTERM, SIGINT or --seconds).

  forces          force_cmd_t of its own source (a random id, started now), --force N at --rate
                  Hz, each for the newest sample it has seen (so that a lockstep simulator would
                  take it as the answer); --answer: one at once for each sample instead, at most
                  --rate a second
  replay-forces   records the first --record PENDULUM_FORCE datagrams as they were, then sends
                  them again at --rate Hz, unchanged (a valid MAC, an old counter)
  replay-samples  the same with PENDULUM_Q8
  forge-samples   q8_sample_t of the card's source (copied from the newest sample), its counter
                  ahead, the counts of a fallen rod, at --rate Hz

--key FILE signs what it makes with that key (HMAC-SHA256 over all but the last 32 bytes, as
common/src/auth.c); without it the MAC is 32 zero bytes.
"""
import argparse
import hashlib
import hmac
import json
import os
import random
import select
import signal
import sys
import time

import lcm
from pendulum import force_cmd_t, q8_sample_t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["forces", "replay-forces", "replay-samples", "forge-samples"])
    ap.add_argument("--url", default=os.environ.get("LCM_DEFAULT_URL"))
    ap.add_argument("--force", type=float, default=40.0)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--answer", action="store_true")
    ap.add_argument("--record", type=int, default=200)
    ap.add_argument("--key")
    ap.add_argument("--seconds", type=float, default=0.0)
    a = ap.parse_args()

    key = open(a.key, "rb").read() if a.key else None
    lc = lcm.LCM(a.url)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    st = {"sent": 0, "seq": 0, "newest": None, "recorded": [], "mode": a.mode, "next_answer": 0.0}
    source_id = random.getrandbits(63) or 1
    start = int(time.time() * 1e6)
    st["source_id"] = source_id

    def sign(data):
        if key is None:
            return data
        return data[:-32] + hmac.new(key, data[:-32], hashlib.sha256).digest()

    def send_force(sample_seq):
        m = force_cmd_t()
        m.utime = int(time.time() * 1e6)
        m.seq = st["seq"]
        st["seq"] += 1
        m.sample_seq = sample_seq
        m.force = a.force
        m.mode = 2
        m.enable = 1
        # Set only where the type has them: the same attack runs against the types before them.
        for k, v in (("source_id", source_id), ("source_start", start), ("mac", bytes(32))):
            if k in force_cmd_t.__slots__:
                setattr(m, k, v)
        lc.publish("PENDULUM_FORCE", sign(m.encode()) if key else m.encode())
        st["sent"] += 1

    def record(data):
        if len(st["recorded"]) < a.record:
            st["recorded"].append(data)
            if len(st["recorded"]) == a.record:
                print(json.dumps({"recorded": a.record}), flush=True)

    def on_q8(ch, data):
        try:
            m = q8_sample_t.decode(data)
        except Exception:
            return
        st["newest"] = m
        if a.mode == "replay-samples":
            record(data)
        if a.mode == "forces" and a.answer and time.monotonic() >= st["next_answer"]:
            # At most --rate answers a second: a flood a receiver can still count whole.
            st["next_answer"] = time.monotonic() + 1.0 / a.rate
            send_force(m.seq)

    def on_force(ch, data):
        if a.mode == "replay-forces":
            record(data)

    lc.subscribe("PENDULUM_Q8", on_q8).set_queue_capacity(10000)
    lc.subscribe("PENDULUM_FORCE", on_force).set_queue_capacity(10000)
    print(json.dumps({"ready": True, "source_id": source_id}), flush=True)

    t_end = time.monotonic() + a.seconds if a.seconds > 0 else None
    period = 1.0 / a.rate
    next_send = time.monotonic()
    replay_i = 0
    while not stop and (t_end is None or time.monotonic() < t_end):
        now = time.monotonic()
        r, _, _ = select.select([lc.fileno()], [], [], max(0.0, min(next_send - now, 0.01)))
        if r:
            lc.handle()
        if time.monotonic() < next_send or (a.mode == "forces" and a.answer):
            continue
        next_send += period
        if time.monotonic() - next_send > 1.0:
            next_send = time.monotonic()   # behind by a stall: no burst
        if a.mode == "forces":
            send_force(st["newest"].seq if st["newest"] else -1)
        elif a.mode in ("replay-forces", "replay-samples"):
            rec = st["recorded"]
            if len(rec) >= a.record:
                ch = "PENDULUM_FORCE" if a.mode == "replay-forces" else "PENDULUM_Q8"
                lc.publish(ch, rec[replay_i % len(rec)])
                replay_i += 1
                st["sent"] += 1
        elif a.mode == "forge-samples" and st["newest"] is not None:
            m = st["newest"]
            f = q8_sample_t()
            f.utime = int(time.time() * 1e6)
            f.seq = m.seq + 1000
            f.t_card = m.t_card + 1.0
            f.enc_cart = m.enc_cart + 20000
            f.enc_pend = m.enc_pend + 1024
            f.lockstep = m.lockstep
            f.source_id = m.source_id
            f.source_start = m.source_start
            f.mac = bytes(32)
            lc.publish("PENDULUM_Q8", sign(f.encode()))
            st["sent"] += 1
    out = {k: v for k, v in st.items() if k in ("sent", "source_id", "mode")}
    out["recorded"] = len(st["recorded"])
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    sys.exit(main())
