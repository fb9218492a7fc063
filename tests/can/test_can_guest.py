"""The drive link on a real SocketCAN bus: vcan0 in a guest kernel (tools/guest run; natively
where the host has vcan). One guest runs this whole file (ctest test_can_guest).

- A CANopen stack neither side wrote: python canopen's LocalNode, made from the EDS, is a
  CiA 402 drive that pendulum-canbridge boots and commands; pendulum-sim --drive can is brought
  up and commanded by python canopen's BaseNode402.
- candump of the bridge and the emulator: SYNC at the control rate, the RPDO before each SYNC
  and the TPDO after it, decoded through the DBC to the commanded values; the figures (SYNC
  period and jitter beside cyclictest in the same guest, PENDULUM_FORCE to applied torque).
- The full loop (simulator --drive can, bridge, daemon) swings up and balances in lockstep.
  (In real time the guest's stalls on a loaded host, 30-210 ms, exceed the daemon's staleness
  limit: that run is not part of this file.)
- The bridge killed mid-run: the emulator's watchdog zeroes the torque within its time.
- Error frames (CAN_ERR_FLAG) written onto the bus, bus-off, the link down and up: reported on
  PENDULUM_DRIVE, the force cut, recovered.

Timing in a guest is judged only loosely and against cyclictest in the same guest.
"""
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

import canopen
import cantools
import numpy as np
import pytest
import lcm
import pendulum_bus as bus
import pendulum_testlib as tl
import pendulum_hil as hil
import can_attacks as ca
import demo_can
import pendulum_auth
from pendulum import (ctrl_event_t, ctrl_status_t, drive_status_t, force_cmd_t, operator_cmd_t,
                      plant_truth_t)

IFACE = "vcan0"
DBC = os.path.join(tl.source_dir(), "daemon", "can", "pendulum.dbc")
EDS = os.path.join(tl.source_dir(), "daemon", "can", "pendulum-drive.eds")
INI = os.path.join(tl.source_dir(), "daemon", "canbridge", "pendulum-canbridge.ini")
NODE = 1
PERIOD = 0.005
FIGURES = {}


def have_vcan():
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind((IFACE,))
        s.close()
        return True
    except OSError:
        return False


def ensure_can_bcm():
    """python-can's periodic sends (canopen's heartbeat producer and SYNC) use CAN_BCM, a
    module the guest does not load by itself: load it with the guest's helper."""
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, socket.CAN_BCM).close()
        return
    except OSError:
        pass
    cache = os.path.join(tl.source_dir(), ".cache", "uml")
    mods = subprocess.run(["find", cache, "-name", "can-bcm.ko"], capture_output=True,
                          text=True).stdout.split()
    assert mods, "no can-bcm module in " + cache
    subprocess.run([os.path.join(cache, "guest_helper"), "load", mods[0]], check=True)


@pytest.fixture(scope="module", autouse=True)
def needs_socketcan():
    # Not a skip: this file is run through tools/guest, where vcan0 must exist.
    assert have_vcan(), "no %s here: run this file with tools/guest run" % IFACE
    ensure_can_bcm()
    # The guest's default socket buffers (416 KiB) drop LCM messages a recorder in Python
    # cannot keep up with in a lockstep run; the URL asks for 2 MiB.
    if os.environ.get("PENDULUM_IN_GUEST") == "uml":
        with open("/proc/sys/net/core/rmem_max", "w") as f:
            f.write("8388608")
    yield
    if FIGURES:
        out = os.path.join(tl.build_dir(), "can-figures.json")
        with open(out, "w") as f:
            json.dump(FIGURES, f, indent=1)
        print("figures:", json.dumps(FIGURES, indent=1))


def children():
    """This process's child processes that still run (zombies are gone already)."""
    out = []
    for pid in os.listdir("/proc"):
        try:
            with open("/proc/%s/stat" % pid) as f:
                st = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(st[1]) == os.getpid() and st[0] != "Z":
            out.append(int(pid))
    return out


@pytest.fixture(autouse=True)
def nothing_left_running():
    """A test leaves no process and no LCM receiver of its own behind. Each receiver's thread
    (liblcm's) reads every datagram of the bus, and in the guest, where every system call is
    slow, three left over by the tests before it starved the real-time loop's test: its
    daemon saw no sample for 26-52 ms again and again."""
    before = bus.lcm_sockets()
    yield
    deadline = time.monotonic() + 2.0
    while (bus.lcm_sockets() - before or children()) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = bus.lcm_sockets() - before
    assert not left, "this test left %d LCM receiver(s) open" % len(left)
    assert not children(), "this test left processes running: %s" % children()


@pytest.fixture
def logdir(tmp_path):
    return str(tmp_path)


def bridge_proc(logdir, *sets):
    args = [tl.binary("pendulum-canbridge"), "--config", INI]
    for s in sets:
        args += ["--set", s]
    return hil.Process("pendulum-canbridge", args, logdir, dict(os.environ, LCM_DEFAULT_URL=tl.LCM_URL))


def sim_proc(logdir, *sets, lockstep=False, duration=0):
    args = [tl.binary("pendulum-sim"), "--drive", "can",
            "--set", "sim.mode=" + ("lockstep" if lockstep else "realtime"),
            "--set", "sim.duration=%g" % duration]
    if not lockstep:
        # The drive's firmware: SCHED_FIFO, below the bridge (45), above the test's Python.
        args += ["--set", "sim.rt_priority=40"]
        # No daemon here: the Q8 and truth streams (1 kHz each by default) only load the one
        # CPU of the guest, where every system call is slow; at 200 Hz the emulator keeps up.
        args += ["--set", "sim.sample_period=0.005"]
    for s in sets:
        args += ["--set", s]
    return hil.Process("pendulum-sim", args, logdir, dict(os.environ, LCM_DEFAULT_URL=tl.LCM_URL))


class Candump:
    """candump -L of vcan0 (error frames too) into a file, parsed into (t, id, data, err).

    In the guest it writes into the guest's own /tmp (a tmpfs) and the file is copied into the
    log folder at the end: the folder is on hostfs, where each of candump's writes is a slow
    call into the host, and UML's kernel, which preempts nothing inside a system call, held
    the real-time programs up behind them (gaps of 10-50 ms in the samples while it ran)."""

    def __init__(self, logdir):
        self.keep = os.path.join(logdir, "candump.log")
        in_guest = os.environ.get("PENDULUM_IN_GUEST") == "uml"
        self.path = ("/tmp/candump-%d.log" % os.getpid()) if in_guest else self.keep
        self.f = open(self.path, "w")
        self.p = subprocess.Popen(["candump", "-L", IFACE + ",0:0,#FFFFFFFF"],
                                  stdout=self.f, stderr=subprocess.DEVNULL)
        time.sleep(0.3)

    def stop(self):
        self.p.send_signal(signal.SIGTERM)
        self.p.wait(5)
        self.f.close()
        if self.path != self.keep:
            shutil.copyfile(self.path, self.keep)
            os.remove(self.path)
            self.path = self.keep
        rows = []
        for line in open(self.path):
            m = re.match(r"\((\d+\.\d+)\) \S+ ([0-9A-F]+)#([0-9A-F]*)", line.strip())
            if m:
                ident = int(m.group(2), 16)
                rows.append((float(m.group(1)), ident & 0x1FFFFFFF, bytes.fromhex(m.group(3)),
                             len(m.group(2)) == 8 and bool(ident & 0x20000000)))
        return rows


class Drives:
    """PENDULUM_DRIVE and PENDULUM_TRUTH, collected in a thread of their own."""

    def __init__(self, truth=False):
        self.lc = bus.Bus(tl.LCM_URL)
        self.drive, self.truth = [], []
        self.lc.subscribe("PENDULUM_DRIVE", lambda c, d: self.drive.append(
            (time.monotonic(), drive_status_t.decode(d)))).set_queue_capacity(100000)
        if truth:  # 1 kHz: only where a test needs it, Python in the guest is slow
            self.lc.subscribe("PENDULUM_TRUTH", lambda c, d: self.truth.append(
                (time.monotonic(), plant_truth_t.decode(d)))).set_queue_capacity(100000)
        self.stop_flag = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        while not self.stop_flag:
            self.lc.handle_timeout(20)

    def wait(self, pred, timeout):
        """True once a message received from now on (or the latest one) satisfies pred."""
        t_end = time.monotonic() + timeout
        i = max(len(self.drive) - 1, 0)
        while time.monotonic() < t_end:
            n = len(self.drive)
            if any(pred(m) for _, m in self.drive[i:n]):
                return True
            i = n
            time.sleep(0.01)
        return False

    def close(self):
        self.stop_flag = True
        self.t.join(2)
        self.lc.close()


def command(lc, seq, force, sample_seq=None):
    m = force_cmd_t()
    m.mac = bytes(32)
    m.utime = int(time.time() * 1e6)
    m.seq = seq
    m.sample_seq = seq if sample_seq is None else sample_seq
    m.force = force
    m.enable = 1
    lc.publish("PENDULUM_FORCE", m.encode())


def commander(lc, force_fn, stop, sent):
    """Publishes PENDULUM_FORCE every 5 ms on absolute deadlines until `stop` is set."""
    t0 = time.monotonic()
    k = 0
    while not stop.is_set():
        t = time.time()  # before the publish: the bridge (FIFO) may answer within it
        command(lc, k, force_fn(k))
        sent.append((t, k))
        k += 1
        delay = t0 + k * PERIOD - time.monotonic()
        if delay > 0:
            time.sleep(delay)


def up(drives):
    return drives.wait(lambda m: m.link_fault == drive_status_t.LINK_OK and
                       m.state == drive_status_t.STATE_OPERATION_ENABLED, 20)


# ---- against python canopen ----

class Cia402LocalDrive:
    """A CiA 402 drive made of python canopen's LocalNode from the EDS: its own state machine
    (the standard's table, written here from the standard, not from common/src/cia402.c),
    answering each SYNC with its TPDO."""
    SW = {"SOD": 0x0250, "RTSO": 0x0231, "SO": 0x0233, "OE": 0x0237, "QS": 0x0217}

    def __init__(self, network):
        self.node = canopen.LocalNode(NODE, canopen.import_od(EDS, NODE))
        network.add_node(self.node)
        self.state = "SOD"
        self.torques = []
        self.node.sdo[0x6041].raw = self.SW[self.state]
        self.node.tpdo.read(from_od=True)
        self.node.rpdo.read(from_od=True)
        self.node.rpdo[1].add_callback(lambda m: None)
        network.subscribe(0x80, self.on_sync)
        self.node.nmt.state = "PRE-OPERATIONAL"

    def on_sync(self, cob_id, data, ts):
        if self.node.nmt.state != "OPERATIONAL":
            return
        cw = self.node.rpdo[1]["Controlword"].raw
        s = self.state
        if cw & 0x82 == 0:
            s = "SOD"
        elif cw & 0x86 == 0x02:
            s = "QS" if s == "OE" else "SOD"
        elif cw & 0x87 == 0x06:
            s = "RTSO" if s in ("SOD", "SO", "OE", "RTSO") else s
        elif cw & 0x8F == 0x07:
            s = "SO" if s in ("RTSO", "OE", "SO") else s
        elif cw & 0x8F == 0x0F:
            s = "OE" if s in ("SO", "OE", "QS") else s
        self.state = s
        t = self.node.rpdo[1]["Target torque"].raw if s == "OE" else 0
        self.torques.append((self.node.rpdo[1]["Sample sequence"].raw, t))
        tp = self.node.tpdo[1]
        tp["Statusword"].raw = self.SW[s]
        tp["Torque actual value"].raw = t
        tp["Modes of operation display"].raw = self.node.sdo[0x6060].raw
        # 0x2002, as the EDS has it: the low 8 bits of the sample the RPDO applied named.
        tp["Sample sequence echo"].raw = self.node.rpdo[1]["Sample sequence"].raw & 0xFF
        tp.transmit()


def test_bridge_boots_and_commands_a_canopen_localnode(logdir):
    net = canopen.Network()
    net.connect(interface="socketcan", channel=IFACE)
    drive = Cia402LocalDrive(net)
    drive.node.sdo[0x1017].raw = 100  # heartbeat producer before the bridge writes its own
    drives = Drives()
    b = bridge_proc(logdir, "bridge.priority=0", "drive.watchdog_ms=0")
    lc = lcm.LCM(tl.LCM_URL)
    try:
        assert up(drives), drives.drive[-1][1].__dict__ if drives.drive else "no PENDULUM_DRIVE"
        assert drive.node.sdo[0x6060].raw == 10  # the bridge set CST over SDO
        assert drive.node.nmt.state == "OPERATIONAL"
        for k in range(40):
            command(lc, k, 12.5, sample_seq=1000 + k)
            time.sleep(PERIOD)
        applied = [t for seq, t in drive.torques if seq >= 1000]
        assert applied.count(250) >= 30, applied  # 12.5 N at 0.05 N per mille
        assert any(m.torque_actual == 250 and abs(m.force_actual - 12.5) < 1e-9
                   for _, m in drives.drive)
        # Commands stopped: zero torque after bridge.zero_after (50 ms), still enabled.
        time.sleep(0.12)
        assert drive.torques[-1][1] == 0 and drive.state == "OE"
        # Then the quick stop after bridge.quick_stop_after (0.2 s).
        time.sleep(0.2)
        assert drive.state in ("QS", "SOD"), drive.state
    finally:
        assert b.stop() == 0
        drives.close()
        net.disconnect()


def test_emulator_brought_up_by_canopen_basenode402(logdir):
    sim = sim_proc(logdir)
    net = canopen.Network()
    net.connect(interface="socketcan", channel=IFACE)
    try:
        time.sleep(0.5)
        node = canopen.BaseNode402(NODE, canopen.import_od(EDS, NODE))
        # canopen's own waits (0.2-0.8 s) are for a drive on a dedicated bus; the guest on a
        # loaded host stalls the emulator longer than that now and then.
        node.TIMEOUT_CHECK_TPDO = 1.0
        node.TIMEOUT_SWITCH_STATE_SINGLE = 2.0
        node.TIMEOUT_SWITCH_STATE_FINAL = 5.0
        node.TIMEOUT_SWITCH_OP_MODE = 2.0
        net.add_node(node)
        node.nmt.state = "PRE-OPERATIONAL"
        node.setup_402_state_machine()
        node.sdo[0x6060].raw = 10
        # A synchronous RPDO is canopen's to send every period (its is_periodic), and SYNC:
        # both feed the emulator's 20 ms RPDO watchdog.
        node.rpdo[1].start(PERIOD)
        net.sync.start(PERIOD)
        node.nmt.state = "OPERATIONAL"
        time.sleep(0.1)
        assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED"
        node.rpdo[1]["Target torque"].raw = 200
        node.rpdo[1].update()  # the periodic RPDO now carries it
        time.sleep(0.2)
        assert node.tpdo[1]["Torque actual value"].raw == 200
        node.state = "SWITCH ON DISABLED"
        assert node.state == "SWITCH ON DISABLED"
        time.sleep(0.1)
        assert node.tpdo[1]["Torque actual value"].raw == 0
    finally:
        net.sync.stop()
        net.disconnect()
        assert sim.stop() == 0


def test_every_eds_object_uploads_from_the_emulator(logdir):
    """The emulator alone and python canopen's SDO client: every object and sub-index of the EDS
    uploads with its data type's size, the ones that are no process data with the EDS's
    default (the emulator at power-on); the EDS and the emulator's dictionary agree (their
    rows, both ways, are tests/can/test_can_files.py's)."""
    od = canopen.import_od(EDS, NODE)
    sim = sim_proc(logdir)
    net = canopen.Network()
    net.connect(interface="socketcan", channel=IFACE)
    differ, done = [], 0
    try:
        time.sleep(0.5)
        node = canopen.RemoteNode(NODE, od)
        node.sdo.RESPONSE_TIMEOUT = 2.0  # the guest may hold the emulator up that long
        net.add_node(node)
        for index in od:
            obj = od[index]
            subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
            for v in subs:
                raw = node.sdo.upload(v.index, v.subindex)
                size = len(v.encode_raw(0 if v.data_type not in
                                        canopen.objectdictionary.datatypes.SIGNED_TYPES else -1))
                got = v.decode_raw(raw)
                done += 1
                if len(raw) != size:
                    differ.append(("%04X:%d" % (v.index, v.subindex), "size", len(raw), size))
                elif not v.pdo_mappable and v.default is not None and got != v.default:
                    differ.append(("%04X:%d" % (v.index, v.subindex), "value", got, v.default))
    finally:
        net.disconnect()
        assert sim.stop() == 0
    FIGURES["eds_objects_uploaded"] = done
    assert done >= 40 and not differ, differ


# ---- the frames on the bus, and the figures ----

def cyclictest(seconds):
    r = subprocess.run(["cyclictest", "-q", "-m", "-p", "45", "-i", "5000", "-D", str(seconds)],
                       capture_output=True, text=True, timeout=seconds + 30)
    m = re.search(r"Min:\s*(\d+)\s+Act:\s*\d+\s+Avg:\s*(\d+)\s+Max:\s*(\d+)", r.stdout)
    return {"min_us": int(m.group(1)), "avg_us": int(m.group(2)), "max_us": int(m.group(3))} if m else None


def test_candump_sync_rpdo_tpdo_and_figures(logdir):
    db = cantools.database.load_file(DBC)
    FIGURES["cyclictest_5ms_prio45"] = cyclictest(5)
    dump = Candump(logdir)
    drives = Drives()
    sim = sim_proc(logdir)
    b = bridge_proc(logdir)
    lc = lcm.LCM(tl.LCM_URL)
    sent = []
    try:
        assert up(drives)
        stop = threading.Event()
        # A torque ramp: each command's value is its own, -400..+400 per mille.
        th = threading.Thread(target=commander, args=(lc, lambda k: 0.05 * ((k % 160) * 5 - 400), stop, sent))
        th.start()
        time.sleep(4.0)
        stop.set()
        th.join()
        time.sleep(0.1)
    finally:
        assert b.stop() == 0
        assert sim.stop() == 0
        drives.close()
        rows = dump.stop()
    rows = [r for r in rows if not r[3]]
    t_sent = {k: t for t, k in sent}
    first = min(t_sent.values())
    rows = [r for r in rows if first - 0.001 <= r[0] <= max(t_sent.values())]
    syncs = [i for i, r in enumerate(rows) if r[1] == 0x080]
    assert len(syncs) > 0.8 * len(sent), (len(syncs), len(sent))
    # Each TPDO answers the latest SYNC before it whose RPDO carried the sample it echoes (the
    # emulator may answer after the next RPDO when the guest stalls it, and answers nothing
    # while the bridge re-boots it after a stall that cost a heartbeat).
    bad_order = late = timer_cycles = zeroed = 0
    seen, seen_lat = set(), set()
    lat = []
    answered = set()
    for j, row in enumerate(rows):
        if row[1] != 0x181 or j < syncs[0]:
            continue
        t = db.decode_message(row[1], row[2], decode_choices=False)
        i = next((i for i in reversed(syncs) if i < j and i not in answered and
                  rows[i - 1][1] == 0x201 and
                  db.decode_message(0x201, rows[i - 1][2])["SampleSeq"] % 256 == t["SampleSeqEcho"]),
                 None)
        if i is None:
            continue  # the answer to a SYNC before the window
        answered.add(i)
        r = db.decode_message(0x201, rows[i - 1][2])
        k = r["SampleSeq"]
        # Zero instead of the command: the bridge cut the torque (a timer cycle after zero_after,
        # or a heartbeat fault when the loaded guest stalls a process for over 0.35 s).
        assert r["TargetTorque"] in ((k % 160) * 5 - 400, 0)
        zeroed += r["TargetTorque"] != (k % 160) * 5 - 400
        timer_cycles += k in seen
        seen.add(k)
        assert t["ModeDisplay"] == 10
        late += any(rows[x][1] == 0x080 for x in range(i + 1, j))
        if k in t_sent and k not in seen_lat:  # the command's own cycle, not a timer's
            lat.append(row[0] - t_sent[k])
            seen_lat.add(k)
    # Every SYNC comes right after its RPDO (the bridge writes them back to back).
    bad_order = sum(rows[i - 1][1] != 0x201 for i in syncs)
    FIGURES["syncs_answered"] = "%d of %d" % (len(answered), len(syncs))
    # Every SYNC is answered but those lost while the bridge re-boots the drive after a guest
    # stall cost a heartbeat (measured: none lost in quiet runs).
    assert len(answered) >= 0.8 * len(syncs), FIGURES["syncs_answered"]
    assert bad_order == 0, bad_order
    FIGURES["tpdo_after_next_sync"] = late
    FIGURES["timer_cycles"] = timer_cycles
    FIGURES["zeroed_cycles"] = zeroed
    # On a quiet host none; a guest stall of a second cuts some 100 of 800 cycles.
    assert zeroed <= 0.2 * len(syncs), zeroed
    period = np.diff([rows[i][0] for i in syncs])
    lat_us = np.array(lat) * 1e6
    FIGURES["sync_period_ms"] = {"mean": float(np.mean(period) * 1e3),
                                 "std": float(np.std(period) * 1e3),
                                 "min": float(np.min(period) * 1e3),
                                 "max": float(np.max(period) * 1e3), "n": int(len(period))}
    FIGURES["force_to_tpdo_us"] = {"p50": float(np.percentile(lat_us, 50)),
                                   "p99": float(np.percentile(lat_us, 99)),
                                   "max": float(np.max(lat_us)), "n": int(len(lat_us))}
    print(FIGURES)
    # SYNC follows the commands: the mean period is the commander's 5 ms.
    assert abs(np.mean(period) - PERIOD) < 0.0005, FIGURES["sync_period_ms"]


# ---- the full loop ----

def full_loop(logdir, lockstep, duration):
    drives = Drives()
    bsets = ["bridge.lockstep=%s" % ("true" if lockstep else "false")]
    if lockstep:
        bsets += ["drive.watchdog_ms=2000", "drive.heartbeat_timeout=5", "bridge.zero_after=10",
                  "bridge.quick_stop_after=20"]
    # The simulator (the drive) starts after the bridge and the daemon: a boot that gave up
    # after 0.3 s would report the missing drive as a fault and the daemon would go SAFE.
    bsets += ["bridge.sdo_retries=50"]
    b = bridge_proc(logdir, *bsets)
    with hil.HilRun(tl.build_dir(), logdir, lockstep=lockstep, duration=duration,
                    sim_sets=["drive.source=can"]) as r:
        try:
            # The bridge boots the drive once the simulator (the emulator) is up: no wait here.
            ok = r.run(wall_timeout=duration * (3 if lockstep else 1) + 60)
            rc = r.stop()
            f = r.figures()
        finally:
            brc = b.stop()
            drives.close()
        print(json.dumps(f, indent=1))
        # The simulator's own counters say it ran the whole duration, the daemon's summary how
        # many swing-ups and faults it had. The recorder (Python in the guest) loses messages
        # of a lockstep run it lags behind on a loaded host: its record must still reach 12 s,
        # so that the balance figures (its last 5 s) come after the 8 s allowed for the swing-up.
        assert "counters: t=%.6f" % duration in r.sim.output(), r.sim.output()[-2000:]
        assert "1 swing-ups, 0 faults" in r.daemon.output(), r.daemon.output()[-2000:]
        assert f.get("t_end", 0) >= 12.0, (f, r.daemon.output()[-2000:])
        assert rc == {"pendulumd": 0, "pendulum-sim": 0} and brc == 0, rc
        assert any(m.state == drive_status_t.STATE_OPERATION_ENABLED for _, m in drives.drive)
    return f, drives


def test_full_loop_lockstep_swings_up_and_balances(logdir):
    f, drives = full_loop(logdir, True, 20.0)
    FIGURES["lockstep"] = {k: f.get(k) for k in ("swingup_time", "rms_angle_last", "rms_cart_last")}
    assert f["swingup_time"] is not None and f["swingup_time"] < 8.0, f
    assert f["upright_at_end"] and f["rms_angle_last"] < 0.02, f


def steady(r, hold, timeout=30):
    """The rod within 0.1 rad of upright for `hold` s of plant time (the truth) and the daemon
    balancing (a short gap in the samples, resumed, does not count)."""
    rec = r.rec
    seen = {"i": len(rec.truth), "since": None}

    def cond():
        tr = rec.truth
        for m in tr[seen["i"]:]:
            if abs(float(hil.wrap(m.x[1]))) >= 0.1:
                seen["since"] = None
            elif seen["since"] is None:
                seen["since"] = m.t
        seen["i"] = len(tr)
        return (seen["since"] is not None and tr[-1].t - seen["since"] >= hold and
                rec.ctrl and rec.ctrl[-1].mode in (hil.MODES["BALANCE"], hil.MODES["WAITING"]))
    return r.wait_until(cond, timeout)


def nice_threads(n):
    """Every thread of this process (liblcm's receive threads too) at nice n; Linux keeps the
    nice value per thread, and processes started before keep their own."""
    for tid in os.listdir("/proc/self/task"):
        os.setpriority(os.PRIO_PROCESS, int(tid), n)


def drive_gaps(rec):
    """The longest gaps between PENDULUM_DRIVE messages as received, ms, for a failure's text."""
    t = np.array([m.utime for m in rec.drive]) * 1e-3
    return sorted(np.diff(t))[-3:] if len(t) > 1 else []


def bridge_scale():
    """The bridge's force-to-torque scale as its INI file (the one it runs with) sets it:
    per mille of rated torque per N, and the torque limit in per mille."""
    import configparser
    ini = configparser.ConfigParser(inline_comment_prefixes=(";",))
    ini.read(INI)
    d = ini["drive"]
    return (1e3 / (float(d["rated_torque"]) * float(d["force_per_torque"])),
            int(d["max_torque"]))


def bus_against_commands(rows, forces):
    """candump rows of the daemon-driven loop, decoded through the DBC, against the daemon's
    PENDULUM_FORCE: each RPDO carries the torque of the command for its sample (the bridge's
    rounding), or zero where the bridge cut a stale command; each SYNC comes right after an
    RPDO, each TPDO reports CST (mode 10)."""
    db = cantools.database.load_file(DBC)
    per_n, limit = bridge_scale()
    rows = [r for r in rows if not r[3]]
    # The torque of each command, by the sample it names. A sample may be named by more than
    # one command (the periods that find no newer sample answer the last one again, with zero
    # force once the samples are stale): an RPDO must carry one of them.
    by_seq = {}
    for _, m in forces:
        if m.sample_seq >= 0:
            want = int(np.clip(np.round(m.force * per_n), -limit, limit)) if m.enable else 0
            by_seq.setdefault(m.sample_seq, []).append(want)
    rpdo = matched = wrong = zeroed = 0
    examples = []
    for r in rows:
        if r[1] != 0x201:
            continue
        rpdo += 1
        d = db.decode_message(0x201, r[2], decode_choices=False)
        wants = by_seq.get(d["SampleSeq"])
        if wants is None:
            continue  # a timer cycle, or a command the recorder did not keep
        matched += 1
        if min(abs(d["TargetTorque"] - w) for w in wants) <= 1:
            continue
        if d["TargetTorque"] == 0:
            # The bridge cut it: a command that reached it older than bridge.zero_after (a
            # guest stall; seen once in 365, with 366 RPDOs in the 2 s instead of 400).
            zeroed += 1
        else:
            wrong += 1
            examples.append([d["SampleSeq"], d["TargetTorque"], wants])
    syncs = [i for i, r in enumerate(rows) if r[1] == 0x080]
    modes = {db.decode_message(0x181, r[2], decode_choices=False)["ModeDisplay"]
             for r in rows if r[1] == 0x181}
    return {"rpdo": rpdo, "matched": matched, "torque_wrong": wrong, "wrong": examples[:5],
            "zeroed": zeroed,
            "syncs": len(syncs),
            "sync_after_rpdo": sum(i > 0 and rows[i - 1][1] == 0x201 for i in syncs),
            "tpdo": sum(r[1] == 0x181 for r in rows), "tpdo_modes": sorted(modes)}


def test_full_loop_realtime_balances_and_rides_out_drive_faults(logdir):
    """Simulator, bridge and daemon on the wall clock: swing-up and balance over CAN; bus-off
    and then the bridge killed mid-run: each seen by the daemon (SAFE on the drive's FAULT, and
    on PENDULUM_DRIVE gone stale), the force cut, and the rod up again after each.

    The guest is one process on a shared host, where other programs' SCHED_FIFO work freezes
    it now and then for 50-260 ms (the daemon reports the samples as stale and resumes or
    starts again): the test waits for the loop to balance steadily, as long as 30 s, before
    each fault, and allows the retries such freezes cost."""
    # The settings of tools/demo --drive can in real time (tools/lib/demo_can.py says why each),
    # with the retries the guest's freezes cost.
    ctl = demo_can.ctl_sets(False) + ["supervisor.max_retries=30"]
    sims = demo_can.sim_sets(False)
    bsets = demo_can.bridge_sets(False)
    b = bridge_proc(logdir, *bsets)
    b2 = None
    with hil.HilRun(tl.build_dir(), logdir, lockstep=False, duration=90.0, sim_sets=sims,
                    ctl_sets=ctl) as r:
        try:
            r.start()
            # This test's Python (the recorder) below the programs it watches, whose threads of
            # normal priority (the daemon's status side reads PENDULUM_DRIVE) share the CPU.
            nice_threads(10)
            rec = r.rec
            # Every change of mode as the daemon makes it (the 10 Hz status can miss a SAFE).
            events = []
            r.lc.subscribe("PENDULUM_EVENT", lambda c, d: events.append(ctrl_event_t.decode(d)))
            SAFE = hil.MODES["SAFE"]

            def drive_cut(n):
                return lambda: any(e.to_mode == SAFE and e.fault_code & ctrl_status_t.FAULT_DRIVE
                                   for e in events[n:])

            why = lambda: (rec.mode_history(), drive_gaps(rec))
            # Balanced for 4 s: the figures of the real-time loop over CAN.
            assert steady(r, 4.0), why()
            f_rt = hil.figures(rec, last=3.5)
            assert f_rt["max_angle_last"] < 0.1, (f_rt, why())
            FIGURES["realtime"] = {"swingup_time": f_rt["swingup_time"],
                                   "rms_angle_balanced_3.5s": f_rt["rms_angle_last"],
                                   "rms_cart_balanced_3.5s": f_rt["rms_cart_last"]}
            # The bus while the daemon balances, 2 s of candump through the DBC.
            dump = Candump(logdir)
            rec.pump(2.0)
            rows = dump.stop()
            # The recorder (Python, below every program it watches on the guest's one CPU) may
            # still be behind the bus: it takes what was sent before it compares.
            last = max((cantools.database.load_file(DBC).decode_message(0x201, x[2])["SampleSeq"]
                        for x in rows if x[1] == 0x201 and not x[3]), default=-1)
            rec.wait_until(lambda: any(m.sample_seq >= last for _, m in rec.force[-20:]), 10)
            bus = bus_against_commands(rows, rec.force)
            FIGURES["realtime_bus"] = bus
            # An RPDO a control period; the test's recorder (Python, on the guest's one CPU)
            # kept the commands of 325 of 499 in one run: at least 100 compared.
            assert bus["rpdo"] > 0.8 * 2.0 / PERIOD and bus["matched"] >= 100, bus
            assert bus["torque_wrong"] == 0 and bus["tpdo_modes"] == [10], bus
            assert bus["zeroed"] <= 0.05 * bus["matched"], bus
            assert bus["sync_after_rpdo"] >= 0.95 * bus["syncs"] > 0, bus
            # Bus-off: the bridge reports FAULT, the daemon goes SAFE on it, then recovers.
            n = len(events)
            err_frame(0x40)
            assert r.wait_until(drive_cut(n), 2), why()
            assert any(m.link_fault == drive_status_t.LINK_BUS_OFF for m in rec.drive)
            assert steady(r, 1.0), why()
            # The bridge killed: the emulator's watchdog stops the drive, PENDULUM_DRIVE stops
            # and the daemon goes SAFE on its age; a new bridge brings it all back.
            n = len(events)
            wall_kill = time.time()
            b.kill()
            assert r.wait_until(drive_cut(n), 2), why()
            cut = [e for e in events[n:] if "no drive status" in e.reason]
            assert cut, why()
            # Found within supervisor.drive_timeout (0.1 s) of the bridge's death (its last
            # PENDULUM_DRIVE came before it), whatever the status side's delay: the event's
            # publication may add the status thread's wake-up.
            FIGURES["dead_bridge_found_ms"] = (cut[0].utime * 1e-6 - wall_kill) * 1e3
            assert FIGURES["dead_bridge_found_ms"] <= 110.0, FIGURES["dead_bridge_found_ms"]
            t_kill = r.sim_time()
            assert r.wait_sim_time(t_kill + 0.2, 2)
            # 100 ms of watchdog after the last RPDO: zero force at the cart from then on.
            assert all(abs(m.force) < 1e-6 for m in rec.truth if m.t > t_kill + 0.1), \
                "the force was not cut at the drive"
            b2 = bridge_proc(logdir, *bsets)
            assert steady(r, 2.0), why()
            rc = r.stop()
            d = r.summaries().get("pendulumd", {})
        finally:
            nice_threads(0)
            brc = b2.stop() if b2 else None
            b.stop()
        print(rec.mode_history())
        assert rc == {"pendulumd": 0, "pendulum-sim": 0} and brc == 0, (rc, brc)
        # Two cuts at least (bus-off, the bridge killed), each recovered from, by a catch where
        # the rod was still in the balance region or else a swing-up; never FAULT.
        assert d["faults"] >= 2 and d["swingups"] >= 1 and d["mode_name"] == "STOPPED", d
        FIGURES["realtime"].update({"swingups": d["swingups"], "overruns": d["overruns"],
                                    "periods": d["periods"], "samples_stale": d["samples_stale"],
                                    "latency_us": d["latency_us"], "compute_us": d["compute_us"]})


# ---- other nodes on the bus ----

def test_other_nodes_commanding_the_drive_halt_it_within_two_periods(logdir):
    """Another node's NMT, SDO writes, RPDO and SYNC, a boot-up storm, a TPDO that lies, and
    error frames claiming bus-off while a foreign node feeds the drive's watchdog, each while
    the daemon balances in real time (tests/lib/can_attacks.py): the bridge takes the drive to
    its safe state within two control periods of the attack (the read-back of a change the
    TPDOs do not show within its period), the cart never has the foreign torque for longer,
    its force is zero within two periods of the fault, the daemon goes SAFE with the cause,
    and an operator's FAULT_RESET brings it all back."""
    results = []
    limit = 2 * PERIOD * 1e3
    for warn in (False, True):
        attacks = [a for a in ca.ATTACKS if a.warn == warn]
        bsets = demo_can.bridge_sets(False) + (["bridge.intrusion=warn"] if warn else [])
        b = bridge_proc(logdir, *bsets)
        dump = Candump(logdir)
        with hil.HilRun(tl.build_dir(), logdir, lockstep=False, duration=90.0,
                        sim_sets=demo_can.sim_sets(False),
                        ctl_sets=demo_can.ctl_sets(False) + ["supervisor.max_retries=30"]) as r:
            try:
                r.start()
                nice_threads(10)
                events = []
                r.lc.subscribe("PENDULUM_EVENT", lambda c, d: events.append(ctrl_event_t.decode(d)))
                rec = r.rec
                why = lambda: (rec.mode_history(), [e.reason for e in events[-5:]])  # noqa: E731
                assert steady(r, 2.0), why()
                spans = []
                for a in attacks:
                    n = len(events)
                    t_attack = time.time()
                    sender = ca.Sender(IFACE, a)
                    halted = r.wait_until(lambda: any(
                        m.phase == drive_status_t.PHASE_HALTED for m in rec.drive[-5:]), a.hold)
                    rec.pump(0.1)
                    sender.stop()
                    t_end = time.time()
                    cause = rec.drive[-1].fault_reason if rec.drive else ""
                    safe = [e.reason for e in events[n:] if e.to_mode == hil.MODES["SAFE"]]
                    spans.append((a, t_attack, t_end, halted, cause, safe))
                    # The operator: FAULT_RESET, which the bridge takes (the daemon is in SAFE,
                    # not FAULT: it recovers by itself once the drive is back).
                    r.lc.publish("PENDULUM_OPERATOR", pendulum_auth.operator_command(
                        operator_cmd_t.CMD_FAULT_RESET))
                    assert r.wait_until(lambda: rec.drive and
                                        rec.drive[-1].phase == drive_status_t.PHASE_RUN, 5), \
                        (a.name, rec.drive[-1].fault_reason if rec.drive else None)
                    assert steady(r, 1.0), (a.name, why())
                rc = r.stop()
            finally:
                nice_threads(0)
                brc = b.stop()
                rows = dump.stop()
        assert rc == {"pendulumd": 0, "pendulum-sim": 0} and brc == 0, (rc, brc)
        rows = [x for x in rows]
        for a, t0, t1, halted, cause, safe in spans:
            m = ca.measure(a, rows, rec.truth, t0, t1)
            m.update({"halted": halted, "cause": cause, "daemon": safe[:1]})
            results.append(m)
    FIGURES["attacks"] = results
    for m, a in zip(results, [a for w in (False, True) for a in ca.ATTACKS if a.warn == w]):
        print(json.dumps(m))
        assert m["halted"] and m["cause"].startswith(a.cause), m
        assert m["time_to_fault_ms"] is not None and m["time_to_fault_ms"] <= a.limit_ms, m
        if not a.warn:
            assert m["syncs_to_fault"] <= 2, m
        assert m.get("foreign_force_ms", 0.0) <= limit, m
        assert m["zero_after_fault_ms"] <= limit, m
        assert m["daemon"] and m["daemon"][0].startswith("the drive link: " + a.cause), m


# ---- faults ----

def test_bridge_killed_the_watchdog_zeroes_the_torque(logdir):
    dump = Candump(logdir)
    drives = Drives(truth=True)
    sim = sim_proc(logdir)
    b = bridge_proc(logdir)
    lc = lcm.LCM(tl.LCM_URL)
    stop = threading.Event()
    sent = []
    try:
        assert up(drives)
        th = threading.Thread(target=commander, args=(lc, lambda k: 10.0, stop, sent))
        th.start()
        time.sleep(1.0)
        assert any(abs(m.force - 10.0) < 0.01 for _, m in drives.truth[-200:])
        b.kill()
        time.sleep(0.5)
        stop.set()
        th.join()
        truth = list(drives.truth)
    finally:
        stop.set()
        b.stop()
        assert sim.stop() == 0
        drives.close()
        rows = dump.stop()
    last_rpdo = max(r[0] for r in rows if r[1] == 0x201)
    emcy = [r for r in rows if r[1] == 0x081 and r[0] > last_rpdo]
    assert emcy, "no EMCY after the bridge died"
    assert emcy[0][2][:2] == bytes([0x50, 0x82])  # 0x8250 RPDO timeout
    reaction = emcy[0][0] - last_rpdo
    FIGURES["watchdog_reaction_ms"] = reaction * 1e3
    # 20 ms watchdog, serviced every 1 ms step of the simulator: 20-21 ms on the emulator's
    # monotonic clock, with room above for the guest's scheduling (its cyclictest max is a few
    # ms). candump stamps frames with the guest's wall clock, which UML keeps in step with the
    # host's and which was seen 1.4 ms short of the monotonic one across 20 ms: room below too.
    assert 0.015 <= reaction <= 0.035, reaction
    assert abs(truth[-1][1].force) < 1e-6  # the torque (and force) went to zero


def err_frame(cls, d1=0):
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind((IFACE,))
    data = bytes([0, d1, 0, 0, 0, 0, 0, 0])
    s.send(struct.pack("=IB3x8s", 0x20000000 | cls, 8, data))
    s.close()


def test_error_frames_bus_off_and_link_down_up(logdir):
    drives = Drives()
    sim = sim_proc(logdir)
    b = bridge_proc(logdir)
    lc = lcm.LCM(tl.LCM_URL)
    stop = threading.Event()
    sent = []
    th = threading.Thread(target=commander, args=(lc, lambda k: 5.0, stop, sent))
    try:
        assert up(drives)
        th.start()
        assert drives.wait(lambda m: m.torque_actual == 100, 5)
        # Error passive: a warning, the force stays.
        err_frame(0x04, 0x20)  # CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE
        assert drives.wait(lambda m: m.bus_state == drive_status_t.BUS_PASSIVE and
                           m.link_fault == drive_status_t.LINK_OK and m.torque_target == 100, 2)
        err_frame(0x04, 0x40)  # CAN_ERR_CRTL_ACTIVE
        assert drives.wait(lambda m: m.bus_state == drive_status_t.BUS_ACTIVE, 2)
        # Bus-off: reported, the force cut, recovered once the bus works again.
        n0 = len(drives.drive)
        err_frame(0x40)  # CAN_ERR_BUSOFF
        assert drives.wait(lambda m: m.link_fault == drive_status_t.LINK_BUS_OFF, 2)
        assert drives.wait(lambda m: m.link_fault == drive_status_t.LINK_OK and
                           m.state == drive_status_t.STATE_OPERATION_ENABLED, 5)
        during = [m for _, m in drives.drive[n0:] if m.link_fault == drive_status_t.LINK_BUS_OFF]
        assert during and all(m.state == drive_status_t.STATE_FAULT and m.torque_target == 0
                              for m in during)
        assert drives.drive[-1][1].recoveries >= 1
        # The link taken down and up.
        subprocess.run(["ip", "link", "set", IFACE, "down"], check=True)
        assert drives.wait(lambda m: m.bus_state == drive_status_t.BUS_DOWN and
                           m.state == drive_status_t.STATE_FAULT, 2)
        subprocess.run(["ip", "link", "set", IFACE, "up"], check=True)
        assert drives.wait(lambda m: m.link_fault == drive_status_t.LINK_OK and
                           m.state == drive_status_t.STATE_OPERATION_ENABLED, 10)
        assert drives.wait(lambda m: m.torque_actual == 100, 5)
        assert drives.drive[-1][1].error_frames >= 3
    finally:
        stop.set()
        if th.is_alive():
            th.join()
        subprocess.run(["ip", "link", "set", IFACE, "up"])
        assert b.stop() == 0
        assert sim.stop() == 0
        drives.close()


def test_two_hosts_bridge_and_drive_on_the_two_sides_of_a_vxcan_pair(logdir):
    """tools/demo --two-hosts --drive can as the demo runs it (lockstep, 12 s): the daemon and
    the bridge on the controller side, the simulator with its drive on the plant side of the
    veth, the CAN bus between the two a vxcan pair. A namespace of its own (unshare --net), as
    the demo's: the two sides start from loopback alone. Up, balanced, the drive enabled."""
    out = os.path.join(logdir, "two-hosts-can")
    demo = os.path.join(tl.source_dir(), "tools", "lib", "demo.py")
    r = subprocess.run(["unshare", "--net", "--", sys.executable, demo, "--build", tl.build_dir(),
                        "--out", out, "--two-hosts", "--drive", "can", "--lockstep",
                        "--duration", "12"],
                       capture_output=True, text=True, timeout=200,
                       env=dict(os.environ, MPLCONFIGDIR=os.path.join(logdir, "matplotlib")))
    print(r.stdout[-3000:] + r.stderr[-3000:])
    assert r.returncode == 0, r.returncode
    assert "vxcan-ctl = vxcan-plant" in r.stdout and "on two hosts" in r.stdout, r.stdout[-3000:]
    with open(os.path.join(out, "summary.json")) as f:
        s = json.load(f)
    run, d = s["run"], s["run"]["drive_link"]
    FIGURES["two_hosts_lockstep"] = {"swingup_time": run["swingup_time"],
                                     "rms_angle_last": run["rms_angle_last"],
                                     "drive_messages": d["messages"],
                                     "frames_tx": d["frames_tx"], "frames_rx": d["frames_rx"]}
    assert run["drive"] == "can" and run["upright_at_end"], run
    assert run["swingup_time"] is not None and run["swingup_time"] < 8.0, run
    # The bridge heard the drive across the pair: its TPDOs came back, and it was enabled.
    assert d["frames_rx"] > 1000 and d["frames_bad"] == 0, d
    assert d["operation_enabled_share"] > 0.5, d
