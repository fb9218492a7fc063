"""The files a CAN engineer reads the link with, against the C codec that writes the link.

Every frame kind built by common/src/canopen.c (through build/tests/pendulum-canopen-frames)
decodes through daemon/can/pendulum.dbc with cantools to the values it was built from, also
from a candump log on cantools' command line; the EDS loads into python canopen, its PDO
mapping is the one the bridge writes, and canopen packs the PDOs to the C codec's bytes.
"""
import json
import os
import subprocess
import sys

import canopen
import cantools
import pytest

from pendulum_testlib import binary, source_dir

DBC = os.path.join(source_dir(), "daemon", "can", "pendulum.dbc")
EDS = os.path.join(source_dir(), "daemon", "can", "pendulum-drive.eds")
NODE = 1


@pytest.fixture(scope="module")
def c_frames():
    out = subprocess.run([binary("pendulum-canopen-frames")], check=True, capture_output=True,
                         text=True).stdout
    rows = [json.loads(line) for line in out.splitlines()]
    frames = {r["frame"]: r for r in rows if "frame" in r}
    maps = next(r for r in rows if "rpdo1_map" in r)
    maps["objects"] = [r for r in rows if "object" in r]
    return frames, maps


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(DBC)


def test_dbc_describes_every_frame_the_codec_builds(c_frames, db):
    frames, _ = c_frames
    assert {m.name for m in db.messages} == set(frames)
    for name, f in frames.items():
        msg = db.get_message_by_frame_id(f["id"])
        assert msg.name == name
        data = bytes.fromhex(f["data"])
        assert len(data) == msg.length, name
        decoded = db.decode_message(f["id"], data, decode_choices=False)
        assert decoded == f["fields"], name
        # And back: cantools' encoding of the values is the C codec's frame.
        assert msg.encode(f["fields"]) == data, name


def test_candump_log_decodes_on_the_command_line(c_frames):
    frames, _ = c_frames
    rpdo = frames["RPDO1"]
    data = bytes.fromhex(rpdo["data"])
    line = "  vcan0  %03X   [%d]  %s\n" % (rpdo["id"], len(data),
                                            " ".join("%02X" % b for b in data))
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", DBC],
                         input=line, capture_output=True, text=True, check=True).stdout
    assert "RPDO1(" in out
    assert "TargetTorque: -412 permille" in out
    assert "SampleSeq: %d" % rpdo["fields"]["SampleSeq"] in out


@pytest.fixture(scope="module")
def od():
    return canopen.import_od(EDS, NODE)


def test_eds_loads_with_the_cia402_objects(od):
    for index in (0x6040, 0x6041, 0x6060, 0x6061, 0x6071, 0x6077, 0x603F, 0x2001, 0x2002):
        assert index in od, hex(index)
    assert od[0x1400][1].default == 0x200 + NODE
    assert od[0x1800][1].default == 0x180 + NODE
    assert od[0x1400][2].default == 1 and od[0x1800][2].default == 1  # synchronous
    assert od[0x6502].default & (1 << 9)  # cyclic synchronous torque supported


def test_eds_mapping_is_the_bridges(od, c_frames):
    _, maps = c_frames
    rpdo = [od[0x1600][i].default for i in range(1, od[0x1600][0].default + 1)]
    tpdo = [od[0x1A00][i].default for i in range(1, od[0x1A00][0].default + 1)]
    assert rpdo == maps["rpdo1_map"]
    assert tpdo == maps["tpdo1_map"]


def test_canopen_packs_the_pdos_as_the_c_codec(od, c_frames):
    frames, _ = c_frames
    node = canopen.RemoteNode(NODE, od)
    node.associate_network(canopen.Network())  # not connected: only to hold the subscriptions
    node.rpdo.read(from_od=True)
    node.tpdo.read(from_od=True)
    r = frames["RPDO1"]["fields"]
    rpdo = node.rpdo[1]
    assert rpdo.cob_id == frames["RPDO1"]["id"]
    rpdo["Controlword"].raw = r["Controlword"]
    rpdo["Target torque"].raw = r["TargetTorque"]
    rpdo["Sample sequence"].raw = r["SampleSeq"]
    assert bytes(rpdo.data) == bytes.fromhex(frames["RPDO1"]["data"])
    # The other way: canopen unpacks the C codec's TPDO to the values it was built from.
    t = frames["TPDO1"]["fields"]
    tpdo = node.tpdo[1]
    assert tpdo.cob_id == frames["TPDO1"]["id"]
    tpdo.on_message(tpdo.cob_id, bytes.fromhex(frames["TPDO1"]["data"]), 0.0)
    assert tpdo["Statusword"].raw == t["Statusword"]
    assert tpdo["Torque actual value"].raw == t["TorqueActual"]
    assert tpdo["Error code"].raw == t["ErrorCode"]
    assert tpdo["Modes of operation display"].raw == t["ModeDisplay"]
    assert tpdo["Sample sequence echo"].raw == t["SampleSeqEcho"]


def eds_rows(od):
    """Every (index, sub) of the EDS with its size in bytes and whether it may be written."""
    rows = {}
    for index in od:
        obj = od[index]
        subs = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
        for v in subs:
            size = len(v.encode_raw(0 if v.data_type not in canopen.objectdictionary.datatypes.SIGNED_TYPES
                                    else -1))
            rows[(v.index, v.subindex)] = (size, "w" in v.access_type)
    return rows


def test_eds_and_the_emulator_have_the_same_objects(od, c_frames):
    """Row by row, both ways: every object and sub-index of the EDS is in the emulator's
    dictionary (plant_sim/drive_can.c) with the same size and access, and nothing else is.
    tests/can/test_can_guest.py uploads each of them from the running emulator over SDO."""
    _, maps = c_frames
    emulator = {(r["object"], r["sub"]): (r["size"], r["writable"]) for r in maps["objects"]}
    eds = eds_rows(od)
    assert set(eds) - set(emulator) == set(), "in the EDS, not in the emulator"
    assert set(emulator) - set(eds) == set(), "in the emulator, not in the EDS"
    differ = {"%04X:%d" % k: (eds[k], emulator[k]) for k in eds if eds[k] != emulator[k]}
    assert not differ, differ
