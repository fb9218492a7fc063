"""The Debian package as a user gets it: `cpack -G DEB` on the build, unpacked into a scratch
root with `dpkg -x`, its programs run from there, its control data and lintian's verdict read."""
import glob
import gzip
import os
import re
import shutil
import subprocess
import sys
import zipfile

import pytest
import pendulum_testlib as tl

PROGRAMS = ["pendulumd", "pendulum-sim", "pendulum-mpc", "pendulum-cpu-latency"]
CONFFILES = ["/etc/pendulum/pendulumd.ini", "/etc/pendulum/pendulum-sim.ini",
             "/etc/pendulum/pendulum-web.ini", "/etc/pendulum/pendulum-canbridge.ini"]
UNITS = ["lib/systemd/system/pendulumd.service", "lib/systemd/system/pendulum-cpu-latency.service",
         "lib/systemd/system/pendulum-web.service",
         "lib/systemd/network/pendulum-lcm-lo.network",
         "lib/systemd/network/pendulum-vcan.netdev", "lib/systemd/network/pendulum-vcan.network"]
# Warnings and errors lintian may give this package, each with its reason; any other fails.
ACCEPTED_TAGS = {}


def programs():
    names = list(PROGRAMS)
    if os.path.exists(os.path.join(tl.build_dir(), "bin", "pendulum-canbridge")):
        names.append("pendulum-canbridge")
    return names


@pytest.fixture(scope="module")
def deb(tmp_path_factory):
    out = tmp_path_factory.mktemp("cpack")
    r = subprocess.run(["cpack", "-G", "DEB", "--config",
                        os.path.join(tl.build_dir(), "CPackConfig.cmake"), "-B", str(out)],
                       capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    debs = glob.glob(str(out / "*.deb"))
    assert len(debs) == 1, (debs, r.stdout)
    return debs[0]


@pytest.fixture(scope="module")
def root(deb, tmp_path_factory):
    root = tmp_path_factory.mktemp("root")
    subprocess.run(["dpkg", "-x", deb, str(root)], check=True, timeout=60)
    return root


def control_field(deb, field):
    return subprocess.run(["dpkg-deb", "-f", deb, field], capture_output=True, text=True,
                          check=True).stdout.strip()


def test_programs_run_from_the_scratch_root(root):
    # Nothing but the scratch root's copy: an rpath or a file left in the build would show here.
    for name in programs():
        exe = root / "usr" / "bin" / name
        assert exe.is_file() and os.access(exe, os.X_OK), name
        r = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=30,
                           cwd="/")
        assert r.returncode == 0 and "usage" in r.stdout.lower(), (name, r.stdout, r.stderr)
        ldd = subprocess.run(["ldd", str(exe)], capture_output=True, text=True).stdout
        assert ".venv" not in ldd and tl.build_dir() not in ldd, ldd


def test_conffiles_are_the_ini_files(deb, root, tmp_path):
    subprocess.run(["dpkg-deb", "-e", deb, str(tmp_path / "DEBIAN")], check=True)
    listed = (tmp_path / "DEBIAN" / "conffiles").read_text().split()
    assert sorted(listed) == sorted(CONFFILES), listed
    for f in CONFFILES:
        assert (root / f.lstrip("/")).is_file(), f
    # The installed INI files are the examples of the tree, which the programs accept as they are.
    cfg = root / "etc/pendulum/pendulumd.ini"
    r = subprocess.run([str(root / "usr/bin/pendulumd"), "--config", str(cfg), "--check-config"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr


def test_units_and_network_files(root):
    for f in UNITS:
        assert (root / f).is_file(), f
    unit = (root / "lib/systemd/system/pendulumd.service").read_text()
    # The unit starts the program the package installs, with the configuration it installs.
    m = re.search(r"^ExecStart=(\S+) --config (\S+)", unit, re.M)
    assert m and m.group(1) == "/usr/bin/pendulumd" and m.group(2) == CONFFILES[0], m
    helper = (root / "lib/systemd/system/pendulum-cpu-latency.service").read_text()
    assert re.findall(r"^ExecStart=(\S+)", helper, re.M) == ["/usr/bin/pendulum-cpu-latency"], helper
    # The two-host drop-in replaces ExecStart: with the packaged program too, not the source's
    # /usr/local/bin.
    dropin = (root / "usr/share/doc/pendulum/examples/two-hosts.conf.example").read_text()
    starts = re.findall(r"^ExecStart=(\S+)", dropin, re.M)
    assert starts == ["/usr/bin/pendulumd"], starts
    assert "/usr/local/" not in dropin
    # The bridge's, with the same key for the daemon's signed commands.
    bdrop = (root / "usr/share/doc/pendulum/examples/canbridge-two-hosts.conf.example").read_text()
    assert re.findall(r"^ExecStart=(\S+)", bdrop, re.M) == ["/usr/bin/pendulum-canbridge"], bdrop
    assert "auth.key_file=pendulum-hmac" in bdrop and "LoadCredential=pendulum-hmac:" in bdrop
    assert (root / "usr/share/doc/pendulum/examples/pendulum-lcm-two-hosts.network.example").is_file()


def test_web_from_the_scratch_root(root):
    """pendulum-web as packaged: the launcher, the server's code, its page with uPlot, the
    schemas; started from the scratch root's copies alone (the project's Python for the PyPI
    modules), it takes the packaged INI files."""
    launcher = (root / "usr/bin/pendulum-web").read_text()
    assert "/usr/share/pendulum/web:/usr/share/pendulum/python" in launcher, launcher
    web = root / "usr/share/pendulum/web"
    for f in ("pendulum_web/main.py", "pendulum_web/server.py", "static/index.html",
              "static/app.js", "static/vendor/uPlot.iife.min.js", "requirements.txt",
              "pendulum_ini.py", "q8_decode.py", "lcm_json.py"):
        assert (web / f).is_file(), f
    assert len(list((root / "usr/share/pendulum/jsonschema").glob("pendulum.*.json"))) >= 7
    unit = (root / "lib/systemd/system/pendulum-web.service").read_text()
    assert re.findall(r"^ExecStart=(\S+)", unit, re.M) == ["/usr/bin/pendulum-web"], unit
    env = {"PATH": os.environ["PATH"], "PYTHONPATH": f"{web}:{root}/usr/share/pendulum/python"}
    r = subprocess.run([sys.executable, "-m", "pendulum_web", "--config",
                        str(root / "etc/pendulum/pendulum-web.ini"), "--set",
                        f"web.daemon_config={root}/etc/pendulum/pendulumd.ini", "--check-config"],
                       capture_output=True, text=True, timeout=60, cwd="/", env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([sys.executable, "-m", "pendulum_web", "--help"], capture_output=True,
                       text=True, timeout=60, cwd="/", env=env)
    assert r.returncode == 0 and "usage: pendulum-web" in r.stdout, r.stderr


# Every program's page in its section, and one for each INI file (their settings made from the
# programs' tables at build time: tests/man/test_man_pages.py checks the pages themselves).
MAN_PAGES = {"1": ["pendulum-sim", "pendulum-mpc", "pendulum-web"],
             "5": ["pendulumd.conf", "pendulum-sim.conf", "pendulum-canbridge.conf"],
             "8": ["pendulumd", "pendulum-canbridge", "pendulum-cpu-latency"]}


def test_man_pages(root):
    found = {}
    for sec, names in MAN_PAGES.items():
        for name in names:
            page = root / "usr/share/man" / ("man" + sec) / (name + "." + sec + ".gz")
            assert page.is_file(), page
            text = gzip.decompress(page.read_bytes()).decode()
            th = re.search(r'^\.TH (\S+) "?(\d)"? ', text, re.M)
            assert th and th.group(1).replace("\\-", "-") == name.upper() and th.group(2) == sec, \
                text[:300]
            # As lintian and a user's man read it: no warning of groff's.
            r = subprocess.run(["man", "--warnings", "-l", str(page)], capture_output=True,
                               text=True, timeout=60, env=dict(os.environ, MANWIDTH="80"))
            assert r.returncode == 0 and r.stderr == "" and r.stdout, (page, r.stderr)
            found[name] = sec
    # Nothing else, and a page for every program.
    installed = {p.name for p in (root / "usr/share/man").glob("man*/*")}
    assert installed == {f"{n}.{s}.gz" for n, s in found.items()}, installed
    for name in programs() + ["pendulum-web"]:
        assert name in found, name
    # The pages point at the documentation, which is installed beside the README.
    for doc in ("README.md", "docs/daemon.md", "docs/can-link.md", "docs/summary.md"):
        assert (root / "usr/share/doc/pendulum" / doc).is_file(), doc


def test_lcm_types(root):
    jar = root / "usr/share/java/pendulum-lcmtypes.jar"
    if shutil.which("javac"):
        assert jar.is_symlink() and jar.is_file(), jar
        names = zipfile.ZipFile(jar).namelist()
        for t in ("q8_sample_t", "force_cmd_t", "ctrl_status_t", "plant_truth_t"):
            assert f"pendulum/{t}.class" in names, names
    py = root / "usr/share/pendulum/python/pendulum"
    for t in ("q8_sample_t", "force_cmd_t", "ctrl_status_t", "plant_truth_t", "drive_status_t"):
        assert (py / (t + ".py")).is_file(), t
    # The installed module decodes what the build's encodes.
    code = ("import sys; sys.path.insert(0, %r); import pendulum; "
            "m = pendulum.q8_sample_t(); m.seq = 7; "
            "print(pendulum.q8_sample_t.decode(m.encode()).seq, pendulum.__file__)" % str(py.parent))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                       env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert r.returncode == 0 and r.stdout.startswith("7 " + str(py)), r.stdout + r.stderr


def needed_packages(exe):
    """The Debian packages that hold the shared libraries `exe` needs (its ELF NEEDED entries)."""
    dump = subprocess.run(["objdump", "-p", str(exe)], capture_output=True, text=True,
                          check=True).stdout
    needed = re.findall(r"^\s*NEEDED\s+(\S+)", dump, re.M)
    # The file the loader takes for each (another architecture's copy may have the same name).
    ldd = dict(re.findall(r"^\s*(\S+) => (/\S+)", subprocess.run(
        ["ldd", str(exe)], capture_output=True, text=True, check=True).stdout, re.M))
    pkgs = set()
    for lib in needed:
        path = ldd[lib]
        for candidate in (path, os.path.realpath(path), "/usr" + path):
            r = subprocess.run(["dpkg", "-S", candidate], capture_output=True, text=True)
            if r.returncode == 0:
                break
        assert r.returncode == 0, (exe, lib, path, r.stderr)
        pkgs.add(r.stdout.split(":")[0].strip())
    return pkgs


def test_depends_cover_what_the_programs_link(deb, root):
    # Made by dpkg-shlibdeps: every library a program links is in Depends, GLib (the static
    # liblcm's) among them.
    depends = {d.split()[0] for d in control_field(deb, "Depends").split(",")}
    print("Depends:", control_field(deb, "Depends"))
    need = set()
    for name in programs():
        need |= needed_packages(root / "usr" / "bin" / name)
    assert "libglib2.0-0" in need, need
    assert need <= depends, (need - depends, depends)


@pytest.mark.skipif(not shutil.which("lintian"), reason="lintian not installed")
def test_lintian(deb):
    r = subprocess.run(["lintian", "--no-tag-display-limit", "--allow-root", deb],
                       capture_output=True, text=True, timeout=240)
    out = r.stdout + r.stderr
    print(out)
    tags = re.findall(r"^([EWIPX]): pendulum[^:]*: (\S+)", out, re.M)
    bad = [(sev, tag) for sev, tag in tags if sev in "EW" and tag not in ACCEPTED_TAGS]
    assert not bad, out
