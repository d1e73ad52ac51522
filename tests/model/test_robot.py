"""Robot descriptions (docs/contracts.md, "Robot description"): the shipped robots, a robot msk does not ship, and
broken descriptions, each reported as a RobotDescriptionError naming the file and the field."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from msk import load_robot
from msk.core.errors import InputError, RobotDescriptionError

ANTHROB_FORCE_MAX = [50, 50, 50, 50, 50, 90, 90, 80, 170, 80, 50]  # Table B.8 footnote, Table B.2 order


def _two_muscles_per_ecu(robot) -> None:  # type: ignore[no-untyped-def]
    addresses = [(m.ecu_node, m.ecu_channel) for m in robot.muscles]
    assert len(set(addresses)) == len(addresses)
    per_node = Counter(node for node, _ in addresses)
    assert all(n <= 2 for n in per_node.values())
    assert len(per_node) == (len(robot.muscles) + 1) // 2  # packed: every ECU but the last drives two


def test_anthrob(anthrob):
    assert anthrob.name == "anthrob"
    assert len(anthrob.muscles) == 11
    assert [m.force_max for m in anthrob.muscles] == ANTHROB_FORCE_MAX
    spans = [m.joints for m in anthrob.muscles]
    assert spans == [("shoulder",)] * 8 + [("shoulder", "elbow"), ("elbow",), ("elbow",)]  # Table B.2
    # Table B.1: RE-25 + GP22HP 128:1 for the shoulder and the biceps, A-max22 + GP22HP 157:1 for the elbow
    assert [m.actuator.gear_ratio for m in anthrob.muscles] == [128] * 9 + [157] * 2
    assert all(m.actuator.gear_efficiency == pytest.approx(0.59) for m in anthrob.muscles)
    _two_muscles_per_ecu(anthrob)
    assert all(m.force_min >= 0 and m.force_max > m.force_min for m in anthrob.muscles)
    assert anthrob.model is anthrob.skeleton.model
    assert anthrob.ranges["elbow"].kind == "revolute"
    assert anthrob.ranges["shoulder"].kind == "spherical" and anthrob.ranges["shoulder"].cone > 0


def test_sphere5(sphere5):
    assert len(sphere5.muscles) == 5
    assert [m.joints for m in sphere5.muscles] == [("ball",)] * 5
    _two_muscles_per_ecu(sphere5)
    act = sphere5.muscles[0].actuator  # Table B.3
    assert (act.resistance, act.torque_constant, act.gear_ratio) == (0.516, 11.5e-3, 128)
    assert all(m.stiffness == 5000.0 and m.spindle_radius == 0.006 for m in sphere5.muscles)
    inertia = sphere5.model.inertias[1]
    assert inertia.mass == pytest.approx(1.0)
    np.testing.assert_allclose(inertia.lever, [0.0, 0.0, 0.1])
    assert set(sphere5.friction) >= {"low", "high"}


def test_muscle_lookup(anthrob):
    assert anthrob.muscle_index("biceps") == 8
    assert anthrob.muscle("biceps").name == "biceps"
    with pytest.raises(KeyError, match="biceps"):
        anthrob.muscle("gluteus")


def test_a_robot_msk_does_not_ship_loads(tmp_robot):
    """An MJCF ball + hinge with five muscles (one bi-articular), written from docs/contracts.md alone."""
    r = load_robot(tmp_robot())
    assert r.name == "hopper2"
    assert [j.name for j in r.joints] == ["hip", "knee"]
    assert [j.kind for j in r.joints] == ["spherical", "revolute"]
    assert [m.name for m in r.muscles] == ["hip_flexor", "hip_extensor", "hip_abductor", "hamstring",
                                           "quadriceps"]
    assert r.muscle("hamstring").joints == ("hip", "knee")
    assert all(not m.wrap for m in r.muscles)
    assert r.ranges["knee"].lower == pytest.approx(-2.0) and r.ranges["knee"].upper == pytest.approx(0.05)
    assert (r.ranges["hip"].cone, r.ranges["hip"].twist_lower) == (0.8, -0.4)
    assert r.muscle("quadriceps").origin.body == "thigh"
    assert r.model.nq == 5 and r.model.nv == 4
    _two_muscles_per_ecu(r)
    # also as a directory
    assert load_robot(tmp_robot().parent).name == "hopper2"


def test_missing_ranges_are_defaulted_and_noted(tmp_robot):
    r = load_robot(tmp_robot({"[joints.hip]\ncone = 0.8\ntwist = [-0.4, 0.4]\n": ""}))
    assert r.ranges["hip"].defaulted
    assert any("hip" in n for n in r.notes)


FIRST = 'name = "hip_flexor"\njoints = ["hip"]\nactuator = "ec16_gp16"\nspindle_radius = 0.005\n' \
        'stiffness = 3000.0\nforce_min = 1.0\nforce_max = 60.0\n'
M0 = "muscles[0] (hip_flexor)"


def _first(**changes: str) -> dict[str, str]:
    """An edit of the first muscle's table: field -> replacement line ("" drops the field)."""
    lines = FIRST.splitlines(keepends=True)
    out = []
    for line in lines:
        key = line.split(" = ")[0]
        out.append(changes[key] if key in changes else line)
    return {FIRST: "".join(out)}


BROKEN = {
    "missing field": (_first(force_max=""), f"{M0}.force_max", "missing"),
    "missing top-level name": ({'name = "hopper2"\n': ""}, "name", "missing"),
    "mistyped field": (_first(stiffness='stiffness = "3000"\n'), f"{M0}.stiffness", "expected a number"),
    "mistyped actuator field": ({"resistance = 1.2": 'resistance = "1.2"'}, "actuators.ec16_gp16.resistance",
                                "expected a number"),
    "boolean for a number": (_first(force_min="force_min = true\n"), f"{M0}.force_min", "expected a number"),
    "unknown actuator": (_first(actuator='actuator = "re25"\n'), f"{M0}.actuator", "unknown actuator 're25'"),
    "unknown joint": (_first(joints='joints = ["hip", "ankle"]\n'), f"{M0}.joints", "unknown joint 'ankle'"),
    "unknown body": ({'{ body = "thigh", point = [0.02, 0.0, -0.1] }':
                      '{ body = "femur", point = [0.02, 0.0, -0.1] }'}, f"{M0}.insertion.body",
                     "unknown body 'femur'"),
    "zero stiffness": (_first(stiffness="stiffness = 0.0\n"), f"{M0}.stiffness", "positive"),
    "negative stiffness": (_first(stiffness="stiffness = -3000.0\n"), f"{M0}.stiffness", "positive"),
    "zero spindle radius": (_first(spindle_radius="spindle_radius = 0\n"), f"{M0}.spindle_radius",
                            "positive"),
    "negative spindle radius": (_first(spindle_radius="spindle_radius = -0.005\n"), f"{M0}.spindle_radius",
                                "positive"),
    "point of two numbers": ({"point = [0.05, 0.0, 0.6]": "point = [0.05, 0.0]"}, f"{M0}.origin.point",
                             "3 numbers"),
    "unknown joint range": ({"[joints.hip]": "[joints.hips]"}, "joints.hips", "unknown joint"),
    "duplicate ECU address": ({"ecu = { node = 1, channel = 1 }": "ecu = { node = 1, channel = 0 }"},
                              "muscles[1] (hip_extensor).ecu", "node 1 channel 0"),
    "force_max below force_min": (_first(force_max="force_max = 0.5\n"), f"{M0}.force_max", "force_min"),
    "unknown wrap kind": (_first(force_max='force_max = 60.0\nwrap = [{ kind = "torus", body = "thigh", '
                                           'center = [0, 0, 0], radius = 0.02 }]\n'),
                          f"{M0}.wrap[0].kind", "torus"),
    "joint range not a table": ({"[joints.hip]\ncone = 0.8\n": "[joints]\nhip = 0.8\n[joints.knee]\n"},
                                "joints.hip", "expected a table"),
    "joint sensor not a table": ({"[joints.hip]": "[sensors]\njoints.hip = 5\n\n[joints.hip]"},
                                 "sensors.joints.hip", "expected a table"),
    "zero cone axis": ({"cone = 0.8": "cone = 0.8\naxis = [0, 0, 0]"}, "joints.hip.axis", "zero"),
    "skeleton file missing": ({'skeleton = "hopper2.xml"': 'skeleton = "hopper3.xml"'}, "skeleton",
                              "not found"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_broken_description_names_file_and_field(tmp_robot, case):
    edits, field, problem = BROKEN[case]
    path = tmp_robot(edits)
    with pytest.raises(RobotDescriptionError) as e:
        load_robot(path)
    assert e.value.path == str(path)
    assert field in e.value.field
    msg = str(e.value)
    assert str(path) in msg and field in msg and problem in msg, msg
    assert e.value.exit_code == 2


def test_invalid_toml_names_the_file(tmp_robot):
    path = tmp_robot({"[joints.hip]": "[joints.hip"})
    with pytest.raises(RobotDescriptionError) as e:
        load_robot(path)
    assert str(path) in str(e.value) and "TOML" in str(e.value) and "line" in str(e.value)


@pytest.mark.parametrize("skeleton", [
    '<mujoco model="x"><worldbody><body name="thigh"><joint name="hip" type="ball"\n</worldbody></mujoco>',
    '<mujoco model="x"><worldbody><body name="thigh"><joint name="hip" type="ball"/>'
    '<inertial pos="0 0 0" mass="heavy" diaginertia="1 1 1"/></body></worldbody></mujoco>',
    "not a skeleton at all",
    '<?xml version="1.0"?><rlmdl><model><world id="w"/>',
])
def test_skeleton_that_does_not_parse(tmp_robot, skeleton):
    path = tmp_robot(skeleton=skeleton)
    with pytest.raises(RobotDescriptionError) as e:
        load_robot(path)
    assert str(path.parent / "hopper2.xml") in str(e.value)
    assert "skeleton" in str(e.value) or "<" in str(e.value)


def test_unknown_robot_name_lists_the_shipped_ones():
    with pytest.raises(InputError, match="anthrob"):
        load_robot("no_such_robot")
    with pytest.raises(RobotDescriptionError, match="not found"):
        load_robot("/nonexistent/robot.toml")


def test_any_mistyped_value_is_a_description_error(tmp_robot):
    """Every value of robot.toml replaced by one of the wrong type, sign or size: a RobotDescriptionError or
    a valid robot, never another exception (which the CLI would show as a traceback)."""
    import re

    path = tmp_robot()
    text = path.read_text()
    values = re.compile(r'(\b[a-z_]+\s*=\s*)("[^"]*"|\[[^\]\n]*\]|[-0-9.e]+|true|false)')
    n = 0
    for m in values.finditer(text):
        for wrong in ('"x"', "{ a = 1 }", '[1, "a"]', "-1", "1e400"):
            path.write_text(text[:m.start(2)] + wrong + text[m.end(2):])
            try:
                load_robot(path)
            except RobotDescriptionError:
                n += 1
    assert n > 300


URDF = """<?xml version="1.0"?>
<robot name="elbow1">
  <link name="base_link"/>
  <link name="forearm">
    <inertial><origin xyz="0 0 -0.1"/><mass value="0.5"/>
      <inertia ixx="2e-3" iyy="2e-3" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="base_link"/><child link="forearm"/>
    <origin xyz="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.5" upper="1.5" effort="10" velocity="5"/>
  </joint>
</robot>
"""


def test_urdf_skeleton_loads_with_its_limits(tmp_path):
    """A URDF skeleton through Pinocchio's parser: joint kind, axis and limits as the file gives them."""
    robot_toml = (Path(__file__).parents[1] / "data" / "hopper2" / "robot.toml").read_text()
    head, _, _ = robot_toml.partition("[joints.hip]")
    head = head.replace('skeleton = "hopper2.xml"', 'skeleton = "elbow1.urdf"')
    muscles = """
[[muscles]]
name = "flexor"
joints = ["elbow"]
actuator = "ec16_gp16"
spindle_radius = 0.005
stiffness = 3000.0
force_min = 1.0
force_max = 60.0
origin = { body = "base", point = [0.03, 0.0, 0.05] }
insertion = { body = "forearm", point = [0.02, 0.0, -0.05] }
ecu = { node = 1, channel = 0 }

[[muscles]]
name = "extensor"
joints = ["elbow"]
actuator = "ec16_gp16"
spindle_radius = 0.005
stiffness = 3000.0
force_min = 1.0
force_max = 60.0
origin = { body = "base", point = [-0.03, 0.0, 0.05] }
insertion = { body = "forearm", point = [-0.02, 0.0, -0.05] }
ecu = { node = 1, channel = 1 }
"""
    (tmp_path / "elbow1.urdf").write_text(URDF)
    (tmp_path / "robot.toml").write_text(head + muscles)
    robot = load_robot(tmp_path / "robot.toml")
    (j,) = robot.skeleton.joints
    assert j.kind == "revolute" and j.nq == 1
    assert robot.ranges["elbow"].lower == -0.5 and robot.ranges["elbow"].upper == 1.5
    assert robot.skeleton.total_mass() == 0.5
