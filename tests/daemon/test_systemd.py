"""The systemd units: `systemd-analyze verify` passes, and the hardening is what the unit
promises (the exposure score of `systemd-analyze security --offline=true` is reported)."""
import os
import re
import shutil
import subprocess

import pytest
import pendulum_testlib as tl

UNITS = os.path.join(tl.source_dir(), "daemon", "systemd")


@pytest.fixture
def unit_dir(tmp_path):
    # verify wants the ExecStart binary to exist: point the units at the ones just built.
    for unit in ("pendulumd", "pendulum-cpu-latency", "pendulum-web"):
        text = open(os.path.join(UNITS, unit + ".service")).read()
        text = text.replace("/usr/local/bin/" + unit + " ", tl.binary(unit) + " ")
        (tmp_path / (unit + ".service")).write_text(text)
    return tmp_path


@pytest.mark.skipif(not shutil.which("systemd-analyze"), reason="missing: systemd-analyze (package systemd)")
@pytest.mark.parametrize("unit", ["pendulumd", "pendulum-cpu-latency", "pendulum-web"])
def test_verify(unit_dir, unit):
    r = subprocess.run(["systemd-analyze", "verify", str(unit_dir / (unit + ".service"))],
                       capture_output=True, text=True, timeout=60)
    complaints = [l for l in (r.stdout + r.stderr).splitlines() if unit + ".service" in l]
    assert r.returncode == 0 and not complaints, r.stdout + r.stderr


def test_web_unit_promises():
    """pendulum-web: a dynamic user with no capability at all, no real-time, loopback and
    multicast only, the login token handed over as a credential."""
    text = open(os.path.join(UNITS, "pendulum-web.service")).read()
    for line in ("Type=notify", "DynamicUser=yes", "CapabilityBoundingSet=\n",
                 "AmbientCapabilities=\n", "RestrictRealtime=yes", "NoNewPrivileges=yes",
                 "ProtectSystem=strict", "IPAddressDeny=any", "IPAddressAllow=localhost",
                 "LoadCredential=pendulum-web-token:/etc/pendulum/web.token",
                 "--set web.token_file=pendulum-web-token", "RestartPreventExitStatus=78",
                 "WatchdogSec="):
        assert line in text, line
    # Loopback by default: the unit's configuration listens where the example file says.
    ini = open(os.path.join(tl.source_dir(), "web", "pendulum-web.ini")).read()
    assert "\nlisten = 127.0.0.1 " in ini


def test_unit_promises():
    text = open(os.path.join(UNITS, "pendulumd.service")).read()
    for line in ("Type=notify", "WatchdogSec=", "Restart=on-failure",
                 "CapabilityBoundingSet=CAP_SYS_NICE CAP_IPC_LOCK", "LimitRTPRIO=",
                 "LimitMEMLOCK=", "ProtectSystem=strict", "NoNewPrivileges=yes",
                 "RestrictAddressFamilies=AF_INET AF_UNIX AF_CAN", "RestartPreventExitStatus=78"):
        assert line in text, line
    netdev = open(os.path.join(UNITS, "pendulum-vcan.netdev")).read()
    assert "Kind=vcan" in netdev
    lo = open(os.path.join(UNITS, "pendulum-lcm-lo.network")).read()
    assert "Name=lo" in lo and "Destination=239.0.0.0/8" in lo and "Multicast=yes" in lo
    # The datagrams' source that IPAddressAllow=localhost accepts (tests/system/test_systemd_unit.py
    # shows the daemon failing without it under a real systemd).
    assert "PreferredSource=127.0.0.1" in lo
    # LCM's URL in the example configuration keeps its datagrams on the host.
    assert "IPAddressAllow=localhost" in text and "IPAddressAllow=multicast" in text
    # The PM QoS request by a root helper bound to the daemon, with no capability and no
    # device but the one it writes; the daemon does not try it itself there.
    assert "Wants=pendulum-cpu-latency.service" in text and "--set loop.cpu_latency=-1" in text
    helper = open(os.path.join(UNITS, "pendulum-cpu-latency.service")).read()
    for line in ("PartOf=pendulumd.service", "Before=pendulumd.service", "Type=notify",
                 "CapabilityBoundingSet=\n", "DevicePolicy=closed",
                 "DeviceAllow=/dev/cpu_dma_latency w", "PrivateNetwork=yes", "NoNewPrivileges=yes"):
        assert line in helper, line


@pytest.mark.skipif(not shutil.which("systemd-analyze"), reason="missing: systemd-analyze (package systemd)")
@pytest.mark.parametrize("unit", ["pendulumd", "pendulum-cpu-latency", "pendulum-web"])
def test_security_exposure(unit_dir, unit):
    r = subprocess.run(["systemd-analyze", "security", "--offline=true",
                        str(unit_dir / (unit + ".service"))],
                       capture_output=True, text=True, timeout=60)
    out = r.stdout + r.stderr
    m = re.search(r"Overall exposure level for %s.service:\s*([0-9.]+)\s*(\w+)" % unit, out)
    assert m, out
    print("systemd-analyze security: %s exposure %s %s" % (unit, m.group(1), m.group(2)))
    # A real-time service needs SCHED_FIFO and mlock; everything else is closed: keep it "OK"
    # or better (below 5.0 on systemd's 0-10 scale).
    assert float(m.group(1)) < 5.0, out


@pytest.mark.skipif(not shutil.which("systemd-analyze"), reason="missing: systemd-analyze (package systemd)")
@pytest.mark.parametrize("unit,dropin", [
    ("pendulumd", "pendulumd.service.d/two-hosts.conf.example"),
    ("pendulum-canbridge", "pendulum-canbridge.service.d/canbridge-two-hosts.conf.example")])
def test_verify_with_the_two_host_dropin(tmp_path, unit, dropin):
    """Each unit with its two-host drop-in installed beside it, as the README says: systemd
    reads the drop-in (verify loads it from NAME.service.d/ next to the unit) and has nothing
    to say against the pair; the drop-in's ExecStart, like the unit's, is the built program."""
    def local(text):
        return text.replace("/usr/local/bin/" + unit, tl.binary(unit))
    (tmp_path / (unit + ".service")).write_text(local(open(os.path.join(UNITS, unit + ".service")).read()))
    d = tmp_path / (unit + ".service.d")
    d.mkdir()
    (d / "two-hosts.conf").write_text(local(open(os.path.join(UNITS, dropin)).read()))
    r = subprocess.run(["systemd-analyze", "verify", str(tmp_path / (unit + ".service"))],
                       capture_output=True, text=True, timeout=60)
    complaints = [l for l in (r.stdout + r.stderr).splitlines() if unit in l]
    assert r.returncode == 0 and not complaints, r.stdout + r.stderr
    # The drop-in was read: a broken one is refused (its ExecStart a program that is not there).
    (d / "two-hosts.conf").write_text("[Service]\nExecStart=\nExecStart=/nonexistent/" + unit + "\n")
    r = subprocess.run(["systemd-analyze", "verify", str(tmp_path / (unit + ".service"))],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 or "/nonexistent/" in r.stdout + r.stderr, r.stdout + r.stderr
