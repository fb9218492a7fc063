"""pendulum-canbridge as a process, on this host's kernel: its configuration (exit 78 with
file:line, 64 for a bad command line), its systemd unit (the same hardening as pendulumd's),
and a link that is absent (no SocketCAN, or no such interface): it runs, publishes
PENDULUM_DRIVE with BUS_DOWN and the drive state FAULT (so the controller cuts the force), and
stops on SIGTERM with 0. The link itself is tested in the guest kernel (test_can_guest.py)."""
import os
import re
import shutil
import signal
import subprocess

import pytest
import pendulum_testlib as tl
from pendulum import drive_status_t, force_cmd_t
from pendulum_testlib import private_netns  # noqa: F401 (autouse: this module's namespace)

INI = os.path.join(tl.source_dir(), "daemon", "canbridge", "pendulum-canbridge.ini")
UNITS = os.path.join(tl.source_dir(), "daemon", "systemd")


def bridge(*args):
    return subprocess.run([tl.binary("pendulum-canbridge"), *args], capture_output=True,
                          text=True, timeout=30)


def test_example_config_is_valid():
    r = bridge("--config", INI, "--check-config")
    assert r.returncode == 0, r.stderr
    assert "interface = vcan0" in r.stdout


def test_bad_config_names_file_line_and_key(tmp_path):
    p = tmp_path / "bad.ini"
    p.write_text("[can]\ninterface = vcan0\n\n[drive]\nmax_torque = 40000\n")
    r = bridge("--config", str(p), "--check-config")
    assert r.returncode == 78
    assert re.search(r"bad\.ini:5: drive\.max_torque: ", r.stderr), r.stderr
    # A check across keys is reported against the line that set the key.
    p.write_text("[bridge]\nquick_stop_after = 0.2\nzero_after = 0.5\n")
    r = bridge("--config", str(p))
    assert r.returncode == 78
    assert re.search(r"bad\.ini:3: bridge\.zero_after: ", r.stderr), r.stderr


def test_bad_command_line_is_64():
    assert bridge("--no-such-option").returncode == 64
    assert bridge("stray").returncode == 64


def hardening(text):
    """The [Service] lines that confine the process (not what it runs or how it restarts)."""
    keep = ("Protect", "Restrict", "Private", "NoNewPrivileges", "Capability", "Ambient",
            "SystemCall", "Limit", "LockPersonality", "MemoryDeny", "RemoveIPC", "UMask",
            "DevicePolicy", "IPAddress", "DynamicUser", "ProcSubset")
    return sorted(l for l in text.splitlines() if l.startswith(keep))


def test_unit_has_the_daemons_hardening():
    ours = open(os.path.join(UNITS, "pendulum-canbridge.service")).read()
    daemons = open(os.path.join(UNITS, "pendulumd.service")).read()
    assert hardening(ours) == hardening(daemons)
    for line in ("Type=notify", "WatchdogSec=", "RestartPreventExitStatus=78",
                 "Wants=systemd-networkd-wait-online@vcan0.service"):
        assert line in ours, line
    assert not any(l.startswith(("Requires=", "BindsTo=")) for l in ours.splitlines())  # an absent link must not keep the bridge from starting


@pytest.mark.skipif(not shutil.which("systemd-analyze"), reason="systemd-analyze not installed")
def test_unit_verifies_and_scores(tmp_path):
    text = open(os.path.join(UNITS, "pendulum-canbridge.service")).read()
    text = text.replace("/usr/local/bin/pendulum-canbridge", tl.binary("pendulum-canbridge"))
    unit = tmp_path / "pendulum-canbridge.service"
    unit.write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True,
                       timeout=60)
    complaints = [l for l in (r.stdout + r.stderr).splitlines()
                  if "pendulum-canbridge.service" in l]
    assert r.returncode == 0 and not complaints, r.stdout + r.stderr
    r = subprocess.run(["systemd-analyze", "security", "--offline=true", str(unit)],
                       capture_output=True, text=True, timeout=60)
    m = re.search(r"Overall exposure level for pendulum-canbridge.service:\s*([0-9.]+)",
                  r.stdout + r.stderr)
    assert m, r.stdout + r.stderr
    print("systemd-analyze security: exposure", m.group(1))
    assert float(m.group(1)) < 5.0  # as pendulumd's: "OK" or better


def test_absent_link_is_reported_down_and_the_force_cut():
    lc = tl.lcm_instance()
    drive = []
    col = tl.Collector(lc, {"PENDULUM_DRIVE": (drive_status_t, drive)})
    # An interface that exists nowhere: the same path as a host without SocketCAN.
    p = tl.Proc([tl.binary("pendulum-canbridge"), "--config", INI,
                 "--set", "can.interface=nocan7", "--set", "bridge.priority=0"])
    try:
        col.run(1.0)
        cmd = force_cmd_t()
        cmd.mac = bytes(32)  # unsigned: the generated default encodes 32 bytes short
        cmd.force, cmd.enable, cmd.sample_seq = 10.0, 1, 5
        lc.publish("PENDULUM_FORCE", cmd.encode())
        col.run(0.5)
        assert p.alive()
    finally:
        rc = p.stop()
        col.close()
    assert rc == 0
    assert col.bad["PENDULUM_DRIVE"] == 0
    # publish_period 0.02 s: about 75 messages in 1.5 s; at least a third, loaded host or not.
    assert len(drive) >= 25, len(drive)
    for m in drive:
        assert m.bus_state == drive_status_t.BUS_DOWN
        assert m.link_fault == drive_status_t.LINK_DOWN
        assert m.state == drive_status_t.STATE_FAULT and m.state_name == "FAULT"
        assert m.torque_target == 0 and m.frames_tx == 0
    seqs = [m.seq for m in drive]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # The command was taken (its sample is what the next RPDO would carry) and sent nowhere.
    assert drive[-1].sample_seq == 5


def source_cmd(source_id, start, seq, sample_seq, force=10.0):
    m = force_cmd_t()
    m.force, m.enable, m.seq, m.sample_seq = force, 1, seq, sample_seq
    m.source_id, m.source_start, m.mac = source_id, start, bytes(32)
    return m.encode()


@pytest.mark.parametrize("configured", [False, True])
def test_one_commander_is_followed_and_the_others_counted(configured):
    """The bridge follows the first controller heard (or the configured bus.commander): another
    source's commands do not reach the drive (the RPDO's sample stays the commander's) and are
    counted on PENDULUM_DRIVE."""
    lc = tl.lcm_instance()
    drive = []
    col = tl.Collector(lc, {"PENDULUM_DRIVE": (drive_status_t, drive)})
    a, b = 0x1111, 0x2222
    sets = ["--set", "can.interface=nocan7", "--set", "bridge.priority=0"]
    if configured:
        sets += ["--set", "bus.commander=%x" % b]
    p = tl.Proc([tl.binary("pendulum-canbridge"), "--config", INI, *sets])
    try:
        col.run(0.5)
        lc.publish("PENDULUM_FORCE", source_cmd(a, 100, 0, 5))
        col.run(0.1)
        for i in range(20):
            lc.publish("PENDULUM_FORCE", source_cmd(b, 200, i, 9, force=40.0))
        col.run(0.3)
        assert p.alive()
    finally:
        rc = p.stop()
        col.close()
    assert rc == 0
    m = drive[-1]
    if configured:
        # Only b is the commander: a's one command is the foreign one.
        assert (m.commander_id, m.sample_seq, m.commands_foreign) == (b, 9, 1), m.__dict__
    else:
        assert (m.commander_id, m.sample_seq, m.commands_foreign) == (a, 5, 20), m.__dict__
    assert m.commands_forged == 0 and m.commands_replayed == 0
