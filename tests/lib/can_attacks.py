"""Other nodes on the drive's CAN bus while the daemon balances (issue 19): each attack as the
frames a second socket writes, and what it did, measured from the bus (candump) and the cart
(PENDULUM_TRUTH) alone, so that the same measurement runs against any build of the programs.

- time to the fault: from the attack's first frame to the bridge's safe state on the bus (its
  RPDO with disable voltage, its SYNC, its NMT stop), in ms and in the bridge's SYNCs between;
- the force at the cart: how long it was the foreign torque, and how long after the safe state
  until it was zero and stayed so; its largest magnitude during the attack.

tests/can/test_can_guest.py asserts these limits; tests/can/measure_attacks.py prints them for
a build as it is, without a reset between attacks (a build whose bridge does not halt would
never need one).
"""
import math
import socket
import struct
import threading
import time

CAN_ERR_FLAG = 0x20000000
CAN_ERR_BUSOFF = 0x40
NODE = 1
FOREIGN_PERMILLE = 900  # the foreign RPDO's torque: 45 N at the bridge's scale
FORCE_TOL = 1.0         # N: "the foreign torque" is within this of it


def frame(ident, data=b""):
    return struct.pack("=IB3x8s", ident, len(data), data.ljust(8, b"\0"))


def sdo_write(index, sub, value, size):
    cmd = {1: 0x2F, 2: 0x2B, 4: 0x23}[size]
    return frame(0x600 + NODE, struct.pack("<BHBI", cmd, index, sub, value))


FOREIGN_RPDO = frame(0x200 + NODE, struct.pack("<HhI", 0x000F, FOREIGN_PERMILLE, 0xFFFFFFFF))
FOREIGN_SYNC = frame(0x080)  # without a counter: not the bridge's (which counts 1..240)
# A TPDO claiming SWITCHED_ON (0x0233), no torque, mode 10, an echo of sample ..FF
FOREIGN_TPDO = frame(0x180 + NODE, struct.pack("<HhHbB", 0x0233, 0, 0, 10, 0xFF))
BOOTUP = frame(0x700 + NODE, b"\x00")
BUS_OFF = struct.pack("=IB3x8s", CAN_ERR_FLAG | CAN_ERR_BUSOFF, 8, bytes(8))


class Attack:
    """`frames`: (frame, period_s) pairs sent from a thread of the test's own until stopped
    (period 0: once); `cause` the bridge's LINK_* name it must report (None: any);
    `warn`: run with bridge.intrusion = warn (the read-back, not the intrusion check, must
    find it); `limit_ms`: the longest time to the fault allowed."""

    def __init__(self, name, frames, cause, limit_ms=10.0, warn=False, foreign_force=False,
                 hold=0.5, trigger=0):
        # trigger: the frames whose first one on the bus starts the clock (the part of the
        # attack that commands the drive)
        self.name, self.frames, self.cause, self.trigger = name, frames, cause, trigger
        self.limit_ms, self.warn, self.foreign_force, self.hold = limit_ms, warn, foreign_force, hold


ATTACKS = [
    Attack("NMT stop from another node", [(frame(0x000, bytes([0x02, NODE])), 0)], "INTRUSION"),
    Attack("NMT pre-operational from another node", [(frame(0x000, bytes([0x80, NODE])), 0)],
           "INTRUSION"),
    Attack("a boot-up heartbeat of the drive every 20 ms", [(BOOTUP, 0.02)], "REBOOT"),
    Attack("SDO write of 0x6060 (mode) := 0", [(sdo_write(0x6060, 0, 0, 1), 0)], "INTRUSION"),
    Attack("SDO write of 0x6072 (torque limit) := 1", [(sdo_write(0x6072, 0, 1, 2), 0)],
           "INTRUSION"),
    Attack("SDO write of 0x2003 (RPDO watchdog) := 0", [(sdo_write(0x2003, 0, 0, 2), 0)],
           "INTRUSION"),
    Attack("a foreign RPDO (enable, 900 per mille) and SYNC at 1 kHz",
           [(FOREIGN_RPDO + FOREIGN_SYNC, 0.001)], "INTRUSION", foreign_force=True),
    Attack("a foreign TPDO claiming SWITCHED_ON at 1 kHz", [(FOREIGN_TPDO, 0.001)], "MISMATCH"),
    Attack("error frames claiming bus-off, a foreign node feeding the drive's watchdog",
           [(BUS_OFF, 0.01), (FOREIGN_RPDO + FOREIGN_SYNC, 0.005)], "INTRUSION",
           foreign_force=True, trigger=1),
    # With intrusion a warning, only the read-back (every second) finds a change the TPDOs do
    # not show, as one made through the drive's own service port would be.
    Attack("SDO write of 0x2003 := 0, intrusion a warning: the read-back",
           [(sdo_write(0x2003, 0, 0, 2), 0)], "CONFIG", limit_ms=1100.0, warn=True, hold=1.5),
]


class Sender:
    """The attack's frames from a raw CAN socket, each at its period, until stop()."""

    def __init__(self, iface, attack):
        self.s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        self.s.bind((iface,))
        self.attack = attack
        self.stop_flag = threading.Event()
        self.sent = 0
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.time()
        self.t.start()

    def _send(self, data):
        for i in range(0, len(data), 16):
            try:
                self.s.send(data[i:i + 16])
                self.sent += 1
            except OSError:
                pass  # a full queue: the attacker is as fast as the bus lets it be

    def _run(self):
        due = [time.monotonic() for _ in self.attack.frames]
        once = [p == 0 for _, p in self.attack.frames]
        while not self.stop_flag.is_set():
            now = time.monotonic()
            for i, (data, period) in enumerate(self.attack.frames):
                if now >= due[i] and (period > 0 or once[i]):
                    self._send(data)
                    once[i] = False
                    due[i] = now + period if period > 0 else float("inf")
            nxt = min(due) - time.monotonic()
            if nxt == float("inf"):
                break
            self.stop_flag.wait(max(0.0, min(nxt, 0.001)))

    def stop(self):
        self.stop_flag.set()
        self.t.join(2)
        self.s.close()
        return self.sent


def safe_state_at(rows, t_from):
    """The bridge's safe state on the bus after t_from: its RPDO with disable voltage and zero
    torque, the SYNC with a counter after it, and its NMT stop for the node. @return (time,
    index of the NMT stop) or None."""
    for i in range(2, len(rows)):
        t, ident, data, err = rows[i]
        if t < t_from or err or ident != 0x000 or data[:2] != bytes([0x02, NODE]):
            continue
        r, s = rows[i - 2], rows[i - 1]
        if (r[1] == 0x200 + NODE and r[2][:4] == bytes(4) and s[1] == 0x080 and len(s[2]) == 1):
            return t, i
    return None


def frame_key(data):
    """(identifier, data, is an error frame) of one struct can_frame."""
    ident, n, payload = struct.unpack("=IB3x8s", data)
    return ident & 0x1FFFFFFF, payload[:n], bool(ident & CAN_ERR_FLAG)


def attack_frames(attack):
    """The frames that start the attack's clock: those of its trigger."""
    d = attack.frames[attack.trigger][0]
    return {frame_key(d[i:i + 16]) for i in range(0, len(d), 16)}


def measure(attack, rows, truth, t_attack, t_end):
    """What the attack did, from the candump rows (t, id, data, err) and the plant_truth_t
    messages between `t_attack` (wall clock) and `t_end` (the reset, or the end). ms."""
    keys = attack_frames(attack)
    first = next((r for r in rows if r[0] >= t_attack - 0.05 and (r[1], r[2], r[3]) in keys),
                 None)
    t0 = first[0] if first else t_attack
    out = {"attack": attack.name}
    safe = safe_state_at(rows, t0)
    t_f = safe[0] if safe and safe[0] <= t_end else None
    out["time_to_fault_ms"] = (t_f - t0) * 1e3 if t_f is not None else None
    if t_f is not None:
        out["syncs_to_fault"] = sum(1 for r in rows if t0 < r[0] <= t_f and r[1] == 0x080 and
                                    len(r[2]) == 1 and not r[3])
    during = [m for m in truth if t0 - 0.01 <= m.utime * 1e-6 <= t_end]
    tr = [(m.utime * 1e-6, m.force) for m in during]
    if not tr:
        return out
    out["max_abs_force_n"] = max(abs(f) for _, f in tr)
    # How far the rod got from upright meanwhile (rad): still up, or falling in SAFE.
    out["max_angle_rad"] = max(abs((m.x[1] + math.pi) % (2 * math.pi) - math.pi) for m in during)
    if attack.foreign_force:
        foreign = [t for t, f in tr if abs(f - FOREIGN_PERMILLE * 0.05) < FORCE_TOL]
        out["foreign_force_ms"] = (foreign[-1] - foreign[0]) * 1e3 + 1.0 if foreign else 0.0
    if t_f is not None:
        nonzero = [t for t, f in tr if t >= t_f and abs(f) > 0.01]
        out["zero_after_fault_ms"] = (nonzero[-1] - t_f) * 1e3 + 1.0 if nonzero else 0.0
    else:
        out["force_at_end_n"] = tr[-1][1]
    return out


def have_iface(iface):
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind((iface,))
        s.close()
        return True
    except OSError:
        return False

