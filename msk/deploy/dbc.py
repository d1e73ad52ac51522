"""The protocol database as DBC text: the generic one (every message at address 0, as shipped in
``msk.dbc``) or one robot's, with a message per muscle and joint (``MuscleSensor_biceps``, ...) for bus
analysers that decode by identifier.  Names become identifiers by :func:`msk.model.robot.safe_identifier`
(``m.1`` -> ``m_1``); :func:`msk.model.robot.load_robot` has refused names that would collide."""

from __future__ import annotations

import copy

import cantools

from msk.deploy.protocol import Protocol, robot_addresses
from msk.model.robot import Robot, safe_identifier

_MUSCLE = ("MuscleCommand", "MuscleOn", "MuscleOff", "MuscleInit", "MuscleSensor", "MuscleStatus")
_REVOLUTE = ("JointAngle",)
_SPHERICAL = ("JointQuat", "JointQuatInfo")


def robot_dbc(robot: Robot | None = None) -> str:
    """DBC text of the generic database, or of ``robot``'s frames (see module docstring)."""
    proto = Protocol()
    if robot is None:
        return proto.db.as_dbc_string()
    messages = [proto.messages["HeartBeat"]]
    for mu, a in zip(robot.muscles, robot_addresses(robot), strict=True):
        for name in _MUSCLE:
            messages.append(_at(proto.messages[name], a, f"{name}_{safe_identifier(mu.name)}"))
    for n, j in enumerate(robot.skeleton.joints):
        for name in (_SPHERICAL if j.kind == "spherical" else _REVOLUTE):
            messages.append(_at(proto.messages[name], n, f"{name}_{safe_identifier(j.name)}"))
    db = cantools.database.can.Database(messages=messages, nodes=proto.db.nodes, version=proto.db.version)
    return db.as_dbc_string()


def _at(msg: cantools.database.can.Message, address: int, name: str) -> cantools.database.can.Message:
    m = copy.deepcopy(msg)
    m.frame_id = msg.frame_id | address
    m.name = name
    return m
