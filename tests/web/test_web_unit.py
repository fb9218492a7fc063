"""pendulum-web's settings (errors against file and line, exit 78, --check-config reloads to the
same settings), the JSON Schemas made from lcmtypes/*.lcm against the generated types,
tools/lcm2mcap on a log of every type (and junk), the page's model from the card's counts, and
the registry of joinable demos (a dead demo's namespace is removed, a live one's never)."""
import fcntl
import json
import math
import os
import subprocess
import sys

import jsonschema
import lcm
import pytest

import demo_join
import lcm_json
import pendulum_auth
import pendulum_testlib as tl
from pendulum import (ctrl_event_t, ctrl_status_t, drive_status_t, force_cmd_t, operator_cmd_t,
                      plant_truth_t, q8_sample_t)

WEB = os.path.join(tl.source_dir(), "tools", "web")
LCM2MCAP = os.path.join(tl.source_dir(), "tools", "lcm2mcap")
INI = os.path.join(tl.source_dir(), "web", "pendulum-web.ini")
DAEMON_INI = os.path.join(tl.source_dir(), "daemon", "pendulumd.ini")
ALL_TYPES = (ctrl_event_t, ctrl_status_t, drive_status_t, force_cmd_t, operator_cmd_t,
             plant_truth_t, q8_sample_t)


def web(*args):
    return subprocess.run([WEB, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("text,line,reason", [
    ("[web]\nport = 70000\n", 2, "web.port: 70000 is outside [0, 65535]"),
    ("[web]\nrate = 100\n", 2, "web.rate: 100 Hz is outside [1, 60]"),
    ("[web]\n\nlisten = localhost\n", 3, "web.listen: 'localhost' is not an IP address"),
    ("[web]\nnope = 1\n", 2, "web.nope: unknown key"),
    ("[other]\nport = 1\n", 2, "[other]: unknown section"),
    ("[web]\nport 8080\n", 2, "not a 'key = value' line"),
    ("[web]\nlcm_url = http://x\n", 2, "web.lcm_url: 'http://x' is not an LCM URL"),
    ("[web]\nruns = /nonexistent/runs\n", 2, "web.runs: /nonexistent/runs: not a folder"),
    ("[web]\ntoken_file = /nonexistent/token\n", 2, "web.token_file: /nonexistent/token"),
    ("[web]\nqueue = \"64\n", 2, "web.queue: the closing quote is missing"),
])
def test_config_errors_name_file_line_and_key(tmp_path, text, line, reason):
    cfg = tmp_path / "web.ini"
    cfg.write_text(text)
    r = web("--config", str(cfg), "--check-config")
    assert r.returncode == 78, r.stdout + r.stderr
    assert r.stderr.startswith(f"pendulum-web: {cfg}:{line}: "), r.stderr
    assert reason in r.stderr, r.stderr


def test_config_refusals_of_files(tmp_path):
    r = web("--config", str(tmp_path), "--check-config")
    assert r.returncode == 78 and "is a directory" in r.stderr, r.stderr
    token = tmp_path / "token"
    token.write_text("s3cret-s3cret-s3cret\n")
    token.chmod(0o644)
    r = web("--set", f"web.token_file={token}", "--check-config")
    assert r.returncode == 78 and "--set: web.token_file:" in r.stderr and "chmod 600" in r.stderr
    token.chmod(0o600)
    token.write_text("short\n")
    r = web("--set", f"web.token_file={token}", "--check-config")
    assert r.returncode == 78 and "a key is 16 to 4096 bytes" in r.stderr, r.stderr
    # The daemon's file is read for the card's conventions: a bad value there names its line.
    bad = tmp_path / "pendulumd.ini"
    bad.write_text(open(DAEMON_INI).read().replace("counter_bits = 24", "counter_bits = many"))
    r = web("--set", f"web.daemon_config={bad}", "--check-config")
    n = [i for i, l in enumerate(bad.read_text().splitlines(), 1) if "counter_bits" in l][0]
    assert r.returncode == 78 and f"{bad}:{n}: q8.counter_bits: 'many'" in r.stderr, r.stderr
    r = web("--set", "web.port")
    assert r.returncode == 78 and "expected section.key=value" in r.stderr
    r = web("--no-such-option")
    assert r.returncode == 64, r.stderr


def test_check_config_reloads_to_the_same_settings(tmp_path):
    token = tmp_path / "token"
    token.write_text("0123456789abcdef0123\n")
    token.chmod(0o600)
    r = web("--config", INI, "--set", "web.port=9123", "--set", f"web.token_file={token}",
            "--set", "web.allowed_hosts=rig.local, rig", "--check-config")
    assert r.returncode == 0, r.stderr
    again = tmp_path / "again.ini"
    again.write_text(r.stdout)
    r2 = web("--config", str(again), "--check-config")
    assert r2.returncode == 0, r2.stderr
    strip = lambda t: [l.split("    ;")[0] for l in t.splitlines()]  # noqa: E731
    assert strip(r2.stdout) == strip(r.stdout)
    assert "port = 9123" in r.stdout


def test_help_lists_every_setting():
    r = web("--help")
    assert r.returncode == 0
    from pendulum_web import settings
    for k in settings.TABLE.keys:
        assert f"\n  {k.key} " in r.stdout, k.name
    for opt in ("--config", "--set", "--demo", "--netns", "--ready-file", "--check-config"):
        assert opt in r.stdout


def test_schemas_match_the_generated_types():
    schemas = lcm_json.load_schemas()
    for cls in ALL_TYPES:
        s = schemas[lcm_json.full_name(cls)]
        jsonschema.Draft202012Validator.check_schema(s)
        # The schema's fields are the generated type's, in its order.
        assert list(s["properties"]) == list(cls.__slots__), cls
        assert s["required"] == list(cls.__slots__)
        m = cls()
        for name, typ, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
            if typ == "byte" and dims:
                setattr(m, name, bytes(range(dims[0])))
            elif dims:
                setattr(m, name, [1.5] * dims[0] if typ == "double" else [1] * dims[0])
        d = lcm_json.to_dict(cls.decode(m.encode()))
        jsonschema.validate(d, s)
    # Constants are kept: a schema says what a mode number means.
    assert schemas["pendulum.ctrl_status_t"]["x-lcm-constants"]["MODE_BALANCE"] == \
        ctrl_status_t.MODE_BALANCE


def test_lcm2mcap_keeps_every_message(tmp_path):
    from mcap.reader import make_reader
    log_path = str(tmp_path / "t.lcmlog")
    log = lcm.EventLog(log_path, "w", overwrite=True)
    n = 0
    for i in range(50):
        for cls in ALL_TYPES:
            m = cls()
            if hasattr(m, "mac"):
                m.mac = bytes(32)
            m.utime = 1_700_000_000_000_000 + i * 1000
            log.write_event(m.utime, cls.__name__.upper(), m.encode())
            n += 1
    # A channel of a foreign type and a truncated message: kept, raw.
    log.write_event(1, "FOREIGN", b"\x01\x02\x03\x04\x05\x06\x07\x08junk")
    bad = q8_sample_t()
    bad.mac = bytes(32)
    log.write_event(2, "PENDULUM_Q8", bad.encode()[:20])
    log.close()
    out = tmp_path / "t.mcap"
    r = subprocess.run([LCM2MCAP, log_path, "-o", str(out)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert f"{n + 2} messages" in r.stdout and "2 kept raw" in r.stdout, r.stdout + r.stderr
    counts, raw = {}, 0
    with open(out, "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema is None:
                raw += 1
                assert channel.message_encoding == "lcm"
            else:
                jsonschema.validate(json.loads(msg.data), json.loads(schema.data))
                assert msg.publish_time == json.loads(msg.data)["utime"] * 1000
    assert raw == 2 and sum(counts.values()) == n + 2
    assert counts["FOREIGN"] == 1 and counts["PENDULUM_Q8"] == 1
    # A log that is not one: refused, no MCAP file left.
    junk = tmp_path / "junk.lcmlog"
    junk.write_bytes(b"not a log" * 10)
    r = subprocess.run([LCM2MCAP, str(junk)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and not (tmp_path / "junk.mcap").exists(), r.stderr


def test_model_decodes_the_card_with_the_daemons_conventions():
    import q8_decode
    from pendulum_web import model as M
    cfg = q8_decode.Q8Config.from_ini(DAEMON_INI)
    m = M.Model(cfg, history=10)
    s = q8_sample_t()
    s.mac = bytes(32)
    s.source_id = 7
    # A quarter turn from hanging, and 1000 counts to the left (24-bit wrap).
    s.utime, s.enc_cart, s.enc_pend = 1_700_000_000_000_000, (1 << cfg.counter_bits) - 1000, \
        cfg.pend_counts_per_rev // 4
    m.add("PENDULUM_Q8", s.encode())
    lat = m.latest
    assert lat["q1"] == pytest.approx(-1000 * cfg.cart_m_per_count)
    assert lat["q2"] == pytest.approx(math.remainder(math.pi + math.pi / 2, 2 * math.pi))
    m.add("PENDULUM_Q8", b"garbage")
    m.add("PENDULUM_TRUTH", plant_truth_t().encode())
    assert m.malformed["PENDULUM_Q8"] == 1 and m.counts["PENDULUM_TRUTH"] == 1
    # The truth is counted, never drawn.
    assert set(m.take()["series"]) == {"q8"}


@pytest.mark.skipif(not tl.can_make_netns(), reason="missing: netns (root and ip)")
def test_registry_removes_dead_demos_only(tmp_path):
    reg = str(tmp_path / "reg")
    os.makedirs(reg)
    names = [f"unit{os.getpid()}-dead", f"unit{os.getpid()}-live", f"unit{os.getpid()}-bare"]
    try:
        for n in names:
            subprocess.run(["ip", "netns", "add", demo_join.PREFIX + n], check=True)
        # dead: a registration whose lock nobody holds (its demo was SIGKILLed)
        open(os.path.join(reg, names[0] + ".lock"), "w").close()
        json.dump({"run": names[0]}, open(os.path.join(reg, names[0] + ".json"), "w"))
        # live: its lock held (here, by a child that sleeps)
        holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; "
                                   "f = open(sys.argv[1], 'w'); fcntl.flock(f, fcntl.LOCK_EX); "
                                   "print('locked', flush=True); time.sleep(60)",
                                   os.path.join(reg, names[1] + ".lock")],
                                  stdout=subprocess.PIPE, text=True)
        assert holder.stdout.readline().strip() == "locked"
        info = {"run": names[1], "netns": demo_join.PREFIX + names[1], "started": 1,
                "netns_path": demo_join.netns_path(demo_join.PREFIX + names[1])}
        json.dump(info, open(os.path.join(reg, names[1] + ".json"), "w"))
        # bare: a namespace without a registration, with nothing in it
        removed = demo_join.reap_stale(reg)
        assert names[0] in removed and names[2] in removed and names[1] not in removed
        listed = os.listdir(demo_join.NETNS_DIR)
        assert demo_join.PREFIX + names[1] in listed
        assert demo_join.PREFIX + names[0] not in listed
        assert [i["run"] for i in demo_join.running(reg)] == [names[1]]
        assert demo_join.find(None, reg)["run"] == names[1]
        with pytest.raises(demo_join.JoinError):
            demo_join.find("nope", reg)
        holder.kill()
        holder.wait()
        assert names[1] in demo_join.reap_stale(reg)
        assert demo_join.running(reg) == []
    finally:
        for n in names:
            subprocess.run(["ip", "netns", "delete", demo_join.PREFIX + n],
                           stderr=subprocess.DEVNULL)


def test_split_demo_option():
    cmds = ["stop", "events"]
    assert demo_join.split_demo_option(["--demo", "stop"], cmds) == (["stop"], "")
    assert demo_join.split_demo_option(["--demo", "r1", "stop"], cmds) == (["stop"], "r1")
    assert demo_join.split_demo_option(["--demo=r2", "--wait", "1"], cmds) == (["--wait", "1"], "r2")
    assert demo_join.split_demo_option(["stop"], cmds) == (["stop"], None)


def test_operator_command_is_signed_with_the_key(tmp_path):
    from pendulum_web.bus import Bus
    key = tmp_path / "key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    k = pendulum_auth.load_key(str(key))
    got = []
    b = Bus("memq://", None, [lambda ch, data, t: got.append((ch, data))], key=k)
    b.send_command(operator_cmd_t.CMD_STOP)
    b.lc.handle_timeout(100)
    b.close()
    ch, data = got[0]
    assert ch == "PENDULUM_OPERATOR" and pendulum_auth.verify(data, k)
    assert operator_cmd_t.decode(data).command == operator_cmd_t.CMD_STOP
