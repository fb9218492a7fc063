"""One commander in real time (README.md): issue 10's attack as it was measured, another process
sending force commands of its own source at 40 N, 200 a second, for 5 s, while the real daemon
balances the rod on the real simulator. Before the source ids the rod fell (3.14 rad, the cart
at the end stop, within 10 s); now the simulator counts and ignores every one.

Limit: the largest |angle| over the attack below the real-time tier's own 0.02 rad (its rms
limit, tests/daemon/test_realtime.py): measured 0.0017 rad over a 10 s attack on a quieter host
and 0.0070 rad with other builds loading it (2.9x), where the attack itself, half applied before,
took the rod to 0.18 rad within 3 s."""
import numpy as np
import pendulum_testlib as tl
import pendulum_hil as hil
from pendulum import ctrl_status_t
from pendulum_bus import wrap
from test_commander import COUNTED, Attacker, daemon_id

from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

MAX_ANGLE_UP = 0.02
ATTACK_S = 5.0


def test_foreign_forces_at_200_per_second_are_ignored(tmp_path):
    with hil.HilRun(tl.build_dir(), str(tmp_path), lockstep=False, duration=60.0) as r:
        r.start()
        assert r.wait_until(lambda: r.rec.mode() == ctrl_status_t.MODE_BALANCE, 20.0), \
            r.rec.mode_history()
        r.rec.pump(1.0)
        me = daemon_id(r)
        t0 = r.sim_time()
        atk = Attacker("forces", "--force", "40", "--rate", "200", "--seconds", str(ATTACK_S))
        r.rec.pump(ATTACK_S + 0.2)
        sent = atk.stop()["sent"]
        t1 = r.sim_time()
        a = r.rec.arrays()
        sel = (a["t"] >= t0) & (a["t"] <= t1)
        up = float(np.max(np.abs(wrap(a["q2"][sel]))))
        rc = r.stop()
        sim, d = r.summaries()["pendulum-sim"], r.summaries()["pendulumd"]
        print("real time, %d foreign commands in %.1f s: simulator counted %d, daemon %d; max "
              "|angle| %.4f rad, max |cart| %.4f m" % (sent, t1 - t0, sim["commands_foreign"],
                                                      d["forces_foreign"], up,
                                                      float(np.max(np.abs(a["q1"][sel])))))
        assert rc == {"pendulumd": 0, "pendulum-sim": 0}, rc
        assert sent >= 0.8 * 200 * ATTACK_S, sent
        assert up < MAX_ANGLE_UP, up
        assert sim["commander_id"] == me and COUNTED * sent <= sim["commands_foreign"] <= sent
        assert COUNTED * sent <= d["forces_foreign"] <= sent and d["other_source_id"] == atk.source_id
