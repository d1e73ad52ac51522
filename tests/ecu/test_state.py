"""The ECU state machine of Fig. B.1: every transition, and every message in every state."""

from __future__ import annotations

import pytest

from msk.ecu.state import ERROR_HARDWARE, ERROR_HEARTBEAT, ERROR_PROTOCOL, EcuState, EcuStateMachine

S = EcuState


def in_state(state: EcuState) -> EcuStateMachine:
    """A machine brought into ``state`` by messages only (no poking at its attributes)."""
    f = EcuStateMachine("m")
    f.heartbeat(0.0)
    if state is S.UNINITIALIZED:
        return f
    f.init_msg("first", 0.0, 0, 3)
    if state is S.INITIALIZE:
        return f
    f.init_msg("middle", 0.0, 1, 3)
    f.init_msg("last", 0.0, 2, 3)
    if state is S.OFF:
        return f
    if state is S.ON:
        f.on_msg(0.0)
        return f
    f.hardware_failure(0.0)
    assert f.state is S.ERROR
    return f


def _init(part, index, count=3):
    return lambda f: f.init_msg(part, 0.1, index, count)


MESSAGES = {
    "init-first": _init("first", 0),
    "init-middle": _init("middle", 1),
    "init-last": _init("last", 2),
    "on": lambda f: f.on_msg(0.1),
    "off": lambda f: f.off_msg(0.1),
    "command": lambda f: f.command_msg(0.1),
    "heartbeat": lambda f: f.heartbeat(0.1),
}

# the table of msk/ecu/state.py (and docs/can.md): state after each message in each state
EXPECTED = {
    S.UNINITIALIZED: {"init-first": S.INITIALIZE, "init-middle": S.ERROR, "init-last": S.ERROR, "on": S.ERROR,
                      "off": S.UNINITIALIZED, "command": S.ERROR, "heartbeat": S.UNINITIALIZED},
    S.INITIALIZE: {"init-first": S.INITIALIZE, "init-middle": S.INITIALIZE, "init-last": S.ERROR, "on": S.ERROR,
                   "off": S.ERROR, "command": S.ERROR, "heartbeat": S.INITIALIZE},
    S.OFF: {"init-first": S.INITIALIZE, "init-middle": S.ERROR, "init-last": S.ERROR, "on": S.ON, "off": S.OFF,
            "command": S.OFF, "heartbeat": S.OFF},
    S.ON: {"init-first": S.INITIALIZE, "init-middle": S.ERROR, "init-last": S.ERROR, "on": S.ON, "off": S.OFF,
           "command": S.ON, "heartbeat": S.ON},
    S.ERROR: {"init-first": S.INITIALIZE, "init-middle": S.ERROR, "init-last": S.ERROR, "on": S.ERROR,
              "off": S.ERROR, "command": S.ERROR, "heartbeat": S.ERROR},
}


@pytest.mark.parametrize("state", list(S))
@pytest.mark.parametrize("message", list(MESSAGES))
def test_every_message_in_every_state(state, message):
    f = in_state(state)
    MESSAGES[message](f)
    assert f.state is EXPECTED[state][message]
    # Fig. B.1: the motor is on only in On; an ECU in Error does not reply
    assert f.motor_on == (f.state is S.ON)
    assert f.replies == (f.state is not S.ERROR)
    if f.state is S.ERROR and state is not S.ERROR:
        assert f.error_code == ERROR_PROTOCOL and f.t_error == pytest.approx(0.1)


def test_initialize_sequence_first_middle_last():
    """Uninitialized -> Initialize (first) -> Initialize (first+1 ... last-1) -> Off (last) -> On -> Off."""
    f = EcuStateMachine()
    assert f.state is S.UNINITIALIZED and not f.motor_on
    f.init_msg("first", 0.0, 0, 4)
    assert f.state is S.INITIALIZE
    for i in (1, 2):
        f.init_msg("middle", 0.0, i, 4)
        assert f.state is S.INITIALIZE and f.init_count == i + 1
    f.init_msg("last", 0.0, 3, 4)
    assert f.state is S.OFF and not f.motor_on
    f.on_msg()
    assert f.motor_on
    f.off_msg()
    assert f.state is S.OFF and not f.motor_on


def test_a_one_frame_sequence():
    f = EcuStateMachine()
    f.init_msg("first_last", 0.0, 0, 1)
    assert f.state is S.OFF


@pytest.mark.parametrize("frames, reason", [
    ([("first", 0), ("middle", 2)], "index 2, expected 1"),           # a frame was lost
    ([("first", 0), ("middle", 1), ("last", 3)], "index 3"),           # skipped one before the last
    ([("first", 0), ("last", 1)], "after 2 of 4"),                     # last too early: parameters incomplete
    ([("first", 1)], "first) with index 1"),
])
def test_broken_init_sequences_are_protocol_errors(frames, reason):
    f = EcuStateMachine()
    for part, idx in frames:
        f.init_msg(part, 0.5, idx, 4)
    assert f.state is S.ERROR and f.error_code == ERROR_PROTOCOL and reason in (f.error_reason or "")


def test_command_of_another_control_type_is_a_protocol_error():
    f = in_state(S.ON)
    assert f.command_msg(0.2, type_matches=True)
    assert not f.command_msg(0.3, type_matches=False)
    assert f.state is S.ERROR and not f.motor_on


@pytest.mark.parametrize("state", [S.ON, S.OFF])
def test_heartbeat_timeout_200ms(state):
    f = in_state(state)
    f.heartbeat(1.0)
    f.tick(1.2)                     # exactly 200 ms: still fine
    assert f.state is state
    f.tick(1.2011)
    assert f.state is S.ERROR and f.error_code == ERROR_HEARTBEAT and not f.motor_on
    assert f.t_error == pytest.approx(1.2011)


@pytest.mark.parametrize("state", [S.UNINITIALIZED, S.INITIALIZE])
def test_no_heartbeat_timeout_before_initialisation(state):
    f = in_state(state)
    f.tick(10.0)
    assert f.state is state


def test_heartbeats_keep_it_alive_and_error_is_left_only_by_init_first():
    f = in_state(S.ON)
    for k in range(1, 50):
        f.heartbeat(0.1 * k)
        f.tick(0.1 * k + 0.15)
    assert f.state is S.ON
    f.hardware_failure(6.0, "motor driver fault")
    assert f.state is S.ERROR and f.error_code == ERROR_HARDWARE
    f.on_msg(6.1)
    f.heartbeat(6.1)
    assert f.state is S.ERROR and f.last_heartbeat == pytest.approx(4.9)  # silent: ignores everything ...
    f.init_msg("first", 6.2, 0, 2)
    f.init_msg("last", 6.2, 1, 2)                                          # ... but MuscleInit(first)
    assert f.state is S.OFF and f.error_reason is None
