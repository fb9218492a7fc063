"""The Q8 card's counts in SI, as the daemon decodes them (common/src/q8.c): 24-bit counters
unwrapped by the shortest difference from 0 at power-on, the cart in metres from where it stood,
the rod angle pi + counts * 2 pi / counts_per_rev (0 upright)."""
import math

import numpy as np


class Q8Config:
    def __init__(self, counter_bits=24, cart_m_per_count=22.75e-6, pend_counts_per_rev=4096):
        self.counter_bits = counter_bits
        self.cart_m_per_count = cart_m_per_count
        self.pend_counts_per_rev = pend_counts_per_rev


def unwrap_counts(raw, bits):
    """Total counts since power-on for a sequence of raw readings (the first is from 0)."""
    rng = 1 << bits
    r = np.asarray(raw, dtype=np.int64) & (rng - 1)
    d = np.diff(np.concatenate([[0], r])) & (rng - 1)
    d[d >= rng // 2] -= rng
    return np.cumsum(d)


def decode(enc_cart, enc_pend, cfg=None):
    cfg = cfg or Q8Config()
    q1 = unwrap_counts(enc_cart, cfg.counter_bits) * cfg.cart_m_per_count
    q2 = math.pi + unwrap_counts(enc_pend, cfg.counter_bits) * (2 * math.pi /
                                                                 cfg.pend_counts_per_rev)
    return q1, q2


class Unwrapper:
    """The same, one sample at a time (q8_unwrap_step)."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.last = [0, 0]
        self.total = [0, 0]

    def step(self, enc_cart, enc_pend):
        rng = 1 << self.cfg.counter_bits
        for i, raw in enumerate((enc_cart, enc_pend)):
            r = raw & (rng - 1)
            d = (r - self.last[i]) & (rng - 1)
            if d >= rng // 2:
                d -= rng
            self.total[i] += d
            self.last[i] = r
        return (self.total[0] * self.cfg.cart_m_per_count,
                math.pi + self.total[1] * 2 * math.pi / self.cfg.pend_counts_per_rev)
