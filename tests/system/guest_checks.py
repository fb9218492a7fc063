"""What a guest kernel must give the CAN tests, checked from inside one guest boot.

Run by tests/system/test_guest.py as `tools/guest run -- python guest_checks.py OUT.json`; writes
every figure and verdict into OUT.json for the host side to assert on, then exits with status
EXIT_ON_PURPOSE so that the same boot also shows a command's failing status coming out.
Also runs unchanged on a host with native vcan (tools/guest runs it there without a guest).
"""
import ctypes
import json
import os
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time

EXIT_ON_PURPOSE = 3
CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: id, length, padding, data
SYNC_ID = 0x080                       # CANopen SYNC
PERIOD_NS = 5_000_000                 # the control period the drive link runs at
SYNC_COUNT = 600                      # 3 s of SYNC
LCM_GROUP, LCM_PORT = "239.255.76.67", 7667
LCM_URL = f"udpm://{LCM_GROUP}:{LCM_PORT}?ttl=0"

libc = ctypes.CDLL(None, use_errno=True)


class Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def can_socket(timeout=1.0):
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind(("vcan0",))
    s.settimeout(timeout)
    return s


def frame(can_id, data):
    return CAN_FRAME.pack(can_id, len(data), data.ljust(8, b"\0"))


def unframe(raw):
    can_id, n, data = CAN_FRAME.unpack(raw)
    return can_id, data[:n]


def check_can_raw():
    """Two CAN_RAW sockets on vcan0: 200 frames out of one arrive in order at the other."""
    tx, rx = can_socket(), can_socket()
    sent, got, rtt = [], [], []
    for i in range(200):
        f = (0x181 + (i % 4), struct.pack("<HI", i, i * 7919))
        t0 = time.perf_counter_ns()
        tx.send(frame(*f))
        got.append(unframe(rx.recv(16)))
        rtt.append((time.perf_counter_ns() - t0) / 1000)
        sent.append(f)
    rtt.sort()
    return {"sent": len(sent), "received_equal": sum(a == b for a, b in zip(sent, got)),
            "write_read_us_p50": rtt[len(rtt) // 2], "write_read_us_p99": rtt[int(len(rtt) * 0.99)]}


def check_can_utils():
    """cansend's frames reach a Python socket; a Python frame reaches candump (log format)."""
    rx = can_socket()
    subprocess.run(["cansend", "vcan0", "123#DEADBEEF"], check=True)
    from_cansend = unframe(rx.recv(16))
    dump = subprocess.Popen(["candump", "-L", "-n", "1", "vcan0,321:7FF"],
                            stdout=subprocess.PIPE, text=True)
    tx = can_socket()
    line = ""
    for _ in range(50):  # candump needs a moment to bind: resend until it has one frame
        tx.send(frame(0x321, b"\x01\x02\x03"))
        try:
            line, _ = dump.communicate(timeout=0.1)
            break
        except subprocess.TimeoutExpired:
            pass
    else:
        dump.kill()
        dump.wait()
    return {"cansend_to_socket": [from_cansend[0], from_cansend[1].hex()],
            "socket_to_candump": line.split()[-1] if line else ""}


def check_realtime():
    """SCHED_FIFO and mlockall as root, as the daemon asks for them."""
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    policy = os.sched_getscheduler(0)
    MCL_CURRENT, MCL_FUTURE = 1, 2
    ok = libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0
    vm_lck_kb = 0
    for line in open("/proc/self/status"):
        if line.startswith("VmLck:"):
            vm_lck_kb = int(line.split()[1])
    libc.munlockall()
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return {"sched_fifo": policy == os.SCHED_FIFO, "mlockall": ok, "vm_lck_kb": vm_lck_kb}


def check_lcm():
    """liblcm publish/subscribe on lo, and the datagrams' source is 127.0.0.1 (the route's src)."""
    import lcm
    lc = lcm.LCM(LCM_URL)
    got = []
    lc.subscribe("GUEST_CHECK", lambda ch, data: got.append(data))
    # A plain socket in the same group sees the sender's address that a firewall would see.
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    raw.bind(("", LCM_PORT))
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                   socket.inet_aton(LCM_GROUP) + socket.inet_aton("127.0.0.1"))
    raw.settimeout(1.0)
    for i in range(20):
        lc.publish("GUEST_CHECK", b"message %d" % i)
    sources = set()
    try:
        for _ in range(20):
            sources.add(raw.recvfrom(65536)[1][0])
    except socket.timeout:
        pass
    t_end = time.monotonic() + 2
    while len(got) < 20 and time.monotonic() < t_end:
        lc.handle_timeout(50)
    return {"published": 20, "received": len(got), "in_order": got == [b"message %d" % i for i in range(20)],
            "sources": sorted(sources)}


def check_sync_jitter():
    """SYNC every 5 ms from a SCHED_FIFO sender on absolute deadlines, timed by candump's kernel
    receive stamps; then cyclictest for as long in the same guest, as the yardstick."""
    dump = subprocess.Popen(["candump", "-L", "-n", str(SYNC_COUNT), f"vcan0,{SYNC_ID:03X}:7FF"],
                            stdout=subprocess.PIPE, text=True)
    time.sleep(0.5)  # candump bound (an exec in the guest takes about 0.3 s)
    tx = can_socket()
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))
    libc.mlockall(3)
    CLOCK_MONOTONIC, TIMER_ABSTIME = 1, 1
    now = Timespec()
    libc.clock_gettime(CLOCK_MONOTONIC, ctypes.byref(now))
    deadline = now.tv_sec * 1_000_000_000 + now.tv_nsec + PERIOD_NS
    wake_us = []
    sync = frame(SYNC_ID, b"")
    for _ in range(SYNC_COUNT):
        ts = Timespec(deadline // 1_000_000_000, deadline % 1_000_000_000)
        libc.clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ctypes.byref(ts), None)
        libc.clock_gettime(CLOCK_MONOTONIC, ctypes.byref(now))
        tx.send(sync)
        wake_us.append((now.tv_sec * 1_000_000_000 + now.tv_nsec - deadline) / 1000)
        deadline += PERIOD_NS
    libc.munlockall()
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    try:
        out, _ = dump.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        dump.kill()
        out, _ = dump.communicate()
    stamps = [float(l.split()[0].strip("()")) for l in out.splitlines() if l.startswith("(")]
    iv_us = [(b - a) * 1e6 for a, b in zip(stamps, stamps[1:])]
    cyc = subprocess.run(["cyclictest", "-q", "-m", "-p", "80", "-i", str(PERIOD_NS // 1000),
                          "-l", str(SYNC_COUNT)], capture_output=True, text=True)
    cyc_fig = {}
    for line in cyc.stdout.splitlines():
        if line.startswith("T:"):
            parts = line.replace(":", " ").split()
            for key in ("Min", "Avg", "Max"):
                cyc_fig["cyclictest_" + key.lower() + "_us"] = float(parts[parts.index(key) + 1])
    dev = sorted(abs(v - PERIOD_NS / 1000) for v in iv_us) or [0.0]
    wake_us.sort()
    return {"sent": SYNC_COUNT, "received": len(stamps),
            "period_mean_us": statistics.fmean(iv_us) if iv_us else 0.0,
            "period_std_us": statistics.pstdev(iv_us) if iv_us else 0.0,
            "period_dev_us_p99": dev[int(len(dev) * 0.99)], "period_dev_us_max": dev[-1],
            "wake_us_avg": statistics.fmean(wake_us), "wake_us_max": wake_us[-1],
            **cyc_fig, "cyclictest_rc": cyc.returncode}


def check_native_path():
    """Inside the guest this kernel has vcan, as a real target does: tools/guest must see that and
    run a command directly (no guest in the guest), with the same network set-up, status out."""
    guest = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tools", "guest")
    native = subprocess.run([guest, "native"]).returncode
    r = subprocess.run([guest, "run", "--vxcan", "--", "sh", "-c",
                        'echo "$PENDULUM_IN_GUEST"; ip -br link; ip route show table all 239.0.0.0/8;'
                        ' exit 5'], capture_output=True, text=True, timeout=60)
    return {"native": native == 0, "rc": r.returncode, "stdout": r.stdout.splitlines(),
            "stderr": r.stderr[-1000:],
            "uml_booted": "ready after" in r.stderr}


def check_share():
    """A --share folder below /tmp, where the guest mounts a fresh tmpfs: written through to the
    host (the host side reads the file back)."""
    d = os.environ["PENDULUM_TEST_SHARE"]
    with open(os.path.join(d, "from-guest"), "w") as f:
        f.write("written in the guest\n")
    return {"dir": d, "tmp_is_tmpfs": any(l.split()[1:3] == ["/tmp", "tmpfs"]
                                          for l in open("/proc/mounts"))}


def main():
    out_path = sys.argv[1]
    results = {"in_guest": os.environ.get("PENDULUM_IN_GUEST", ""), "uname": os.uname().release}
    for name, fn in [("can_raw", check_can_raw), ("can_utils", check_can_utils),
                     ("realtime", check_realtime), ("lcm", check_lcm),
                     ("sync_jitter", check_sync_jitter), ("native_path", check_native_path),
                     ("share", check_share)]:
        try:
            results[name] = fn()
        except Exception as e:  # one broken check must not hide the others' figures
            results[name] = {"error": f"{type(e).__name__}: {e}"}
        print(f"guest check {name}: {json.dumps(results[name])}", flush=True)
    with open(out_path + ".tmp", "w") as f:
        json.dump(results, f, indent=1)
    os.replace(out_path + ".tmp", out_path)
    sys.exit(EXIT_ON_PURPOSE)


if __name__ == "__main__":
    main()
