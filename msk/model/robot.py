"""Robot descriptions: loading and validating ``robots/NAME/robot.toml`` (docs/contracts.md, "Robot description").

``load_robot("anthrob")`` resolves a name under the installed ``robots/``;
``load_robot("path/to/robot.toml")`` (or a directory holding one) loads any
description that follows docs/contracts.md.  Every problem is reported as a
:class:`~msk.core.errors.RobotDescriptionError` naming the file, the field and what
is wrong.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core import checks
from msk.core.errors import RobotDescriptionError
from msk.model.actuator import Actuator
from msk.model.friction import FrictionPreset, JointFriction, MuscleFriction
from msk.model.skeleton import Skeleton, load_skeleton_model
from msk.model.spring import Spring

Array = NDArray[np.float64]

_ACTUATOR_FIELDS = {
    "resistance": "R_A [Ohm]",
    "inductance": "L_A [H]",
    "torque_constant": "c_M [Nm/A]",
    "rotor_inertia": "J_M [kg m^2]",
    "gear_inertia": "J_G [kg m^2]",
    "gear_ratio": "r_G [-]",
    "gear_efficiency": "c_F [-]",
    "viscous_friction": "mu_v [Nm s/rad]",
    "voltage_limit": "[V]",
}
_WRAP_KINDS = ("sphere", "cylinder")

#: ECU nodes msk's CAN addressing can hold (a muscle's address is 2 node + channel in 7 bits, node 0 is the
#: host): docs/can.md.
ECU_NODES = (1, 63)
#: The longest muscle, joint or robot name (it becomes a C string and part of DBC message names).
MAX_NAME = 64
def _name_ok(name: str) -> bool:
    """A muscle or joint name: 1..MAX_NAME printable characters (no newline, tab or other control
    character), no leading or trailing space.  Quotes and backslashes are escaped in the C header; every
    character outside ``[A-Za-z0-9_]`` becomes ``_`` in DBC identifiers (:func:`safe_identifier`)."""
    return 0 < len(name) <= MAX_NAME and name.isprintable() and name == name.strip()

#: The keys robot.toml knows, per table (design.md "Robot description"); anything else is an error.
_TOP_KEYS = ("name", "description", "skeleton", "actuators", "muscles", "joints", "friction", "sensors")
_MUSCLE_KEYS = ("name", "joints", "actuator", "spindle_radius", "stiffness", "spring", "force_min", "force_max",
                "origin", "insertion", "wrap", "ecu", "notes")
_SPRING_KEYS = ("kind", "hardening")
_ANCHOR_KEYS = ("body", "point")
_WRAP_KEYS = ("kind", "body", "center", "radius", "axis")
_ECU_KEYS = ("node", "channel")
_SPHERICAL_KEYS = ("cone", "twist", "axis")
_RANGE_KEYS = ("range",)
_FRICTION_KEYS = ("joint", "muscle")
_JOINT_FRICTION_KEYS = ("viscous", "epsilon", "static", "coulomb", "stribeck_velocity", "stribeck_exponent")
_MUSCLE_FRICTION_KEYS = ("coulomb",)
_SENSOR_KEYS = ("force_sensor", "force_noise", "encoder_counts", "joints")
_JOINT_SENSOR_KEYS = ("rate", "latency", "noise", "velocity", "velocity_noise")


def safe_identifier(name: str) -> str:
    """``name`` as a C/DBC identifier part: every character outside ``[A-Za-z0-9_]`` becomes ``_``
    (``m.1`` -> ``m_1``).  :func:`load_robot` refuses names whose identifiers collide."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


#: Used when robot.toml gives no [joints.NAME] cone for a spherical joint [rad].
DEFAULT_CONE = 0.6
#: Used when robot.toml gives no twist for a spherical joint [rad].
DEFAULT_TWIST = (-0.5, 0.5)
#: Used for a revolute joint without limits in the skeleton or robot.toml [rad].
DEFAULT_RANGE = (-1.0, 1.0)


@dataclass(frozen=True)
class Anchor:
    """A muscle attachment point: ``point`` [m] in the skeleton frame ``body``."""

    body: str
    point: tuple[float, float, float]


@dataclass(frozen=True)
class Wrap:
    """A wrapping obstacle fixed to ``body``: a sphere (``center``, ``radius``) or an infinite cylinder along
    ``axis`` through ``center``.  Coordinates in the body's frame [m]."""

    kind: str
    body: str
    center: tuple[float, float, float]
    radius: float
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Muscle:
    """One muscle of robot.toml (docs/contracts.md): its actuator, spindle, spring, force limits, path and ECU
    address."""

    name: str
    joints: tuple[str, ...]
    actuator: Actuator
    spindle_radius: float
    spring: Spring
    force_min: float
    force_max: float
    origin: Anchor
    insertion: Anchor
    wrap: tuple[Wrap, ...]
    ecu_node: int
    ecu_channel: int

    @property
    def stiffness(self) -> float:
        """K [N/m] at zero force (the linear stiffness for a linear spring)."""
        return self.spring.stiffness


@dataclass(frozen=True)
class JointRange:
    """The workspace of one joint (docs/contracts.md, "Robot description").

    Revolute/prismatic: ``lower``..``upper``.  Spherical: the child frame's ``axis`` tilts at most ``cone``
    [rad] from its rest direction and twists about it within ``twist_lower``..``twist_upper`` [rad].
    ``defaulted`` is True where msk picked the range because neither file gave one.
    """

    joint: str
    kind: str
    lower: float = 0.0
    upper: float = 0.0
    cone: float = 0.0
    twist_lower: float = 0.0
    twist_upper: float = 0.0
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    defaulted: bool = False


@dataclass(frozen=True)
class JointSensor:
    """A joint-angle sensor: its ``rate`` [Hz], ``latency`` [s] and white ``noise`` (std, [rad]).

    ``velocity``: the sensor also reports the joint velocity (an encoder or potentiometer differentiated
    at the sensor's own rate, or a gyroscope), with ``velocity_noise`` (std, [rad/s]); without it the host
    estimates velocities itself (differences or the high-gain observer of Eq. 8.1-8.2).
    """

    rate: float = 1000.0
    latency: float = 0.0
    noise: float = 0.0
    velocity: bool = False
    velocity_noise: float = 0.0


@dataclass(frozen=True)
class Sensors:
    """Sensor models: force sensor position and noise [N], encoder counts per motor revolution, joint
    sensors."""

    force_sensor: str = "driving-end"
    force_noise: float = 0.0
    encoder_counts: int = 0
    joints: dict[str, JointSensor] = field(default_factory=dict)


@dataclass
class Robot:
    """A loaded, validated robot description (docs/contracts.md, "Robot description", Python API)."""

    name: str
    path: Path
    skeleton: Skeleton
    actuators: dict[str, Actuator]
    muscles: tuple[Muscle, ...]
    ranges: dict[str, JointRange]
    friction: dict[str, FrictionPreset]
    default_friction: str
    sensors: Sensors
    description: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def model(self):  # type: ignore[no-untyped-def]
        """The ``pinocchio.Model`` of the skeleton."""
        return self.skeleton.model

    @property
    def directory(self) -> Path:
        return self.path.parent

    @property
    def joints(self):  # type: ignore[no-untyped-def]
        return self.skeleton.joints

    @property
    def muscle_names(self) -> list[str]:
        return [m.name for m in self.muscles]

    def muscle(self, name: str) -> Muscle:
        for m in self.muscles:
            if m.name == name:
                return m
        raise KeyError(f"unknown muscle {name!r}; {self.name} has {', '.join(self.muscle_names)}")

    def muscle_index(self, name: str) -> int:
        return self.muscle_names.index(self.muscle(name).name)

    def file(self, name: str) -> Path:
        """A file next to robot.toml (control.toml, trajectories/..., model/...)."""
        return self.path.parent / name

    def friction_preset(self, name: str | None = None) -> FrictionPreset:
        key = name or self.default_friction
        if key not in self.friction:
            from msk.core.errors import InputError

            raise InputError(f"robot {self.name} has no friction preset {key!r}; "
                             f"choose one of {', '.join(self.friction) or '(none)'}")
        return self.friction[key]


# ------------------------------------------------------------------------------------------------------
def shipped_robots_dir() -> Path:
    """The directory of the robots that ship with msk (source checkout or installed package)."""
    here = Path(__file__).resolve().parents[2] / "robots"
    if (here / "anthrob" / "robot.toml").is_file():
        return here
    return Path(str(resources.files("msk._robots")))


def shipped_robot_names() -> list[str]:
    d = shipped_robots_dir()
    return sorted(p.parent.name for p in d.glob("*/robot.toml"))


def resolve_robot_path(robot: str | Path) -> Path:
    """``--robot`` semantics: a shipped robot's name, a robot.toml path, or a directory holding robot.toml."""
    p = Path(robot)
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise RobotDescriptionError(p, None, "file not found")
        return p.resolve()
    if p.is_dir() and (p / "robot.toml").is_file():
        return (p / "robot.toml").resolve()
    cand = shipped_robots_dir() / str(robot) / "robot.toml"
    if cand.is_file():
        return cand
    from msk.core.errors import InputError

    raise InputError(f"unknown robot {str(robot)!r}: not a shipped robot "
                     f"({', '.join(shipped_robot_names())}) "
                     "and not a path to a robot.toml")


class _Reader:
    """Typed access to a TOML table, with errors naming the file and the dotted field."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, field_: str, problem: str) -> RobotDescriptionError:
        return RobotDescriptionError(self.path, field_, problem)

    def keys(self, table: dict[str, Any], known: tuple[str, ...], where: str) -> None:
        """Refuse keys of ``table`` that robot.toml does not know (usually typos), naming a close match."""
        for bad in table:
            if bad not in known:
                raise self.fail(f"{where}.{bad}" if where else bad,
                                f"unknown key{checks.close_match(bad, known)}; valid here: {', '.join(known)}")

    def name(self, table: dict[str, Any], where: str, what: str) -> str:
        """A muscle's name: it becomes a C string and a DBC identifier part (see :func:`_name_ok`)."""
        val = self.get(table, "name", where, str)
        fld = f"{where}.name"
        if not val:
            raise self.fail(fld, f"a {what} name must not be empty")
        if len(val) > MAX_NAME:
            raise self.fail(fld, f"a {what} name has at most {MAX_NAME} characters, got {len(val)}")
        if not _name_ok(val):
            raise self.fail(fld, f"{what} name {val!r} must be printable characters on one line (no newline, tab "
                                 "or control character, no leading or trailing space): it becomes a C string and "
                                 "a DBC identifier")
        return val

    def get(self, table: dict[str, Any], key: str, where: str, kind: type | tuple[type, ...],
            default: Any = ..., positive: bool = False, nonneg: bool = False) -> Any:
        fld = f"{where}.{key}" if where else key
        if key not in table:
            if default is ...:
                raise self.fail(fld, "missing required field")
            return default
        val = table[key]
        if kind is float or kind == (float,):
            if isinstance(val, bool) or not isinstance(val, int | float):
                raise self.fail(fld, f"expected a number, got {type(val).__name__} {val!r}")
            val = float(val)
            if not np.isfinite(val):
                raise self.fail(fld, f"must be finite, got {val}")
            if positive and val <= 0:
                raise self.fail(fld, f"must be positive, got {val}")
            if nonneg and val < 0:
                raise self.fail(fld, f"must not be negative, got {val}")
            return val
        if kind is int:
            if isinstance(val, bool) or not isinstance(val, int):
                raise self.fail(fld, f"expected an integer, got {val!r}")
            if nonneg and val < 0:
                raise self.fail(fld, f"must not be negative, got {val}")
            return val
        if not isinstance(val, kind):
            names = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise self.fail(fld, f"expected {names}, got {type(val).__name__} {val!r}")
        return val

    def vec(self, table: dict[str, Any], key: str, where: str, n: int = 3, default: Any = ...) -> tuple:
        fld = f"{where}.{key}" if where else key
        if key not in table and default is not ...:
            return default
        val = self.get(table, key, where, list)
        if len(val) != n or any(isinstance(x, bool) or not isinstance(x, int | float) for x in val):
            raise self.fail(fld, f"expected a list of {n} numbers, got {val!r}")
        try:
            out = tuple(float(x) for x in val)
        except OverflowError:
            raise self.fail(fld, f"numbers must be finite, got {val!r}") from None
        if not all(np.isfinite(out)):
            raise self.fail(fld, f"numbers must be finite, got {list(out)}")
        return out


def load_robot(robot: str | Path) -> Robot:
    """Load and validate a robot description (docs/contracts.md); ``robot`` is a shipped name or a robot.toml path."""
    path = resolve_robot_path(robot)
    text = checks.read_text_file(path, lambda p, problem: RobotDescriptionError(p, None, problem))
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RobotDescriptionError(path, None, f"not valid TOML: {e}") from e
    r = _Reader(path)
    r.keys(raw, _TOP_KEYS, "")
    name = r.get(raw, "name", "", str)
    if not name.strip() or len(name) > MAX_NAME or any(not c.isprintable() for c in name) or "*/" in name:
        raise r.fail("name", f"the robot's name must be 1..{MAX_NAME} printable characters on one line "
                             f"(and no '*/'), got {name!r}")
    description = r.get(raw, "description", "", str, default="")
    if any(not c.isprintable() for c in description):
        raise r.fail("description", "must be one line of printable text (no newline or control characters)")
    skel_file = r.get(raw, "skeleton", "", str)
    skel_path = (path.parent / skel_file).resolve()
    if not skel_path.is_file():
        raise r.fail("skeleton", f"skeleton file {skel_file!r} not found (looked in {path.parent})")
    model = load_skeleton_model(skel_path)
    skeleton = Skeleton(model, skel_path)
    _check_joint_names(r, skeleton)
    notes: list[str] = []

    # actuators
    act_tables = r.get(raw, "actuators", "", dict)
    actuators: dict[str, Actuator] = {}
    for aname, tab in act_tables.items():
        where = f"actuators.{aname}"
        if not isinstance(tab, dict):
            raise r.fail(where, "expected a table")
        vals = {k: r.get(tab, k, where, float, positive=(k != "viscous_friction"), nonneg=True)
                for k in _ACTUATOR_FIELDS}
        if vals["gear_efficiency"] > 1.0:
            raise r.fail(f"{where}.gear_efficiency", f"must be in (0, 1], got {vals['gear_efficiency']}")
        unknown = set(tab) - set(_ACTUATOR_FIELDS) - {"source", "notes"}
        if unknown:
            raise r.fail(where, f"unknown field(s) {', '.join(sorted(unknown))}; "
                                f"valid: {', '.join(_ACTUATOR_FIELDS)}, source")
        actuators[aname] = Actuator(name=aname, source=str(tab.get("source", "")), **vals)
    if not actuators:
        raise r.fail("actuators", "no actuators defined")

    # muscles
    mus_list = r.get(raw, "muscles", "", list)
    if not mus_list:
        raise r.fail("muscles", "no [[muscles]] defined")
    muscles: list[Muscle] = []
    seen: set[str] = set()
    idents: dict[str, str] = {}
    joint_names = {j.name for j in skeleton.joints}
    for i, tab in enumerate(mus_list):
        where = f"muscles[{i}]"
        if not isinstance(tab, dict):
            raise r.fail(where, "expected a table")
        mname = r.name(tab, where, "muscle")
        where = f"muscles[{i}] ({mname})"
        r.keys(tab, _MUSCLE_KEYS, where)
        if mname in seen:
            raise r.fail(f"{where}.name", "duplicate muscle name")
        ident = safe_identifier(mname)
        if ident in idents:
            raise r.fail(f"{where}.name", f"muscle {mname!r} and muscle {idents[ident]!r} map to the same "
                                          f"identifier {ident!r} in the DBC and the C header; rename one")
        seen.add(mname)
        idents[ident] = mname
        joints = r.get(tab, "joints", where, list)
        if not joints or not all(isinstance(j, str) for j in joints):
            raise r.fail(f"{where}.joints", "expected a non-empty list of joint names")
        for j in joints:
            if j not in joint_names:
                raise r.fail(f"{where}.joints", f"unknown joint {j!r}; the skeleton has "
                                                f"{', '.join(sorted(joint_names))}")
        aname = r.get(tab, "actuator", where, str)
        if aname not in actuators:
            raise r.fail(f"{where}.actuator", f"unknown actuator {aname!r}; defined: {', '.join(actuators)}")
        rs = r.get(tab, "spindle_radius", where, float, positive=True)
        k = r.get(tab, "stiffness", where, float, positive=True)
        spring = Spring(k)
        if "spring" in tab:
            st = r.get(tab, "spring", where, dict)
            r.keys(st, _SPRING_KEYS, f"{where}.spring")
            kind = r.get(st, "kind", f"{where}.spring", str, default="linear")
            if kind == "linear":
                spring = Spring(k)
            elif kind == "progressive":
                spring = Spring(k, r.get(st, "hardening", f"{where}.spring", float, positive=True))
            else:
                raise r.fail(f"{where}.spring.kind",
                             f"unknown spring kind {kind!r}; valid: linear, progressive")
        fmin = r.get(tab, "force_min", where, float, nonneg=True)
        fmax = r.get(tab, "force_max", where, float, positive=True)
        if fmax <= fmin:
            raise r.fail(f"{where}.force_max", f"must exceed force_min ({fmin}), got {fmax}")
        origin = _anchor(r, tab, "origin", where, skeleton)
        insertion = _anchor(r, tab, "insertion", where, skeleton)
        wraps = []
        for w_i, wt in enumerate(r.get(tab, "wrap", where, list, default=[])):
            ww = f"{where}.wrap[{w_i}]"
            if not isinstance(wt, dict):
                raise r.fail(ww, "expected a table")
            r.keys(wt, _WRAP_KEYS, ww)
            kind = r.get(wt, "kind", ww, str)
            if kind not in _WRAP_KINDS:
                raise r.fail(f"{ww}.kind", f"unknown wrap kind {kind!r}; valid: {', '.join(_WRAP_KINDS)}")
            body = r.get(wt, "body", ww, str)
            if not skeleton.has_frame(body):
                raise r.fail(f"{ww}.body",
                             f"unknown body {body!r}; frames: {', '.join(skeleton.frame_names())}")
            center = r.vec(wt, "center", ww)
            radius = r.get(wt, "radius", ww, float, positive=True)
            axis = r.vec(wt, "axis", ww, default=(0.0, 0.0, 1.0))
            if np.linalg.norm(axis) < 1e-9:
                raise r.fail(f"{ww}.axis", "must not be zero")
            axis = tuple(float(a) for a in np.asarray(axis) / np.linalg.norm(axis))
            wraps.append(Wrap(kind, body, center, radius, axis))
        if len(wraps) > 1:
            raise r.fail(f"{where}.wrap", "at most one wrap obstacle per muscle is supported")
        ecu = r.get(tab, "ecu", where, dict)
        r.keys(ecu, _ECU_KEYS, f"{where}.ecu")
        node = r.get(ecu, "node", f"{where}.ecu", int, nonneg=True)
        if not ECU_NODES[0] <= node <= ECU_NODES[1]:
            raise r.fail(f"{where}.ecu.node", f"must be in {ECU_NODES[0]}..{ECU_NODES[1]} (msk's CAN addressing "
                                              f"holds 63 ECUs; node 0 is the host), got {node}")
        channel = r.get(ecu, "channel", f"{where}.ecu", int, nonneg=True)
        if channel > 1:
            raise r.fail(f"{where}.ecu.channel", f"an ECU drives two muscles: channel 0 or 1, got {channel}")
        muscles.append(Muscle(mname, tuple(joints), actuators[aname], rs, spring, fmin, fmax, origin,
                              insertion, tuple(wraps), node, channel))
    addresses: dict[tuple[int, int], str] = {}
    for i, m in enumerate(muscles):
        key = (m.ecu_node, m.ecu_channel)
        if key in addresses:
            raise r.fail(f"muscles[{i}] ({m.name}).ecu", f"node {key[0]} channel {key[1]} is also used by "
                                                        f"{addresses[key]}")
        addresses[key] = m.name

    ranges = _ranges(r, raw, skeleton, notes)
    friction, default_friction = _friction(r, raw)
    sensors = _sensors(r, raw, skeleton)
    return Robot(name=name, path=path, skeleton=skeleton, actuators=actuators, muscles=tuple(muscles),
                 ranges=ranges, friction=friction, default_friction=default_friction, sensors=sensors,
                 description=description, notes=notes)


def _check_joint_names(r: _Reader, skeleton: Skeleton) -> None:
    """Joint names become DBC message names (``JointAngle_NAME``): the rules of muscle names apply."""
    idents: dict[str, str] = {}
    for j in skeleton.joints:
        if not _name_ok(j.name):
            raise RobotDescriptionError(skeleton.source, f"joint {j.name!r}",
                                        f"a joint name must be 1..{MAX_NAME} printable characters on one line "
                                        "(it becomes a DBC identifier)")
        ident = safe_identifier(j.name)
        if ident in idents:
            raise RobotDescriptionError(skeleton.source, f"joint {j.name!r}",
                                        f"joints {idents[ident]!r} and {j.name!r} map to the same identifier "
                                        f"{ident!r} in the DBC; rename one")
        idents[ident] = j.name


def _anchor(r: _Reader, tab: dict[str, Any], key: str, where: str, skeleton: Skeleton) -> Anchor:
    t = r.get(tab, key, where, dict)
    r.keys(t, _ANCHOR_KEYS, f"{where}.{key}")
    body = r.get(t, "body", f"{where}.{key}", str)
    if not skeleton.has_frame(body):
        raise r.fail(f"{where}.{key}.body",
                     f"unknown body {body!r}; frames: {', '.join(skeleton.frame_names())}")
    return Anchor(body, r.vec(t, "point", f"{where}.{key}"))


def _ranges(r: _Reader, raw: dict[str, Any], skeleton: Skeleton, notes: list[str]) -> dict[str, JointRange]:
    tables = r.get(raw, "joints", "", dict, default={})
    for jn in tables:
        if jn not in {j.name for j in skeleton.joints}:
            raise r.fail(f"joints.{jn}",
                         f"unknown joint{checks.close_match(jn, [j.name for j in skeleton.joints])}; the "
                         f"skeleton has {', '.join(j.name for j in skeleton.joints)}")
    out: dict[str, JointRange] = {}
    for j in skeleton.joints:
        t = tables.get(j.name, {})
        where = f"joints.{j.name}"
        if not isinstance(t, dict):
            raise r.fail(where, f"expected a table, got {type(t).__name__} {t!r}")
        r.keys(t, _SPHERICAL_KEYS if j.is_spherical else _RANGE_KEYS, where)
        if j.is_spherical:
            cone = r.get(t, "cone", where, float, default=None, positive=True)
            twist = r.vec(t, "twist", where, n=2, default=None)
            axis = r.vec(t, "axis", where, default=(0.0, 0.0, 1.0))
            defaulted = cone is None or twist is None
            if cone is None:
                cone = DEFAULT_CONE
            if twist is None:
                twist = DEFAULT_TWIST
            if cone > np.pi:
                raise r.fail(f"{where}.cone", f"must be at most pi, got {cone}")
            if twist[1] <= twist[0]:
                raise r.fail(f"{where}.twist", f"expected [lo, hi] with lo < hi, got {list(twist)}")
            if np.linalg.norm(axis) < 1e-9:
                raise r.fail(f"{where}.axis", "must not be zero")
            ax = np.asarray(axis) / np.linalg.norm(axis)
            out[j.name] = JointRange(j.name, j.kind, cone=cone, twist_lower=twist[0], twist_upper=twist[1],
                                     axis=tuple(float(a) for a in ax), defaulted=defaulted)
            if defaulted:
                notes.append(f"joint {j.name}: no cone/twist in robot.toml, using cone {cone} rad, twist "
                             f"{list(twist)} rad")
        else:
            rng = r.vec(t, "range", where, n=2, default=None)
            defaulted = False
            if rng is None:
                if j.lower is not None and j.upper is not None:
                    rng = (j.lower, j.upper)
                else:
                    rng = DEFAULT_RANGE
                    defaulted = True
                    notes.append(f"joint {j.name}: no limits in the skeleton or robot.toml, "
                                 f"using {list(rng)}")
            if rng[1] <= rng[0]:
                raise r.fail(f"{where}.range", f"expected [lo, hi] with lo < hi, got {list(rng)}")
            out[j.name] = JointRange(j.name, j.kind, lower=rng[0], upper=rng[1], defaulted=defaulted)
    return out


def _friction(r: _Reader, raw: dict[str, Any]) -> tuple[dict[str, FrictionPreset], str]:
    tables = r.get(raw, "friction", "", dict, default={})
    presets: dict[str, FrictionPreset] = {}
    default = "none"
    for pname, t in tables.items():
        where = f"friction.{pname}"
        if pname == "default":
            default = r.get(tables, "default", "friction", str)
            continue
        if not isinstance(t, dict):
            raise r.fail(where, "expected a table")
        r.keys(t, _FRICTION_KEYS, where)
        jt = r.get(t, "joint", where, dict, default={})
        jw = f"{where}.joint"
        r.keys(jt, _JOINT_FRICTION_KEYS, jw)
        joint = JointFriction(
            viscous=r.get(jt, "viscous", jw, float, default=0.0, nonneg=True),
            epsilon=r.get(jt, "epsilon", jw, float, default=1e-5, positive=True),
            static=r.get(jt, "static", jw, float, default=0.0, nonneg=True),
            coulomb=r.get(jt, "coulomb", jw, float, default=0.0, nonneg=True),
            stribeck_velocity=r.get(jt, "stribeck_velocity", jw, float, default=0.05, positive=True),
            stribeck_exponent=r.get(jt, "stribeck_exponent", jw, float, default=2.0, positive=True),
        )
        mt = r.get(t, "muscle", where, dict, default={})
        r.keys(mt, _MUSCLE_FRICTION_KEYS, f"{where}.muscle")
        mu = r.get(mt, "coulomb", f"{where}.muscle", float, default=0.0, nonneg=True)
        if mu >= 1.0:
            raise r.fail(f"{where}.muscle.coulomb", f"must be below 1, got {mu}")
        presets[pname] = FrictionPreset(pname, joint, MuscleFriction(mu))
    presets.setdefault("none", FrictionPreset("none", JointFriction(), MuscleFriction()))
    if default not in presets:
        raise r.fail("friction.default", f"unknown preset {default!r}; defined: {', '.join(presets)}")
    return presets, default


def _sensors(r: _Reader, raw: dict[str, Any], skeleton: Skeleton) -> Sensors:
    t = r.get(raw, "sensors", "", dict, default={})
    where = "sensors"
    r.keys(t, _SENSOR_KEYS, where)
    fs = r.get(t, "force_sensor", where, str, default="driving-end")
    if fs not in ("driving-end", "load-end"):
        raise r.fail(f"{where}.force_sensor", f"expected driving-end or load-end, got {fs!r}")
    joints: dict[str, JointSensor] = {}
    jt = r.get(t, "joints", where, dict, default={})
    names = {j.name for j in skeleton.joints}
    for jn, js in jt.items():
        w = f"{where}.joints.{jn}"
        if jn not in names:
            raise r.fail(w, f"unknown joint; the skeleton has {', '.join(sorted(names))}")
        if not isinstance(js, dict):
            raise r.fail(w, f"expected a table, got {type(js).__name__} {js!r}")
        r.keys(js, _JOINT_SENSOR_KEYS, w)
        joints[jn] = JointSensor(
            rate=r.get(js, "rate", w, float, default=1000.0, positive=True),
            latency=r.get(js, "latency", w, float, default=0.0, nonneg=True),
            noise=r.get(js, "noise", w, float, default=0.0, nonneg=True),
            velocity=r.get(js, "velocity", w, bool, default=False),
            velocity_noise=r.get(js, "velocity_noise", w, float, default=0.0, nonneg=True),
        )
    return Sensors(
        force_sensor=fs,
        force_noise=r.get(t, "force_noise", where, float, default=0.0, nonneg=True),
        encoder_counts=r.get(t, "encoder_counts", where, int, default=0, nonneg=True),
        joints=joints,
    )
