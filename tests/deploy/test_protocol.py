"""The CAN protocol: the DBC database, identifiers, scaling, saturation, garbage, frame lengths."""

from __future__ import annotations

import can
import cantools
import numpy as np
import pytest

from msk.deploy import protocol as pr
from msk.deploy.dbc import robot_dbc
from msk.ecu import low_level as ll
from msk.ecu.dsc_ecu import G_LOCAL, S_FFW, S_LB, S_RATE, S_SEQ


@pytest.fixture(scope="module")
def proto():
    return pr.Protocol()


def test_database_is_classic_can(proto):
    assert proto.messages, "the DBC has messages"
    ids = set()
    for m in proto.db.messages:
        assert m.length <= 8 and not m.is_extended_frame
        assert m.frame_id & 0x7F == 0, f"{m.name} is listed at address 0"
        ids.add(m.frame_id >> 7)
        for s in m.signals:
            assert s.start + s.length <= 8 * m.length
    assert len(ids) == len(proto.db.messages), "one function code per message"
    assert max(m.frame_id for m in proto.db.messages) | 0x7F <= 0x7FF


def test_priorities_heartbeat_first_then_commands(proto):
    fid = {m.name: m.frame_id for m in proto.db.messages}
    assert fid["HeartBeat"] < fid["MuscleCommand"] < fid["MuscleOn"] < fid["MuscleInit"] < fid["MuscleSensor"]


def test_addresses(anthrob):
    addr = pr.robot_addresses(anthrob)
    assert len(set(addr)) == len(addr) == len(anthrob.muscles)
    mu = anthrob.muscles[1]
    assert addr[1] == 2 * mu.ecu_node + mu.ecu_channel and all(0 < a < 128 for a in addr)


def test_sensor_roundtrip_resolution_and_invalid_force(proto):
    values = {"Theta": -3.21, "ThetaDot": 12.3456, "Force": 42.123, "Seq": 7, "State": 3, "Saturated": 1}
    d = proto.decode(proto.encode("MuscleSensor", 9, values))
    assert d.name == "MuscleSensor" and d.address == 9
    assert abs(d.values["Theta"] - values["Theta"]) <= 2 ** -15
    assert abs(d.values["ThetaDot"] - values["ThetaDot"]) <= 0.005
    assert abs(d.values["Force"] - values["Force"]) <= 0.01
    d = proto.decode(proto.encode("MuscleSensor", 9, {**values, "Force": pr.FORCE_INVALID}))
    assert d.values["Force"] >= pr.FORCE_INVALID - 1e-9


def test_out_of_range_values_saturate_and_are_counted(proto):
    before = proto.counters.saturated
    d = proto.decode(proto.encode("MuscleSensor", 4, {"Theta": 1e6, "ThetaDot": -1e6, "Force": 1.0, "Seq": 0,
                                                      "State": 2, "Saturated": 0}))
    assert d.values["Theta"] == pytest.approx(256 - 2 ** -15) and d.values["ThetaDot"] == pytest.approx(-163.84)
    assert proto.counters.saturated == before + 2


@pytest.mark.parametrize("mode, local", [(ll.MODE_FORCE_SS, 0), (ll.MODE_FORCE_PD, 0), (ll.MODE_POSITION, 0),
                                         (ll.MODE_VOLTAGE, 0), (ll.MODE_DSC, 1), (ll.MODE_DSC, 0)])
def test_command_roundtrip_per_control_type(proto, mode, local):
    gains = np.zeros(ll.G)
    gains[G_LOCAL] = local
    ctype = pr.control_type(mode, gains)
    assert pr.control_type_mode(ctype) == mode
    sp = np.zeros(ll.S)
    sp[ll.S_REF] = 23.456
    sp[S_LB], sp[S_FFW], sp[S_RATE] = 0.0123, -101.5, 250.3
    d = proto.decode(proto.command_frame(11, ctype, sp, seq=21))
    out = np.zeros(ll.S)
    assert pr.Protocol.command_setpoint(d.values, out) == ctype
    assert out[ll.S_REF] == pytest.approx(sp[ll.S_REF], abs=0.01) and out[S_SEQ] == 21 % 16
    if mode == ll.MODE_DSC:
        assert out[S_RATE] == pytest.approx(sp[S_RATE], abs=0.1)
        col = S_LB if local else S_FFW
        assert out[col] == pytest.approx(sp[col], abs=2e-2 if col == S_FFW else 1e-5)


def test_init_sequence_carries_mode_and_gains(proto):
    gains = np.linspace(-5.0, 5.0, ll.G)
    frames = proto.init_frames(10, ll.MODE_DSC, gains)
    assert len(frames) == pr.INIT_COUNT
    decoded = [proto.decode(f).values for f in frames]
    assert [v["Part"] for v in decoded] == [pr.PART_FIRST] + [pr.PART_MIDDLE] * (ll.G - 1) + [pr.PART_LAST]
    assert [v["Index"] for v in decoded] == list(range(pr.INIT_COUNT))
    assert decoded[0]["Value"] == ll.MODE_DSC
    np.testing.assert_allclose([v["Value"] for v in decoded[1:]], gains, rtol=1e-7)  # float32


@pytest.mark.parametrize("frame, kind", [
    (can.Message(arbitration_id=0x7F0, data=b"\x00" * 8, is_extended_id=False), "unknown_id"),
    (can.Message(arbitration_id=0x285, data=b"\x00" * 3, is_extended_id=False), "wrong_length"),
    (can.Message(arbitration_id=0x80 | 5, data=b"\x00" * 8, is_extended_id=False), "wrong_length"),
    (can.Message(arbitration_id=0x285, data=b"\x00" * 8, is_extended_id=True), "unknown_id"),
    (can.Message(arbitration_id=0x285, is_remote_frame=True, dlc=8, is_extended_id=False), "unknown_id"),
])
def test_garbage_is_counted_and_ignored(frame, kind):
    proto = pr.Protocol()
    assert proto.decode(frame) is None
    assert getattr(proto.counters, kind) == 1 and proto.counters.garbage == 1


def test_frame_bits_worst_case():
    # 11-bit identifier: 34 header + 8n data bits stuffed, 13 unstuffed; 8 bytes -> 135 bits (the textbook
    # worst case), 0 bytes -> 55 bits
    assert pr.frame_bits(8) == 135 and pr.frame_bits(0) == 55
    assert pr.frame_bits(8, extended=True) == 160
    assert all(pr.frame_bits(n + 1) > pr.frame_bits(n) for n in range(8))


def test_robot_dbc_has_one_message_per_muscle_and_joint(anthrob):
    db = cantools.database.load_string(robot_dbc(anthrob), database_format="dbc")
    names = {m.name for m in db.messages}
    assert "MuscleSensor_biceps" in names and "JointQuat_shoulder" in names and "JointAngle_elbow" in names
    biceps = anthrob.muscle_names.index("biceps")
    sensor = db.get_message_by_name("MuscleSensor_biceps")
    assert sensor.frame_id == pr.Protocol().frame_id("MuscleSensor", pr.robot_addresses(anthrob)[biceps])
    generic = cantools.database.load_string(robot_dbc(None), database_format="dbc")
    assert len(generic.messages) == len(pr.Protocol().db.messages)
