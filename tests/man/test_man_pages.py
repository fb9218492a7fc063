"""The man pages as the build makes them (build/man): each renders without a warning of groff's
(`man --warnings`, as lintian runs it), names itself and its section, lists every option its
program's --help lists (and no option the program does not), and, for an INI file's page,
lists every key of the program's table under its section with the default the program itself
reports (`--check-config`, a second implementation of the same table)."""
import gzip
import os
import re
import subprocess

import pytest
import pendulum_testlib as tl

# page -> the program it documents (section 1 and 8) or whose INI file it documents (5)
PROGRAM_PAGES = {"pendulumd.8": "pendulumd", "pendulum-canbridge.8": "pendulum-canbridge",
                 "pendulum-cpu-latency.8": "pendulum-cpu-latency", "pendulum-sim.1": "pendulum-sim",
                 "pendulum-mpc.1": "pendulum-mpc"}
CONF_PAGES = {"pendulumd.conf.5": "pendulumd", "pendulum-sim.conf.5": "pendulum-sim",
              "pendulum-canbridge.conf.5": "pendulum-canbridge"}
ALL_PAGES = sorted(PROGRAM_PAGES) + sorted(CONF_PAGES)
# Where a program's own usage ends and its table of settings begins, in --help.
SETTINGS_HEADINGS = re.compile(r"^(Settings \(|configuration keys \()", re.M)
# An option as a user types it: -c, --config, --dump-problem, --n_accel (not the hyphen of a
# word such as swing-up, nor a minus sign of a number).
OPTION = re.compile(r"(?<![\w-])(--[A-Za-z][\w-]*|-[A-Za-z](?![\w-]))")
MPC_COMMANDS = ("model", "gain", "reference", "bench")


def man_dir():
    return os.path.join(tl.build_dir(), "man")


def render(page, width=80):
    """`man --warnings` of the page, plain text: (stdout, stderr)."""
    env = dict(os.environ, MANWIDTH=str(width), LC_ALL="C.UTF-8")
    env.pop("MAN_KEEP_FORMATTING", None)
    r = subprocess.run(["man", "--warnings", "-l", os.path.join(man_dir(), page)],
                       capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0, (page, r.stderr)
    return r.stdout, r.stderr


def section(text, name):
    """The lines of one top-level section (NAME, OPTIONS, ...) of a rendered page."""
    m = re.search(r"^%s\n(.*?)(?=^\S|\Z)" % re.escape(name), text, re.M | re.S)
    assert m, f"no {name} section"
    return m.group(1)


def help_text(program):
    exe = tl.binary(program)
    runs = [[exe, "--help"]]
    if program == "pendulum-mpc":
        runs += [[exe, c, "--help"] for c in MPC_COMMANDS]
    out = []
    for cmd in runs:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
        assert r.returncode == 0, (cmd, r.stderr)
        out.append(SETTINGS_HEADINGS.split(r.stdout)[0])
    return "\n".join(out)


def options(text):
    return {o.lower() for o in OPTION.findall(text)}


@pytest.mark.parametrize("page", ALL_PAGES)
def test_page_renders_without_a_warning(page):
    for width in (80, 120):
        out, err = render(page, width)
        assert err == "", f"{page} at {width} columns:\n{err}"
        assert len(out.splitlines()) > 20, out
    # As installed: gzip'd beside it, the same page.
    with open(os.path.join(man_dir(), page), "rb") as f:
        src = f.read()
    with open(os.path.join(man_dir(), page + ".gz"), "rb") as f:
        assert gzip.decompress(f.read()) == src, page
    name, sec = page.rsplit(".", 1)
    th = re.search(rb'^\.TH (\S+) "?(\d)"? ', src, re.M)
    assert th and th.group(1).decode().replace("\\-", "-") == name.upper() and th.group(2) == sec.encode(), th
    # A NAME line that whatis and lintian read: "name \- what it is".
    assert re.search(rb"^\.SH NAME\n%s \\- \S" % re.escape(name.replace("-", "\\-").encode()), src,
                     re.M), src[:600]


@pytest.mark.parametrize("page", sorted(PROGRAM_PAGES))
def test_options_are_those_of_help(page):
    program = PROGRAM_PAGES[page]
    in_help = options(help_text(program))
    assert "--help" in in_help, in_help
    opts = section(render(page, 200)[0], "OPTIONS")
    missing = in_help - options(opts)
    assert not missing, f"{page}: options of {program} --help not in OPTIONS: {sorted(missing)}"
    # Each entry's heading (the indented line that starts with an option): only options the
    # program's --help knows.
    headings = [l for l in opts.splitlines() if re.match(r"^ {7}-", l)]
    assert headings, opts
    unknown = options("\n".join(headings)) - in_help
    assert not unknown, f"{page}: options not in {program} --help: {sorted(unknown)}"


def check_config(program):
    """Section -> key -> value, as the program writes its effective configuration."""
    r = subprocess.run([tl.binary(program), "--check-config"], capture_output=True, text=True,
                       timeout=30, cwd="/", env={k: v for k, v in os.environ.items()
                                                if k != "LCM_DEFAULT_URL"})
    assert r.returncode == 0, r.stderr
    keys, sec = {}, None
    for line in r.stdout.splitlines():
        m = re.match(r"^\[(.+)\]$", line)
        if m:
            sec = m.group(1)
            continue
        m = re.match(r"^(\S+) = (.*?)    ; ", line)
        if m:
            keys.setdefault(sec, {})[m.group(1)] = m.group(2)
    return keys


def page_settings(page):
    """Section -> key -> default, as the page's SETTINGS show them."""
    text = section(render(page, 250)[0], "SETTINGS")
    keys, sec = {}, None
    for line in text.splitlines():
        m = re.match(r"^ {3}\[(.+)\]$", line)
        if m:
            sec = m.group(1)
            continue
        m = re.match(r"^ {7}(\S+) = (.*)$", line)
        if m:
            assert sec, line
            keys.setdefault(sec, {})[m.group(1)] = m.group(2)
    return keys


@pytest.mark.parametrize("page", sorted(CONF_PAGES))
def test_settings_are_every_key_with_its_default(page):
    want = check_config(CONF_PAGES[page])
    got = page_settings(page)
    assert sum(len(v) for v in want.values()) > 20, want
    assert sorted(got) == sorted(want), (sorted(got), sorted(want))
    for sec, keys in want.items():
        assert sorted(got[sec]) == sorted(keys), (sec, sorted(got[sec]), sorted(keys))
        for key, value in keys.items():
            # The page adds the unit after the value, and says "(empty)" for an empty one.
            shown = got[sec][key]
            if value == "":
                assert shown == "(empty)", (sec, key, shown)
            else:
                assert shown == value or shown.startswith(value + " "), (sec, key, value, shown)
