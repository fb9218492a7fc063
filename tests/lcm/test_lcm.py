"""Python side of the message types: round trips, robustness, and a real LCM exchange with a C
publisher inside a network namespace of this test's own."""
import random

import pytest
import pendulum_testlib as tl
from pendulum import (ctrl_status_t, drive_status_t, force_cmd_t, plant_truth_t,
                      q8_sample_t)

ALL = [q8_sample_t, force_cmd_t, plant_truth_t, ctrl_status_t, drive_status_t]


def test_every_type_starts_with_utime_and_seq():
    for t in ALL:
        assert list(t.__slots__[:2]) == ["utime", "seq"], t.__name__


@pytest.mark.parametrize("typ", ALL)
def test_round_trip_and_truncation(typ):
    m = typ()
    m.utime = 1234567890123
    m.seq = 77
    if hasattr(m, "x"):
        m.x = [0.1, -3.1, 0.3, 4.0]
    if hasattr(m, "mode_name"):
        m.mode_name = "BALANCE"
        m.reason = "ok"
    if hasattr(m, "state_name"):
        m.state_name = "FAULT"
    data = m.encode()
    d = typ.decode(data)
    assert d.utime == m.utime and d.seq == m.seq
    assert d.encode() == data
    for n in range(len(data)):
        with pytest.raises(Exception):
            typ.decode(data[:n])
    bad = bytearray(data)
    bad[0] ^= 0xFF
    with pytest.raises(ValueError):
        typ.decode(bytes(bad))
    rng = random.Random(1)
    for _ in range(300):
        junk = bytearray(data[:8]) + bytes(rng.randrange(256) for _ in range(rng.randrange(64)))
        try:
            typ.decode(bytes(junk))
        except Exception:
            pass


def test_c_publisher_python_subscriber_over_udpm():
    tl.enter_private_netns()
    lc = tl.lcm_instance()
    got = {t: [] for t in ALL}
    handlers = {"PENDULUM_Q8": (q8_sample_t, got[q8_sample_t]),
                "PENDULUM_FORCE": (force_cmd_t, got[force_cmd_t]),
                "PENDULUM_TRUTH": (plant_truth_t, got[plant_truth_t]),
                "PENDULUM_CTRL": (ctrl_status_t, got[ctrl_status_t]),
                "PENDULUM_DRIVE": (drive_status_t, got[drive_status_t])}
    count = 50
    col = tl.Collector(lc, handlers)  # subscribed before the publisher starts
    with tl.Proc([tl.binary("pendulum-lcm-test-pub"), count, 2]) as pub:
        col.run(10.0, until=lambda: not pub.alive() and all(len(v) >= count for v in got.values()))
        assert pub.wait(5) == 0, pub.output()
    col.close()
    assert all(n == 0 for n in col.bad.values()), col.bad
    for t, msgs in got.items():
        # Loopback multicast with a 2 MB buffer loses nothing at this rate.
        assert [m.seq for m in msgs] == list(range(count)), t.__name__
    q8 = got[q8_sample_t]
    assert [m.enc_cart for m in q8] == [100 * i for i in range(count)]
    assert [m.enc_pend for m in q8] == [(1 << 24) - 1 - i for i in range(count)]
    assert got[force_cmd_t][10].force == -5.0
    assert got[plant_truth_t][20].x[0] == pytest.approx(0.2)
    cs = got[ctrl_status_t][7]
    assert cs.reason == "message 7" and cs.mode_name == "SWINGUP"
    assert list(cs.khat) == pytest.approx([k + 3.5 for k in range(5)])
    assert got[drive_status_t][3].torque_actual == -30
