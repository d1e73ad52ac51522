"""The emulated ECUs, frame by frame over python-can's virtual bus: replies, the law loaded by MuscleInit,
commands, fail-silence, garbage."""

from __future__ import annotations

import itertools

import can
import numpy as np
import pytest

from msk.control.gains import default_ecu_gains
from msk.deploy import protocol as pr
from msk.deploy.emulator import EmulatedEcus
from msk.ecu import low_level as ll
from msk.ecu.state import EcuState

_channels = itertools.count()


@pytest.fixture
def rig(sphere5):
    """(emulator, host bus handle, protocol) on a fresh virtual channel; both handles closed afterwards."""
    ch = f"test-emulator-{next(_channels)}"
    host = can.Bus(interface="virtual", channel=ch)
    em = EmulatedEcus(sphere5, can.Bus(interface="virtual", channel=ch))
    em.place(None, 2.0)
    yield em, host, pr.Protocol()
    em.close()
    host.shutdown()


def _replies(host, proto):
    out = []
    while (f := host.recv(timeout=0.0)) is not None:
        out.append(proto.decode(f))
    return out


def _bring_up(em, host, proto, i=0, mode=ll.MODE_FORCE_SS, gains=None):
    a = em.addresses[i]
    gains = default_ecu_gains(em.robot)[i] if gains is None else gains
    host.send(proto.encode("HeartBeat", 0, {"Counter": 0}))
    for f in proto.init_frames(a, mode, gains):
        host.send(f)
    em.poll()
    init = [r for r in _replies(host, proto) if r.name == "MuscleStatus"]
    host.send(proto.encode("MuscleOn", a, {"Confirm": pr.CONFIRM}))
    em.poll()
    return init, _replies(host, proto)


def test_place_sends_the_joint_samples_and_nothing_else(rig):
    em, host, proto = rig
    names = [r.name for r in _replies(host, proto)]
    assert names == ["JointQuat", "JointQuatInfo"]  # sphere5: one ball joint; the ECUs are uninitialised


def test_init_on_command_executes_the_loaded_law(rig):
    em, host, proto = rig
    gains = default_ecu_gains(em.robot)[0]
    init, on = _bring_up(em, host, proto, gains=gains)
    assert len(init) == 1 and init[0].values["Ack"] == pr.ACK_INIT and init[0].values["State"] == 2
    assert init[0].values["InitCount"] == pr.INIT_COUNT
    assert [r.name for r in on] == ["MuscleStatus", "MuscleSensor"] and on[0].values["State"] == 3
    assert em.plant.mode[0] == ll.MODE_FORCE_SS and em.plant.enabled[0] and not em.plant.enabled[1:].any()
    np.testing.assert_allclose(em.plant.gains[0, :ll.G_VLIM], gains[:ll.G_VLIM], rtol=1e-6)  # float32
    sp = np.zeros(ll.S)
    sp[ll.S_REF] = 7.5
    host.send(proto.command_frame(em.addresses[0], pr.control_type(ll.MODE_FORCE_SS, gains), sp, 1))
    em.advance_to(0.005)
    assert em.plant.setpoint[0, ll.S_REF] == pytest.approx(7.5) and em.commands == 1
    names = [r.name for r in _replies(host, proto)]
    assert names.count("MuscleSensor") == 1 and "JointQuat" in names  # one period: one sensor frame


def test_a_command_of_another_type_silences_the_ecu(rig):
    em, host, proto = rig
    _bring_up(em, host, proto)
    host.send(proto.command_frame(em.addresses[0], pr.control_type(ll.MODE_FORCE_PD, np.zeros(ll.G)),
                                  np.zeros(ll.S), 1))
    em.advance_to(0.005)
    assert em.fsm[0].state is EcuState.ERROR and not em.plant.enabled[0]
    assert not any(r.name.startswith("Muscle") for r in _replies(host, proto))  # fail-silent


def test_heartbeat_timeout_motor_off_and_silent(rig):
    em, host, proto = rig
    _bring_up(em, host, proto)
    em.advance_to(0.2)
    assert em.fsm[0].state is EcuState.ON
    em.advance_to(0.21)
    assert em.fsm[0].state is EcuState.ERROR and em.fsm[0].t_error == pytest.approx(0.205)
    _replies(host, proto)
    assert not em.plant.enabled.any()
    em.advance_to(0.25)
    assert all(r.name.startswith("Joint") for r in _replies(host, proto))


def test_garbage_and_other_nodes_frames_are_ignored(rig):
    em, host, proto = rig
    _bring_up(em, host, proto)
    before = em.plant.setpoint.copy()
    host.send(can.Message(arbitration_id=0x7A5, data=b"\x01\x02", is_extended_id=False))       # unknown id
    host.send(can.Message(arbitration_id=0x80 | em.addresses[0], data=b"\x02\x00", is_extended_id=False))
    host.send(proto.encode("MuscleOff", em.addresses[0], {"Confirm": 0x11}))                      # no confirm
    host.send(proto.encode("MuscleOn", 127, {"Confirm": pr.CONFIRM}))                            # no such muscle
    em.poll()
    assert em.counters.unknown_id == 1 and em.counters.wrong_length == 1 and em.counters.undecodable == 1
    assert em.foreign == 1
    assert em.fsm[0].state is EcuState.ON and (em.plant.setpoint == before).all()


def test_dead_node_ignores_the_bus(rig):
    em, host, proto = rig
    em.dead_nodes.add(em.robot.muscles[0].ecu_node)
    init, on = _bring_up(em, host, proto)
    assert init == [] and on == [] and em.fsm[0].state is EcuState.UNINITIALIZED
