"""The Q8 card's counts in SI, as the daemon decodes them (common/src/q8.c): 24-bit counters
unwrapped by the shortest difference from 0 at power-on, the cart in metres from where it stood,
the rod angle pi + counts * 2 pi / counts_per_rev (0 upright).

The card's conventions are the daemon's `[q8]` settings, read from its INI file (the source
tree's daemon/pendulumd.ini unless another is named), never restated here."""
import math
import os

import numpy as np

import pendulum_ini

DAEMON_INI = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..",
                                           "daemon", "pendulumd.ini"))


class Q8Config:
    """counter_bits, cart_m_per_count, pend_counts_per_rev as `[q8]` of the daemon's INI file
    says; any left out is taken from that file (`ini`, default DAEMON_INI)."""

    def __init__(self, counter_bits=None, cart_m_per_count=None, pend_counts_per_rev=None,
                 ini=None):
        if None in (counter_bits, cart_m_per_count, pend_counts_per_rev):
            f = Q8Config.from_ini(ini or DAEMON_INI)
            counter_bits = f.counter_bits if counter_bits is None else counter_bits
            cart_m_per_count = f.cart_m_per_count if cart_m_per_count is None else cart_m_per_count
            if pend_counts_per_rev is None:
                pend_counts_per_rev = f.pend_counts_per_rev
        self.counter_bits = counter_bits
        self.cart_m_per_count = cart_m_per_count
        self.pend_counts_per_rev = pend_counts_per_rev

    @classmethod
    def from_ini(cls, path):
        """The `[q8]` section of a pendulumd INI file (pendulum_ini.ConfigError, against the
        line, when a value is missing or not one the daemon would take)."""
        # The daemon holds the ranges; here only what the arithmetic needs (positive values).
        v = pendulum_ini.read_file(path)
        return cls(counter_bits=pendulum_ini.number(v, "q8", "counter_bits", 1, 63, integer=True),
                   cart_m_per_count=pendulum_ini.number(v, "q8", "cart_m_per_count", 1e-300),
                   pend_counts_per_rev=pendulum_ini.number(v, "q8", "pend_counts_per_rev", 1,
                                                           integer=True))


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
