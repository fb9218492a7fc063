"""The bus key's rules on both sides agree: each program's start (auth_key_load in C, through
--check-config) and the Python tools (pendulum_auth.load_key) take and refuse the same key
files. A key given as a path is a regular file of 16 to 4096 bytes, named itself (no symbolic
link), that only its owner may access and that the reading user owns; a name without a '/' is
a systemd credential, taken as systemd lays it out."""
import os
import subprocess
import sys

import pytest

import pendulum_auth
import pendulum_testlib as tl

PROGRAMS = ["pendulumd", "pendulum-sim", "pendulum-canbridge"]
OTHER_UID = 54321


def key(tmp_path, name, n=32, mode=0o600):
    p = tmp_path / name
    p.write_bytes(bytes((i * 131 + 7) & 0xFF for i in range(n)))
    p.chmod(mode)
    return str(p)


def chowned(path, uid):
    os.chown(path, uid, -1)
    return path


def symlink(tmp_path, target):
    p = tmp_path / "link"
    p.symlink_to(target)
    return str(p)


def fifo(tmp_path):
    p = str(tmp_path / "fifo")
    os.mkfifo(p, 0o600)
    return p


def credentials(tmp_path, n=32, mode=0o440, uid=None):
    d = tmp_path / "credentials"
    d.mkdir()
    p = key(d, "pendulum-hmac", n, mode)
    if uid is not None:
        os.chown(p, uid, uid)
    return str(d)


# name: (how the key is made: tmp_path -> (auth.key_file, $CREDENTIALS_DIRECTORY), taken?)
CASES = {
    "off": (lambda t: ("", None), True),
    "32 bytes, 0600": (lambda t: (key(t, "k"), None), True),
    "16 bytes": (lambda t: (key(t, "k", 16), None), True),
    "15 bytes": (lambda t: (key(t, "k", 15), None), False),
    "4096 bytes": (lambda t: (key(t, "k", 4096), None), True),
    "4097 bytes": (lambda t: (key(t, "k", 4097), None), False),
    "empty file": (lambda t: (key(t, "k", 0), None), False),
    "0400": (lambda t: (key(t, "k", mode=0o400), None), True),
    "0640": (lambda t: (key(t, "k", mode=0o640), None), False),
    "0604": (lambda t: (key(t, "k", mode=0o604), None), False),
    "0620": (lambda t: (key(t, "k", mode=0o620), None), False),
    "another user's": (lambda t: (chowned(key(t, "k"), OTHER_UID), None), False),
    "a symbolic link": (lambda t: (symlink(t, key(t, "k")), None), False),
    "a FIFO": (lambda t: (fifo(t), None), False),
    "a directory": (lambda t: (str(t), None), False),
    "missing": (lambda t: (str(t / "none"), None), False),
    "credential 0440, another user's": (
        lambda t: ("pendulum-hmac", credentials(t, uid=OTHER_UID)), True),
    "credential 0400": (lambda t: ("pendulum-hmac", credentials(t, mode=0o400)), True),
    "credential of 15 bytes": (lambda t: ("pendulum-hmac", credentials(t, n=15)), False),
    "credential without $CREDENTIALS_DIRECTORY": (lambda t: ("pendulum-hmac", None), False),
}


def env_with(creds):
    e = dict(os.environ)
    e.pop("LCM_DEFAULT_URL", None)
    e.pop("CREDENTIALS_DIRECTORY", None)
    if creds:
        e["CREDENTIALS_DIRECTORY"] = creds
    return e


def c_takes(prog, key_file, creds):
    r = subprocess.run([tl.binary(prog), "--check-config", "--set", f"auth.key_file={key_file}"],
                       capture_output=True, text=True, timeout=10, env=env_with(creds))
    assert r.returncode in (0, 78), r.stderr
    if r.returncode:
        assert "auth.key_file" in r.stderr, r.stderr
    return r.returncode == 0


def python_takes(key_file, creds):
    # In a child of its own: a rule broken into a wait (a FIFO opened blocking) fails on time.
    code = ("import sys, pendulum_auth\n"
            "try:\n"
            "    pendulum_auth.load_key(sys.argv[1])\n"
            "except pendulum_auth.KeyError_ as e:\n"
            "    print(e); sys.exit(3)\n")
    r = subprocess.run([sys.executable, "-c", code, key_file], capture_output=True, text=True,
                       timeout=10, env=env_with(creds))
    assert r.returncode in (0, 3), r.stderr
    return r.returncode == 0


@pytest.mark.parametrize("case", list(CASES))
def test_c_and_python_take_and_refuse_the_same_keys(tmp_path, case):
    make, taken = CASES[case]
    if "another user" in case and os.geteuid() != 0:
        pytest.skip("missing: root (chown to another user)")
    key_file, creds = make(tmp_path)
    assert python_takes(key_file, creds) == taken, f"pendulum_auth.load_key, {case}"
    for prog in PROGRAMS:
        assert c_takes(prog, key_file, creds) == taken, f"{prog}, {case}"


def test_the_length_limits_are_the_c_sides():
    # The one restatement of a C fact in Python: held to auth.h here.
    text = open(os.path.join(tl.source_dir(), "common/include/pendulum/auth.h")).read()
    assert f"#define AUTH_KEY_MIN {pendulum_auth.KEY_MIN}\n" in text
    assert f"#define AUTH_KEY_MAX {pendulum_auth.KEY_MAX}\n" in text
