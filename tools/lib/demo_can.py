"""tools/demo --drive can: the force reaches the cart over CANopen, pendulum-canbridge (the
daemon's side) to the simulator's emulated CiA 402 drive on vcan0 (README, "The drive link over
CAN"). tools/demo runs this inside a guest kernel (tools/guest) where the host has no SocketCAN;
there everything shares the guest's one CPU, and a few settings make room for that."""
import os

import numpy as np

import pendulum_hil as hil
from pendulum import drive_status_t

INI = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "daemon", "canbridge",
                   "pendulum-canbridge.ini")


def in_guest():
    return os.environ.get("PENDULUM_IN_GUEST") == "uml"


def describe(two_hosts=False):
    where = {"uml": "in a user-mode-linux guest kernel (the host has no SocketCAN)",
             "native": "on this host's own SocketCAN, in a private network namespace"}
    bus = ("vxcan-ctl = vxcan-plant (a vxcan pair from the controller side to the plant side)"
           if two_hosts else "vcan0")
    return ("CAN (pendulum-canbridge -> %s -> pendulum-sim --drive can, CiA 402 CST) " % bus +
            where.get(os.environ.get("PENDULUM_IN_GUEST"), "on this host's SocketCAN"))


def sim_sets(lockstep):
    s = ["drive.source=can"]
    if not lockstep:
        # The drive's firmware under SCHED_FIFO, below the bridge (45) and the daemon (50).
        s.append("sim.rt_priority=40")
        if in_guest():
            # Each message costs every process of the guest's one CPU a few slow system
            # calls: the Q8 card at 500 Hz, not 1 kHz (still 2.5 samples a control period).
            s.append("sim.sample_period=0.002")
    return s


def ctl_sets(lockstep):
    # The daemon cuts the force when PENDULUM_DRIVE (every 20 ms) is missing for 0.1 s. Its
    # status side reads it under SCHED_FIFO below the emulator (40): at normal priority it read
    # it up to 110 ms late in the guest, and the timeout had to be 0.25 s.
    return [] if lockstep else ["supervisor.drive_timeout=0.1", "status.priority=30"]


def bridge_sets(lockstep):
    s = ["bridge.sdo_retries=50", "bridge.lockstep=%s" % ("true" if lockstep else "false")]
    if lockstep:
        # Lockstep runs at the host's pace, not the wall clock's: no wall-clock watchdogs.
        s += ["drive.watchdog_ms=2000", "drive.heartbeat_timeout=5", "bridge.zero_after=10",
              "bridge.quick_stop_after=20"]
    elif in_guest():
        # A freeze of the whole guest by the host (50-260 ms seen on a shared 2-core machine)
        # is, on the emulator's clock, the bridge gone: the RPDO watchdog at 100 ms, not 20.
        # The emulator, one process of the guest's one CPU below the bridge and the daemon,
        # answers a SYNC 10-60 ms late now and then (0.7 % of them at a quiet moment: its TPDO
        # p50 0.9 ms, p99 7 ms, max 60 ms): a TPDO is missing after 20 periods, not 2.
        s += ["drive.watchdog_ms=100", "bridge.tpdo_periods=20"]
    return s


def start_bridge(build, out, lockstep, interface=None, url=None):
    """The bridge on vcan0 (or @p interface) and LCM on loopback (or @p url)."""
    args = [os.path.join(build, "bin", "pendulum-canbridge"), "--config", os.path.normpath(INI)]
    sets = bridge_sets(lockstep) + (["can.interface=" + interface] if interface else [])
    for x in sets:
        args += ["--set", x]
    return hil.Process("pendulum-canbridge", args, out,
                       dict(os.environ, LCM_DEFAULT_URL=url or hil.LCM_URL))


def drive_figures(rec):
    """What the bridge reported on PENDULUM_DRIVE over the run."""
    d = rec.drive
    if not d:
        return {"messages": 0}
    last = d[-1]
    t = np.array([m.utime for m in d]) * 1e-3
    enabled = sum(m.state == drive_status_t.STATE_OPERATION_ENABLED for m in d)
    return {"messages": len(d), "operation_enabled_share": enabled / len(d),
            "link_fault_at_end": int(last.link_fault), "recoveries": int(last.recoveries),
            "frames_tx": int(last.frames_tx), "frames_rx": int(last.frames_rx),
            "frames_bad": int(last.frames_bad), "error_frames": int(last.error_frames),
            "emcy_count": int(last.emcy_count),
            "max_gap_ms": float(np.max(np.diff(t))) if len(t) > 1 else None}


def print_figures(f):
    if not f.get("messages"):
        print("  drive link             no PENDULUM_DRIVE received")
        return
    print(f"  drive link (CAN)       OPERATION_ENABLED in {100 * f['operation_enabled_share']:.0f} % "
          f"of {f['messages']} PENDULUM_DRIVE, {f['frames_tx']} frames "
          f"sent, {f['frames_rx']} received, {f['frames_bad']} bad, {f['emcy_count']} EMCY, "
          f"{f['recoveries']} recoveries, PENDULUM_DRIVE gap max {f['max_gap_ms']:.0f} ms")
