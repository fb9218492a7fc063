#!/usr/bin/env python3
"""A hostile node on the bus: raw LCM udpm datagrams at a paced rate, for the flood tests.

    lcm_flood.py --kind junk --channel PENDULUM_Q8 --rate 20000 --seconds 10
    lcm_flood.py --kind oversized --channel PENDULUM_Q8,PENDULUM_FORCE --claim 4194304,134217728

- junk: a short LCM message ("LC02") on the channel, 40 random bytes that decode as nothing;
- oversized: the first fragment ("LC03", fragment 0 of many) of a message that claims --claim
  bytes, about 100 bytes on the wire; liblcm allocates the claimed size for each.
Channels and claims are taken in turn. --rate 0 sends as fast as this process can. It prints one
JSON line: datagrams sent, seconds, the rate reached, and the count per channel. The URL is
$LCM_DEFAULT_URL's group and port; datagrams go out with TTL 0 and loop back to this host.
"""
import argparse
import json
import os
import random
import socket
import struct
import sys
import time

FRAGMENT_MAX_PAYLOAD = 65487  # LCM's, lcm/udpm_util.h


def group_port(url):
    target = url.split("://", 1)[1].split("?", 1)[0]
    host, _, port = target.partition(":")
    return host, int(port or 7667)


def datagrams(kind, channels, claims, rng):
    """An endless cycle of (channel, datagram) with fresh LCM sequence numbers."""
    junk = [bytes(rng.randrange(256) for _ in range(40)) for _ in range(64)]
    seq = rng.randrange(1 << 31)
    i = 0
    while True:
        ch = channels[i % len(channels)]
        c = ch.encode() + b"\0"
        seq = (seq + 1) & 0xFFFFFFFF
        if kind == "junk":
            yield ch, struct.pack(">II", 0x4C433032, seq) + c + junk[i % len(junk)]
        else:
            claim = claims[i % len(claims)]
            n_frag = min(65535, -(-(claim + len(c)) // FRAGMENT_MAX_PAYLOAD))
            hdr = struct.pack(">IIIIHH", 0x4C433033, seq, claim, 0, 0, n_frag)
            yield ch, hdr + c + junk[i % len(junk)][:32] * 2
        i += 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kind", choices=("junk", "oversized"), required=True)
    ap.add_argument("--channel", required=True, help="comma-separated, taken in turn")
    ap.add_argument("--claim", default="4194304", help="oversized: claimed sizes, comma-separated")
    ap.add_argument("--rate", type=float, required=True, help="datagrams per second (0: flat out)")
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    host, port = group_port(os.environ.get("LCM_DEFAULT_URL", "udpm://239.255.76.67:7667"))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    channels = a.channel.split(",")
    gen = datagrams(a.kind, channels, [int(c) for c in a.claim.split(",")],
                    random.Random(a.seed))
    per = {ch: 0 for ch in channels}
    sent = 0
    errors = 0
    t0 = time.monotonic()
    t_end = t0 + a.seconds
    while True:
        now = time.monotonic()
        if now >= t_end:
            break
        due = 256 if a.rate <= 0 else int((now - t0) * a.rate) - sent
        if due <= 0:
            time.sleep(min(0.0005, t_end - now))
            continue
        for _ in range(min(due, 256)):
            ch, d = next(gen)
            try:
                s.sendto(d, (host, port))
                per[ch] += 1
                sent += 1
            except (BlockingIOError, OSError):
                errors += 1
    dt = time.monotonic() - t0
    print(json.dumps({"sent": sent, "seconds": dt, "rate": sent / dt, "errors": errors,
                      "per_channel": per}))
    sys.stdout.flush()


if __name__ == "__main__":
    main()
