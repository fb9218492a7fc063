"""The configuration of both programs, pendulumd and pendulum-sim, as a user meets it:
--check-config runs every check the start runs (exit 78 with file:line: section.key: reason),
lines of any length are one line, what --check-config prints reloads to the same settings from
any path, and only regular files are read (a directory, /dev/zero or a FIFO is refused at once
instead of hanging)."""
import os
import re
import subprocess

import pytest

import pendulum_testlib as tl

PROGRAMS = ["pendulumd", "pendulum-sim"]


def run(prog, *args, timeout=10, env=None):
    e = dict(os.environ)
    e.pop("LCM_DEFAULT_URL", None)
    e.update(env or {})
    return subprocess.run([tl.binary(prog), *args], capture_output=True, text=True,
                          timeout=timeout, env=e)


def settings(text, path):
    """The printed configuration without the origin comments that name `path` or --set (the
    path as cfg_write escapes it in a comment)."""
    path = path.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return re.sub(r" \[(--set|%s:\d+)\]$" % re.escape(path), "", text, flags=re.M)


@pytest.mark.parametrize("prog", PROGRAMS)
@pytest.mark.parametrize("n", [190, 196, 197, 200, 1000, 100000])
def test_the_tail_of_a_long_comment_sets_nothing(tmp_path, prog, n):
    # Under libinih's 200-character limit, n = 196 and 197 set the key from the comment.
    section, key = ("q8", "counter_bits")
    p = tmp_path / "long.ini"
    p.write_text(f"[{section}]\n; {'c' * n} {key} = 30\n")
    r = run(prog, "--config", str(p), "--check-config")
    assert r.returncode == 0, r.stderr
    assert re.search(rf"^{key} = 24 ", r.stdout, re.M), r.stdout


@pytest.mark.parametrize("prog", PROGRAMS)
@pytest.mark.parametrize("url", [
    "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=2097152" + "&ttl=0" * 30,  # past 200 chars
    "file:///tmp/a ;b#c \"d\" \\e.lcmlog",
    "file:///tmp/ leading and trailing blanks ",
])
def test_printed_configuration_reloads_to_the_same_settings(tmp_path, prog, url):
    assert len(url) < 256
    first = run(prog, "--check-config", "--set", f"lcm.url={url}", "--set", "q8.counter_bits=20")
    assert first.returncode == 0, first.stderr
    # A path a shell would quote: blanks, comment characters, a bracket, a newline.
    d = tmp_path / "odd; [dir] #1\nx"
    d.mkdir()
    path = str(d / "eff.ini")
    open(path, "w").write(first.stdout)
    second = run(prog, "--check-config", "--config", path)
    assert second.returncode == 0, second.stderr
    assert settings(second.stdout, path) == settings(first.stdout, path)
    # Print, reload from the same path, print again: byte-equal, origins included.
    open(path, "w").write(second.stdout)
    third = run(prog, "--check-config", "--config", path)
    assert third.returncode == 0, third.stderr
    assert third.stdout == second.stdout
    assert len(third.stdout.splitlines()) == len(first.stdout.splitlines())


@pytest.mark.parametrize("prog", PROGRAMS)
def test_only_regular_files(tmp_path, prog):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, word in ((str(tmp_path), "directory"), ("/dev/zero", "not a regular file"),
                       (str(fifo), "not a regular file")):
        r = run(prog, "--config", path, "--check-config", timeout=5)
        assert r.returncode == 78, (path, r.stderr)
        assert f"{prog}: {path}: " in r.stderr and word in r.stderr, r.stderr


# What the start refuses later (the reference, the estimator and the card when the loop is
# made, the URL when LCM opens), refused by --check-config at the line that set it.
COMMON = [
    ("[lcm]\nurl = bogus://239.255.76.67:7667\n", 2, "lcm.url: ", "unknown provider"),
    ("[lcm]\n\nurl = udpm://10.1.2.3:7667\n", 3, "lcm.url: ", "multicast"),
    ("[lcm]\nurl = udpm://239.255.76.67:7667?ttl=0&tll=1\n", 2, "lcm.url: ", "unknown option"),
    ("[q8]\ncounter_bits = 12\n", 2, "q8.counter_bits: ", "too small"),
    ("[q8]\npend_counts_per_rev = 16777216\n", 2, "q8.pend_counts_per_rev: ", "too small"),
]
DAEMON = [
    ("[reference]\nk_energy = 0\n", 2, "reference.k_energy: ", "must be positive"),
    ("[loop]\nperiod = 0.004\n[reference]\n\nk_center_p = 1\nk_energy = 0\n", 6,
     "reference.k_energy: ", "must be positive"),
]


@pytest.mark.parametrize("prog, text, line, key, reason",
                         [(p,) + c for p in PROGRAMS for c in COMMON] +
                         [("pendulumd",) + c for c in DAEMON])
def test_check_config_runs_every_check_of_the_start(tmp_path, prog, text, line, key, reason):
    p = tmp_path / "bad.ini"
    p.write_text(text)
    r = run(prog, "--config", str(p), "--check-config")
    assert r.returncode == 78, r.stderr
    assert f"{p}:{line}: {key}" in r.stderr and reason in r.stderr, r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("prog", PROGRAMS)
def test_the_environment_url_is_checked_too(prog):
    r = run(prog, "--check-config", env={"LCM_DEFAULT_URL": "udp://239.255.76.67:7667"})
    assert r.returncode == 78 and "lcm.url: " in r.stderr and "LCM_DEFAULT_URL" in r.stderr
    r = run(prog, "--check-config", env={"LCM_DEFAULT_URL": tl.LCM_URL})
    assert r.returncode == 0, r.stderr
