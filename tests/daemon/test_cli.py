"""pendulumd's command line: help, the example configuration, and configuration errors that stop
the start with file:line and the reason, exit status 78."""
import os
import subprocess

import pytest
import pendulum_testlib as tl


def run(*args, timeout=10):
    return subprocess.run([tl.binary("pendulumd"), *args], capture_output=True, text=True,
                          timeout=timeout)


def test_help_lists_every_section():
    r = run("--help")
    assert r.returncode == 0
    for section in ("[loop]", "[mpc]", "[limits]", "[supervisor]", "[model]", "[reference]",
                    "[estimator]", "[q8]", "[lcm]", "[homing]"):
        assert section in r.stdout, section


def test_example_config_is_valid_and_complete():
    path = os.path.join(tl.source_dir(), "daemon", "pendulumd.ini")
    r = run("--config", path, "--check-config")
    assert r.returncode == 0, r.stderr
    # The example names every key the daemon has, with the daemon's defaults.
    def values(text):
        return [l.split(";")[0].strip() for l in text.splitlines()
                if "=" in l and not l.startswith(";")]
    defaults = run("--check-config")
    assert values(open(path).read()) == values(defaults.stdout)
    assert values(r.stdout) == values(defaults.stdout)


@pytest.mark.parametrize("text,line,reason", [
    ("[mpc]\nhorizon = 30\nlambda = -1\n", 3, "mpc.lambda: -1 is outside"),
    ("[mpc]\ncase = 7\n", 2, "mpc.case: 7 is outside [1, 4]"),
    ("[mpc]\nT = 0.042\n", 2, "mpc.T: 0.042 s is not a multiple of the period 0.005 s"),
    ("[loop]\nperiod = fast\n", 2, "loop.period: 'fast' is not a finite number"),
    ("[loop]\nrealtime = always\n", 2, "not one of: off, preferred, required"),
    ("[mpc]\nhorizn = 30\n", 2, "mpc.horizn: unknown key"),
    ("[mdoel]\nm1 = 0.3\n", 2, "[mdoel]: unknown section"),
    ("[model]\nm1 = 0\n", 2, "model.m1: 0 kg is outside"),
    ("[limits]\nforce_max 40\n", 2, "not a 'key = value' line"),
    # Power-on homing: each check names the line that set the key (defaults otherwise).
    ("[homing]\nmode = sideways\n", 2, "homing.mode: 'sideways' is not one of: off, left, right, offset"),
    ("[homing]\nmode = left\nstop = 0.4\n", 3, "homing.stop: 0.4 m is inside limits.track_limit (0.47 m)"),
    ("[homing]\nmode = right\nspeed = 0.05\ntimeout = 20\n", 4,
     "homing.timeout: 20 s at homing.speed 0.05 m/s is shorter than the track"),
    ("[model]\nfc = 3\n[homing]\nmode = left\nforce = 2\n", 5,
     "homing.force: 2 N does not overcome the cart's Coulomb friction model.fc (3 N)"),
    ("[homing]\nforce = 50\nmode = left\n", 2, "homing.force: 50 N is above limits.force_max (40 N)"),
    ("[homing]\nmode = offset\noffset = -0.5\n", 3, "homing.offset: -0.5 m is beyond limits.track_limit"),
    ("[homing]\nspeed = 0\n", 2, "homing.speed: 0 m/s is outside"),
    ("[supervisor]\nhoming_force = 6\n", 2, "supervisor.homing_force: unknown key"),
    # The status side below the loop, at the priority the loop gets (0 is clamped to 1).
    ("[loop]\npriority = 30\n[status]\npriority = 30\n", 4,
     "status.priority: 30 is not below loop.priority (30)"),
    ("[loop]\npriority = 0\n[status]\npriority = 1\n", 4,
     "status.priority: 1 is not below loop.priority (1)"),
])
def test_config_errors_stop_the_start(tmp_path, text, line, reason):
    p = tmp_path / "bad.ini"
    p.write_text(text)
    r = run("--config", str(p))
    assert r.returncode == 78, r.stderr
    assert f"{p}:{line}: " in r.stderr, r.stderr
    assert reason in r.stderr, r.stderr


def test_bad_set_and_missing_file():
    r = run("--set", "mpc.horizon=0")
    assert r.returncode == 78 and "--set mpc.horizon=0" in r.stderr and "outside" in r.stderr
    r = run("--config", "/nonexistent/pendulumd.ini")
    assert r.returncode == 78 and "cannot open" in r.stderr



@pytest.mark.parametrize("args", [["stray-argument"], ["--frobnicate"], ["--config"],
                                  ["--summary"], ["--config", "a.ini", "--config", "b.ini"]])
def test_bad_command_line_exits_64(args):
    # EX_USAGE, as pendulum-sim: a command line is not a configuration (78).
    r = run(*args)
    assert r.returncode == 64, (args, r.returncode, r.stderr)
    assert r.stderr.startswith("pendulumd: "), r.stderr
