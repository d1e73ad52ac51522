"""The one reader of ``control.toml`` (Tables B.4, B.6, B.8): every section msk knows, typed, as a
:class:`ControlParams`.  ``msk run``, ``msk collect`` and ``msk tune-force`` all read it here.

    from msk.io.control_toml import load_control_params
    params = load_control_params(robot)                  # robots/NAME/control.toml
    params = params.with_overrides(Kd=10, **{"cfc.P": 500})
    params.backstepping.Kd                               # (nv,) [1/s], expanded from the scalar I_n * 15

Every gain the thesis writes as ``I_n * x`` may be given as the scalar ``x``, as a list of ``n`` entries, or
as a table keyed by joint name (per-DoF gains; a spherical joint takes a scalar or a list of 3) or by muscle
name (per-muscle gains).  ``n`` is the robot's ``nv`` for per-DoF gains (P, D, Kd, Lambda1, joint friction,
observer) and the number of muscles ``m`` for per-muscle gains (Lambda2, Lambda3, mu1, mu2, muscle
friction).

Sections: ``[periods]``, ``[trajectory]``, ``[cfc]``, ``[cmv]``, ``[backstepping]``, ``[dsc]``,
``[adaptive.joint_friction]``, ``[adaptive.muscle_friction]``, ``[observer]``, ``[force_control]`` (with its
``[force_control.actuators.NAME]`` and ``[force_control.muscles.NAME]`` tables), ``[collect]`` and
``[force_distribution]`` (the QP solver of Eq. 5.28 and its warm start).  An unknown
section or key at any level is an :class:`~msk.core.errors.InputError` naming the file, the dotted key, the
valid names and the closest one (a typo such as ``[backsteping]`` is never silently ignored).  Every value
is checked (finite, in range) where it is read, and every problem is reported with the file and the field.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from msk.core.arrays import readonly as _ro
from msk.core.errors import DataFileError, InputError
from msk.io.fields import check_number, unknown_name

if TYPE_CHECKING:
    from msk.model.robot import Robot

Array = NDArray[np.float64]

#: Periods used when control.toml has no [periods] table [s] (the bus budget of Section 3.5).
DEFAULT_HOST_PERIOD = 5e-3
DEFAULT_ECU_PERIOD = 1e-3
#: Joint-velocity range normalised to +-1 at the joint-friction networks' input [rad/s] (Section 7.3.2).
DEFAULT_VELOCITY_RANGE = 2.0
#: Number of RBF centres of the thesis (Section 7.3.2): 15 log-spaced (joints), 11 equidistant (muscles).
DEFAULT_JOINT_CENTRES = 15
DEFAULT_MUSCLE_CENTRES = 11
OBSERVER_MODES = ("predict", "hold")

#: Built-in ``[force_control]`` settings (msk tune-force), used for keys that control.toml does not set.
BUILTIN_FORCE_CONTROL: dict[str, float | None] = {
    "zeta": 1.0,
    "omega": 12.0,
    "pole3": -3000.0,
    "operating_force": None,
    "pd_derivative_time": 0.002,
    "pd_kp": None,
    "position_zeta": 1.0,
    "position_omega": 100.0,
}
#: What each ``[force_control]`` key means, with its unit.
FORCE_CONTROL_HELP = {
    "zeta": "damping ratio of the complex pair [-]",
    "omega": "natural frequency of the complex pair [rad/s]",
    "pole3": "s-plane location of the real third pole [rad/s], negative",
    "operating_force": "linearisation force for a progressive spring [N]",
    "pd_derivative_time": "PD baseline kd/kp [s]",
    "pd_kp": "PD baseline kp [V/N] (default: tuned to the state-feedback design's peak voltage)",
    "position_zeta": "actuator position PD damping ratio [-]",
    "position_omega": "actuator position PD natural frequency [rad/s]",
}
#: The range each ``[force_control]`` key must be in (keyword of :func:`msk.io.fields.check_number`).
_FORCE_CONTROL_RANGE = {
    "zeta": "positive", "omega": "positive", "pole3": "negative", "operating_force": "positive",
    "pd_derivative_time": "nonneg", "pd_kp": "nonneg", "position_zeta": "positive", "position_omega": "positive",
}
#: omega [rad/s] of the force control while sampling when control.toml has no [collect] force_omega
DEFAULT_COLLECT_OMEGA = 100.0
#: peak joint speed [rad/s] of the simulated hand when control.toml has no [collect] hand_speed (faster
#: sweeps cover more of the workspace per minute; the spring term of msk fit-jacobian keeps the samples that
#: leave the force band usable)
DEFAULT_HAND_SPEED = 0.8


# ---------------------------------------------------------------------------------------------------------
# Result types
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PDGains:
    """A PD pair: ``P`` [1/s^2] and ``D`` [1/s], each (nv,) (Eq. 5.30, 5.35, 5.37)."""

    P: Array
    D: Array


@dataclass(frozen=True, eq=False)
class CmvGains:
    """Computed motor velocity gain ``P`` (nv,) [1/s] of Eq. 5.27 (``[cmv]``)."""

    P: Array


@dataclass(frozen=True)
class ForceControlSettings:
    """One muscle's force-controller design settings (``[force_control]``, see :data:`FORCE_CONTROL_HELP`
    for the units; ``None``: chosen by the design)."""

    zeta: float
    omega: float
    pole3: float
    operating_force: float | None
    pd_derivative_time: float
    pd_kp: float | None
    position_zeta: float
    position_omega: float


@dataclass(frozen=True)
class CollectSettings:
    """``[collect]`` of msk collect (Section 4.3.2): ``force_omega`` [rad/s], the omega of the force control
    while sampling, and ``hand_speed`` [rad/s], the peak joint speed of the simulated hand."""

    force_omega: float = DEFAULT_COLLECT_OMEGA
    hand_speed: float = DEFAULT_HAND_SPEED


#: QP solvers of the force distribution (``[force_distribution] solver``): quadprog is the thesis' reference
#: (Goldfarb-Idnani), daqp and proxsuite take the force bounds natively and warm-start.
FORCE_SOLVERS = ("daqp", "quadprog", "proxsuite")
#: the default solver: daqp gives quadprog's forces (to 5e-14 N on the Anthrob's dsc-adaptive run) in less
#: time (docs/controllers.md, "Where the host step's time goes")
DEFAULT_FORCE_SOLVER = "daqp"


@dataclass(frozen=True)
class ForceDistributionSettings:
    """``[force_distribution]`` (Eq. 5.28): ``solver`` one of :data:`FORCE_SOLVERS`, ``warm_start`` whether a
    solve starts from the previous one (daqp: its active set; proxsuite: its forces; quadprog: cold).  Off by
    default: on the Anthrob's 11-muscle QPs daqp's warm start saves iterations but takes
    3 us longer per solve (``benchmarks/bench_host.py --solvers``)."""

    solver: str = DEFAULT_FORCE_SOLVER
    warm_start: bool = False


@dataclass(frozen=True, eq=False)
class BacksteppingGains:
    """Backstepping gains of Section 6.1: ``Kd`` (nv,) [Nm s/rad], ``Lambda1`` (nv,) [1/s],
    ``Lambda2`` (m,) and ``Lambda3`` (m,) [1/s]."""

    Kd: Array
    Lambda1: Array
    Lambda2: Array
    Lambda3: Array


@dataclass(frozen=True, eq=False)
class DscParams:
    """Dynamic-surface filter time constants of Section 6.2: ``mu1``, ``mu2`` (m,) [s]."""

    mu1: Array
    mu2: Array


@dataclass(frozen=True, eq=False)
class AdaptiveFrictionParams:
    """One friction compensator of Section 7.3 (Eq. 7.9-7.15, 7.31), one RBF network per entry.

    ``gamma`` learning factor Gamma (signed, as in Tables B.4/B.6/B.8), ``sigma`` sigma-modification
    constant [1/s], ``lower``/``upper`` the physically consistent output bounds F_min/F_max [Nm or N],
    ``input_lower``/``input_upper`` the input range mapped to -1..+1 [rad/s or N], ``centres`` the number
    of RBF neurons, ``spacing`` ``log`` (denser near zero) or ``linear``.  All arrays have one entry per
    network: nv for joint friction, m for muscle friction.
    """

    kind: str
    gamma: Array
    sigma: Array
    lower: Array
    upper: Array
    input_lower: Array
    input_upper: Array
    centres: int
    spacing: str
    #: muscle friction only: ``force`` (the thesis: f_F_hat(f)) or ``length-rate`` (msk's default: a friction
    #: coefficient network f_F_hat = f mu_hat(l_dot), see msk.control.adaptive), with its coefficient bound
    #: ``mu_max`` [-], the length-rate range ``rate_range`` [m/s] mapped to +-1 and learning factor
    #: ``rate_gamma``.
    input: str = "force"
    mu_max: float = 0.6
    rate_range: float = 0.02
    rate_gamma: float = 5.0

    @property
    def n(self) -> int:
        return int(self.gamma.shape[0])


@dataclass(frozen=True, eq=False)
class ObserverParams:
    """High-gain observer of Eq. 8.1-8.2: gains ``h1`` [1/s] and ``h2`` [1/s^2] (nv,), the ``joints`` it
    estimates (others pass through), the slow-sample ``mode`` (see :mod:`msk.control.observer`) and each
    observed joint's measurement ``latency`` [s] (default: robot.toml's ``[sensors]``)."""

    h1: Array
    h2: Array
    joints: tuple[str, ...]
    mode: str
    latency: Mapping[str, float]


@dataclass(frozen=True)
class _Context:
    """What the parser needs to know about the robot."""

    robot_name: str
    nv: int
    joints: tuple[tuple[str, int, int, bool], ...]  # name, idx_v, nv, spherical
    muscles: tuple[str, ...]
    force_max: tuple[float, ...]
    sensor_latency: Mapping[str, float]
    actuators: tuple[str, ...] = ()
    muscle_actuators: tuple[str, ...] = ()  # the actuator of each muscle, robot.toml order

    @classmethod
    def of(cls, robot: Robot) -> _Context:
        return cls(
            robot_name=robot.name,
            nv=robot.skeleton.nv,
            joints=tuple((j.name, j.idx_v, j.nv, j.is_spherical) for j in robot.joints),
            muscles=tuple(m.name for m in robot.muscles),
            force_max=tuple(m.force_max for m in robot.muscles),
            sensor_latency=MappingProxyType({k: s.latency for k, s in robot.sensors.joints.items()}),
            actuators=tuple(robot.actuators),
            muscle_actuators=tuple(m.actuator.name for m in robot.muscles),
        )


@dataclass(frozen=True, eq=False)
class ControlParams:
    """The control parameters of one robot, validated and expanded (see the module docstring).

    Controller sections absent from the file are ``None``; :meth:`require` turns that into a clear error
    for the controller that needs them.  ``host_period``/``ecu_period`` [s].  ``force_control`` holds every
    muscle's design settings (robot.toml order; the built-in defaults where the file has none) and
    ``collect`` the settings of msk collect (defaults where the file has none).
    """

    path: Path | None
    robot: str
    nv: int
    m: int
    host_period: float
    ecu_period: float
    trajectory: PDGains | None
    cfc: PDGains | None
    backstepping: BacksteppingGains | None
    dsc: DscParams | None
    joint_friction: AdaptiveFrictionParams | None
    muscle_friction: AdaptiveFrictionParams | None
    observer: ObserverParams | None
    cmv: CmvGains | None = None
    force_control: Mapping[str, ForceControlSettings] = field(default_factory=dict)
    collect: CollectSettings = field(default_factory=CollectSettings)
    force_distribution: ForceDistributionSettings = field(default_factory=ForceDistributionSettings)
    overrides: Mapping[str, Any] = field(default_factory=dict)
    _raw: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)
    _ctx: _Context | None = field(default=None, repr=False, compare=False)
    _created: frozenset[str] = field(default=frozenset(), repr=False, compare=False)

    @property
    def ecu_steps(self) -> int:
        """ECU periods per host period (an integer, checked on loading)."""
        return int(round(self.host_period / self.ecu_period))

    def require(self, section: str) -> Any:
        """The section ``section`` (``trajectory``, ``cfc``, ``cmv``, ``backstepping``, ``dsc``,
        ``joint_friction``, ``muscle_friction``, ``observer``); an :class:`~msk.core.errors.InputError` naming
        the file if absent."""
        if section not in _SECTION_TOML:
            raise InputError(f"unknown control-parameter section {section!r}; "
                             f"valid: {', '.join(_SECTION_TOML)}")
        val = getattr(self, section)
        if val is None:
            where = str(self.path) if self.path else f"the control parameters of {self.robot}"
            raise InputError(f"{where} has no [{_SECTION_TOML[section]}] section; add it "
                             f"(fields: {', '.join(_SECTION_KEYS[_SECTION_TOML[section]])})")
        return val

    def with_overrides(self, **overrides: Any) -> ControlParams:
        """A copy with some fields replaced, e.g. from the command line.

        Keys are dotted TOML fields (``"cfc.P"``, ``"backstepping.Kd"``, ``"joint_friction.gamma"``,
        ``"periods.host"``, also written with ``_`` for ``.``) or the unambiguous gain names ``Kd``,
        ``Lambda1``, ``Lambda2``, ``Lambda3``, ``mu1``, ``mu2``, ``h1``, ``h2``.  Values are numbers,
        lists, or strings as typed on a command line (``"10"``, ``"[1, 2, 3]"``, ``"1,2,3"``).
        An unknown or ambiguous key, or a bad value, raises :class:`~msk.core.errors.InputError`.
        """
        if self._ctx is None:
            raise InputError("these ControlParams were not loaded from a file; build them with "
                             "load_control_params() to apply overrides")
        raw = copy.deepcopy(dict(self._raw))
        applied = dict(self.overrides)
        created = set(self._created)
        for key, value in overrides.items():
            section, name = resolve_override_key(key)
            val = _parse_override_value(key, value)
            tab = raw
            for part in _SECTION_TOML[section].split("."):
                sub = tab.get(part)
                if not isinstance(sub, dict):
                    sub = {}
                    tab[part] = sub
                    created.add(_SECTION_TOML[section])
                tab = sub
            tab[name] = val
            if name == "bound":
                tab.pop("bound_fraction", None)
            elif name == "bound_fraction":
                tab.pop("bound", None)
            applied[f"{_SECTION_TOML[section]}.{name}"] = val
        return _parse(raw, self.path, self._ctx, overridden=MappingProxyType(applied),
                      created=frozenset(created))


# ---------------------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------------------
_SECTION_TOML = {
    "periods": "periods",
    "trajectory": "trajectory",
    "cfc": "cfc",
    "cmv": "cmv",
    "backstepping": "backstepping",
    "dsc": "dsc",
    "joint_friction": "adaptive.joint_friction",
    "muscle_friction": "adaptive.muscle_friction",
    "observer": "observer",
}
_SECTION_KEYS = {
    "periods": ("host", "ecu"),
    "trajectory": ("P", "D"),
    "cfc": ("P", "D"),
    "cmv": ("P",),
    "backstepping": ("Kd", "Lambda1", "Lambda2", "Lambda3"),
    "dsc": ("mu1", "mu2"),
    "adaptive.joint_friction": ("gamma", "sigma", "bound", "input_range", "centres", "spacing"),
    "adaptive.muscle_friction": ("gamma", "sigma", "bound", "bound_fraction", "input_range", "centres",
                                 "spacing", "input", "mu_max", "rate_range", "rate_gamma"),
    "observer": ("h1", "h2", "joints", "mode", "latency"),
    "collect": ("force_omega", "hand_speed"),
    "force_distribution": ("solver", "warm_start"),
}
#: Every top-level section of control.toml, in the order of docs/contracts.md.
SECTIONS = ("periods", "trajectory", "cfc", "cmv", "backstepping", "dsc", "adaptive", "observer", "force_control",
            "collect", "force_distribution")
_ADAPTIVE = ("joint_friction", "muscle_friction")
_SHORT_KEYS = {
    "Kd": ("backstepping", "Kd"), "Lambda1": ("backstepping", "Lambda1"),
    "Lambda2": ("backstepping", "Lambda2"), "Lambda3": ("backstepping", "Lambda3"),
    "mu1": ("dsc", "mu1"), "mu2": ("dsc", "mu2"),
    "h1": ("observer", "h1"), "h2": ("observer", "h2"),
    "host_period": ("periods", "host"), "ecu_period": ("periods", "ecu"),
}


def override_keys() -> list[str]:
    """Every key :meth:`ControlParams.with_overrides` accepts (short names and dotted fields)."""
    keys = list(_SHORT_KEYS)
    for sec, toml in _SECTION_TOML.items():
        keys += [f"{sec}.{k}" for k in _SECTION_KEYS[toml]]
    return keys


def resolve_override_key(key: str) -> tuple[str, str]:
    """``"Kd"`` -> ``("backstepping", "Kd")``, ``"cfc.P"``/``"cfc_P"`` -> ``("cfc", "P")``;
    :class:`~msk.core.errors.InputError` listing the valid keys otherwise."""
    if key in _SHORT_KEYS:
        return _SHORT_KEYS[key]
    norm = key.replace("adaptive.", "").replace("adaptive_", "")
    for sec, toml in sorted(_SECTION_TOML.items(), key=lambda kv: -len(kv[0])):
        for sep in (".", "_"):
            prefix = sec + sep
            if norm.startswith(prefix) and norm[len(prefix):] in _SECTION_KEYS[toml]:
                return sec, norm[len(prefix):]
    owners = [sec for sec, toml in _SECTION_TOML.items() if key in _SECTION_KEYS[toml]]
    if len(owners) > 1:
        raise InputError(f"override {key!r} is ambiguous: write {' or '.join(f'{o}.{key}' for o in owners)}")
    raise InputError(f"unknown control parameter {key!r}; valid: {', '.join(override_keys())}")


def parse_overrides(assignments: Iterable[str]) -> dict[str, str]:
    """``["Kd=10", "cfc.P=500"]`` (as typed after ``--set``) -> ``{"Kd": "10", "cfc.P": "500"}``."""
    out: dict[str, str] = {}
    for a in assignments:
        key, sep, value = a.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise InputError(f"bad override {a!r}: expected NAME=VALUE, e.g. Kd=10 or cfc.P=500")
        out[key.strip()] = value.strip()
    return out


def _parse_override_value(key: str, value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    if not isinstance(value, str):
        return value
    s = value.strip()
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_\-]*", s) and s not in ("inf", "nan", "true", "false"):
        return s  # a bare word: an observer mode, a spacing
    try:
        return tomllib.loads(f"v = {s}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    try:
        return [float(x) for x in s.strip("[]").split(",")] if "," in s else float(s)
    except ValueError:
        raise InputError(f"override {key}={value!r}: expected a number or a list of numbers") from None


def load_control_params(robot: Robot, path: str | Path | None = None,
                        overlays: Iterable[str | Path] = ()) -> ControlParams:
    """Load and validate a robot's control parameters.

    ``path`` defaults to ``control.toml`` next to the robot's robot.toml (a missing default file gives
    parameters with every section ``None``).  Each of ``overlays`` is a further TOML file deep-merged on
    top, table by table (a later ``bound`` replaces an earlier ``bound_fraction`` and vice versa), so a
    small gains file can change a few values.  Errors are :class:`~msk.core.errors.DataFileError` naming the
    file and the field.
    """
    ctx = _Context.of(robot)
    if path is None:
        p = robot.file("control.toml")
        raw: dict[str, Any] = _read_toml(p) if p.is_file() else {}
        src: Path | None = p if p.is_file() else None
    else:
        src = Path(path)
        if not src.is_file():
            raise InputError(f"control parameter file {str(src)!r} not found")
        raw = _read_toml(src)
    for ov in overlays:
        ovp = Path(ov)
        if not ovp.is_file():
            raise InputError(f"control parameter file {str(ovp)!r} not found")
        raw = _merge(raw, _read_toml(ovp))
    return _parse(raw, src, ctx, overridden=MappingProxyType({}))


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        from msk.core.checks import read_text_file

        return tomllib.loads(read_text_file(path))
    except tomllib.TOMLDecodeError as e:
        raise DataFileError(path, f"not valid TOML: {e}") from e
    except OSError as e:
        raise DataFileError(path, f"cannot read: {e}") from e


def _merge(base: dict[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in top.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
        if k == "bound":
            out.pop("bound_fraction", None)
        elif k == "bound_fraction":
            out.pop("bound", None)
    return out


class _Fields:
    """Typed, expanded access to the raw TOML, with errors naming file and field."""

    def __init__(self, path: Path | None, ctx: _Context, overridden: Mapping[str, Any],
                 created: frozenset[str]) -> None:
        self.path = path
        self.ctx = ctx
        self.overridden = overridden
        self.created = created

    def fail(self, fld: str, problem: str) -> InputError:
        if fld in self.overridden:
            return InputError(f"override {fld}={self.overridden[fld]!r}: {problem}")
        section = fld.rpartition(".")[0]
        if section in self.created:
            given = ", ".join(k for k in self.overridden if k.startswith(section + "."))
            return InputError(f"override {given}: [{section}] is not in "
                              f"{self.path or 'the control parameters'}, so the override must give all "
                              f"of it; {fld}: {problem}")
        if self.path is None:
            return InputError(f"control parameters of {self.ctx.robot_name}: {fld}: {problem}")
        return DataFileError(self.path, f"{fld}: {problem}")

    def unknown(self, kind: str, shown: str, name: str, valid: Iterable[str], **fmt: Any) -> InputError:
        """An unknown section, key, joint or muscle: the dotted key, the closest valid name, all of them."""
        msg = unknown_name(kind, shown, name, valid, **fmt)
        if self.path is None:
            return InputError(f"control parameters of {self.ctx.robot_name}: {msg}")
        return DataFileError(self.path, msg)

    def number(self, val: Any, fld: str, **checks: bool) -> float:
        return check_number(val, fld, self.fail, **checks)

    def per_dof(self, val: Any, fld: str, **checks: bool) -> Array:
        """Scalar, list of nv, or table by joint name -> (nv,)."""
        n = self.ctx.nv
        if isinstance(val, dict):
            out = np.full(n, np.nan)
            names = [j[0] for j in self.ctx.joints]
            for key in val:
                if key not in names:
                    raise self.unknown("joint", f"{fld}.{key}", key, names)
            for name, iv, nvj, _ in self.ctx.joints:
                if name not in val:
                    raise self.fail(fld, f"missing joint {name!r} (a table must give every joint: "
                                         f"{', '.join(names)})")
                out[iv:iv + nvj] = self._vector(val[name], nvj, f"{fld}.{name}", "entries", **checks)
            return _ro(out)
        return _ro(self._vector(val, n, fld, f"entries (one per velocity component, nv = {n})", **checks))

    def per_muscle(self, val: Any, fld: str, **checks: bool) -> Array:
        """Scalar, list of m, or table by muscle name -> (m,)."""
        names = self.ctx.muscles
        if isinstance(val, dict):
            for key in val:
                if key not in names:
                    raise self.unknown("muscle", f"{fld}.{key}", key, names)
            missing = [n for n in names if n not in val]
            if missing:
                raise self.fail(fld, f"missing muscle(s) {', '.join(missing)} "
                                     "(a table must give every muscle)")
            return _ro([self.number(val[n], f"{fld}.{n}", **checks) for n in names])
        what = f"entries (one per muscle, m = {len(names)})"
        return _ro(self._vector(val, len(names), fld, what, **checks))

    def _vector(self, val: Any, n: int, fld: str, what: str, **checks: bool) -> Array:
        if isinstance(val, list):
            if len(val) != n:
                raise self.fail(fld, f"expected a number or a list of {n} {what}, got {len(val)} entries")
            return np.array([self.number(x, f"{fld}[{i}]", **checks) for i, x in enumerate(val)])
        return np.full(n, self.number(val, fld, **checks))

    def pair(self, val: Any, fld: str) -> tuple[float, float]:
        if not isinstance(val, list) or len(val) != 2:
            raise self.fail(fld, f"expected [lower, upper], got {val!r}")
        lo, hi = (self.number(x, f"{fld}[{i}]") for i, x in enumerate(val))
        if not lo < hi:
            raise self.fail(fld, f"expected lower < upper, got [{lo}, {hi}]")
        return lo, hi

    def table(self, raw: Mapping[str, Any], toml: str) -> dict[str, Any] | None:
        tab: Any = raw
        for part in toml.split("."):
            if not isinstance(tab, Mapping) or part not in tab:
                return None
            tab = tab[part]
        if not isinstance(tab, dict):
            raise self.fail(toml, f"expected a table, got {type(tab).__name__}")
        unknown = sorted(set(tab) - set(_SECTION_KEYS[toml]))
        if unknown:
            raise self.unknown("key", f"{toml}.{unknown[0]}", unknown[0], _SECTION_KEYS[toml])
        return tab

    def need(self, tab: Mapping[str, Any], toml: str, key: str) -> Any:
        if key not in tab:
            raise self.fail(f"{toml}.{key}", "missing required field")
        return tab[key]


def _parse(raw: Mapping[str, Any], path: Path | None, ctx: _Context,
           overridden: Mapping[str, Any], created: frozenset[str] = frozenset()) -> ControlParams:
    r = _Fields(path, ctx, overridden, created)
    for key in raw:
        if key not in SECTIONS:
            kind = "section" if isinstance(raw[key], dict) else "top-level key"
            raise r.unknown(kind, f"[{key}]" if kind == "section" else key, key, SECTIONS, brackets=True)
    if "adaptive" in raw:
        ad = raw["adaptive"]
        if not isinstance(ad, dict):
            raise r.fail("adaptive", "expected a table")
        for key in sorted(set(ad) - set(_ADAPTIVE)):
            raise r.unknown("section", f"[adaptive.{key}]", key, _ADAPTIVE, prefix="adaptive.", brackets=True)

    # periods
    per = r.table(raw, "periods") or {}
    host = r.number(per.get("host", DEFAULT_HOST_PERIOD), "periods.host", positive=True)
    ecu = r.number(per.get("ecu", DEFAULT_ECU_PERIOD), "periods.ecu", positive=True)
    ratio = host / ecu
    if ecu > host or abs(ratio - round(ratio)) > 1e-6:
        raise r.fail("periods.ecu", f"the host period ({host} s) must be an integer multiple of the ECU "
                                    f"period ({ecu} s)")

    def pd(toml: str) -> PDGains | None:
        tab = r.table(raw, toml)
        if tab is None:
            return None
        return PDGains(P=r.per_dof(r.need(tab, toml, "P"), f"{toml}.P", positive=True),
                       D=r.per_dof(r.need(tab, toml, "D"), f"{toml}.D", positive=True))

    backstepping = None
    bs = r.table(raw, "backstepping")
    if bs is not None:
        def gain(key: str, per: Any) -> Array:
            return per(r.need(bs, "backstepping", key), f"backstepping.{key}", positive=True)

        backstepping = BacksteppingGains(Kd=gain("Kd", r.per_dof), Lambda1=gain("Lambda1", r.per_dof),
                                         Lambda2=gain("Lambda2", r.per_muscle),
                                         Lambda3=gain("Lambda3", r.per_muscle))
    dsc = None
    dt = r.table(raw, "dsc")
    if dt is not None:
        dsc = DscParams(mu1=r.per_muscle(r.need(dt, "dsc", "mu1"), "dsc.mu1", positive=True),
                        mu2=r.per_muscle(r.need(dt, "dsc", "mu2"), "dsc.mu2", positive=True))

    cmv = None
    ct = r.table(raw, "cmv")
    if ct is not None:
        cmv = CmvGains(P=r.per_dof(r.need(ct, "cmv", "P"), "cmv.P", positive=True))
    col = r.table(raw, "collect") or {}
    collect = CollectSettings(
        force_omega=r.number(col.get("force_omega", DEFAULT_COLLECT_OMEGA), "collect.force_omega", positive=True),
        hand_speed=r.number(col.get("hand_speed", DEFAULT_HAND_SPEED), "collect.hand_speed", positive=True))
    fdt = r.table(raw, "force_distribution") or {}
    solver = fdt.get("solver", DEFAULT_FORCE_SOLVER)
    if solver not in FORCE_SOLVERS:
        raise r.fail("force_distribution.solver", f"expected one of {', '.join(FORCE_SOLVERS)}, got {solver!r}")
    warm = fdt.get("warm_start", False)
    if not isinstance(warm, bool):
        raise r.fail("force_distribution.warm_start", f"expected true or false, got {warm!r}")
    force_distribution = ForceDistributionSettings(solver=solver, warm_start=warm)

    return ControlParams(
        path=path, robot=ctx.robot_name, nv=ctx.nv, m=len(ctx.muscles), host_period=host, ecu_period=ecu,
        trajectory=pd("trajectory"), cfc=pd("cfc"), backstepping=backstepping, dsc=dsc,
        joint_friction=_joint_friction(r, raw), muscle_friction=_muscle_friction(r, raw),
        observer=_observer(r, raw), cmv=cmv, force_control=_force_control(r, raw), collect=collect,
        force_distribution=force_distribution,
        overrides=overridden, _raw=MappingProxyType(copy.deepcopy(dict(raw))), _ctx=ctx, _created=created,
    )


def _force_control(r: _Fields, raw: Mapping[str, Any]) -> Mapping[str, ForceControlSettings]:
    """``[force_control]`` per muscle (robot.toml order).  Precedence: ``[force_control.muscles.NAME]`` >
    ``[force_control.actuators.NAME]`` > ``[force_control]`` > :data:`BUILTIN_FORCE_CONTROL`."""
    toml = "force_control"
    fc = raw.get(toml, {})
    if not isinstance(fc, dict):
        raise r.fail(toml, "expected a table")
    base = dict(BUILTIN_FORCE_CONTROL)
    base.update(_force_values(r, {k: v for k, v in fc.items() if k not in ("actuators", "muscles")}, toml,
                              (*BUILTIN_FORCE_CONTROL, "actuators", "muscles")))
    per: dict[str, dict[str, dict[str, float]]] = {}
    for sub, names in (("actuators", r.ctx.actuators), ("muscles", r.ctx.muscles)):
        tab = fc.get(sub, {})
        if not isinstance(tab, dict):
            raise r.fail(f"{toml}.{sub}", "expected a table of tables, [force_control.{sub}.NAME]")
        for name in tab:
            if name not in names:
                kind = sub[:-1]
                raise r.unknown(kind, f"{toml}.{sub}.{name}", name, names)
        per[sub] = {name: _force_values(r, t, f"{toml}.{sub}.{name}", tuple(BUILTIN_FORCE_CONTROL))
                    for name, t in tab.items()}
    out: dict[str, ForceControlSettings] = {}
    for name, act in zip(r.ctx.muscles, r.ctx.muscle_actuators, strict=True):
        s = dict(base)
        s.update(per["actuators"].get(act, {}))
        s.update(per["muscles"].get(name, {}))
        out[name] = ForceControlSettings(**s)  # type: ignore[arg-type]
    return MappingProxyType(out)


def _force_values(r: _Fields, tab: Any, where: str, valid: tuple[str, ...]) -> dict[str, float]:
    if not isinstance(tab, dict):
        raise r.fail(where, "expected a table")
    out: dict[str, float] = {}
    for key, val in tab.items():
        if key not in BUILTIN_FORCE_CONTROL:
            raise r.unknown("key", f"{where}.{key}", key, valid)
        out[key] = r.number(val, f"{where}.{key}", **{_FORCE_CONTROL_RANGE[key]: True})
    return out


def _centres_spacing(r: _Fields, tab: Mapping[str, Any], toml: str, n_default: int,
                     spacing_default: str) -> tuple[int, str]:
    centres = tab.get("centres", n_default)
    if isinstance(centres, bool) or not isinstance(centres, int) or centres < 2:
        raise r.fail(f"{toml}.centres", f"expected an integer >= 2, got {centres!r}")
    spacing = tab.get("spacing", spacing_default)
    if spacing not in ("log", "linear"):
        raise r.fail(f"{toml}.spacing", f"expected log or linear, got {spacing!r}")
    return centres, spacing


def _joint_friction(r: _Fields, raw: Mapping[str, Any]) -> AdaptiveFrictionParams | None:
    toml = "adaptive.joint_friction"
    tab = r.table(raw, toml)
    if tab is None:
        return None
    n = r.ctx.nv
    lo, hi = r.pair(r.need(tab, toml, "bound"), f"{toml}.bound")
    vr = r.per_dof(tab.get("input_range", DEFAULT_VELOCITY_RANGE), f"{toml}.input_range", positive=True)
    centres, spacing = _centres_spacing(r, tab, toml, DEFAULT_JOINT_CENTRES, "log")
    return AdaptiveFrictionParams(
        kind="joint_friction",
        gamma=r.per_dof(r.need(tab, toml, "gamma"), f"{toml}.gamma", nonzero=True),
        sigma=r.per_dof(r.need(tab, toml, "sigma"), f"{toml}.sigma", nonneg=True),
        lower=_ro(np.full(n, lo)), upper=_ro(np.full(n, hi)),
        input_lower=_ro(-vr), input_upper=_ro(vr), centres=centres, spacing=spacing,
    )


def _muscle_friction(r: _Fields, raw: Mapping[str, Any]) -> AdaptiveFrictionParams | None:
    toml = "adaptive.muscle_friction"
    tab = r.table(raw, toml)
    if tab is None:
        return None
    fmax = np.array(r.ctx.force_max)
    if "bound" in tab and "bound_fraction" in tab:
        raise r.fail(f"{toml}.bound_fraction",
                     "give either bound [N] or bound_fraction (of force_max), not both")
    if "bound" in tab:
        lo, hi = r.pair(tab["bound"], f"{toml}.bound")
        lower, upper = np.full(fmax.shape, lo), np.full(fmax.shape, hi)
    elif "bound_fraction" in tab:
        lo, hi = r.pair(tab["bound_fraction"], f"{toml}.bound_fraction")
        lower, upper = lo * fmax, hi * fmax
    else:
        raise r.fail(f"{toml}.bound", "missing required field (or give bound_fraction of force_max)")
    if "input_range" in tab:
        ilo, ihi = r.pair(tab["input_range"], f"{toml}.input_range")
        in_lo, in_hi = np.full(fmax.shape, ilo), np.full(fmax.shape, ihi)
    else:
        in_lo, in_hi = np.zeros(fmax.shape), fmax.copy()
    centres, spacing = _centres_spacing(r, tab, toml, DEFAULT_MUSCLE_CENTRES, "linear")
    inp = tab.get("input", "length-rate")
    if inp not in ("force", "length-rate"):
        raise r.fail(f"{toml}.input", f"expected force or length-rate, got {inp!r}")
    extra = {}
    for key, default in (("mu_max", 0.6), ("rate_range", 0.02), ("rate_gamma", 5.0)):
        extra[key] = r.number(tab.get(key, default), f"{toml}.{key}", positive=True)
    return AdaptiveFrictionParams(
        input=inp, **extra,
        kind="muscle_friction",
        gamma=r.per_muscle(r.need(tab, toml, "gamma"), f"{toml}.gamma", nonzero=True),
        sigma=r.per_muscle(r.need(tab, toml, "sigma"), f"{toml}.sigma", nonneg=True),
        lower=_ro(lower), upper=_ro(upper), input_lower=_ro(in_lo), input_upper=_ro(in_hi),
        centres=centres, spacing=spacing,
    )


def _observer(r: _Fields, raw: Mapping[str, Any]) -> ObserverParams | None:
    toml = "observer"
    tab = r.table(raw, toml)
    if tab is None:
        return None
    names = [j[0] for j in r.ctx.joints]
    joints = r.need(tab, toml, "joints")
    if isinstance(joints, str):
        joints = [joints]
    if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
        raise r.fail(f"{toml}.joints", f"expected a list of joint names, got {joints!r}")
    for j in joints:
        if j not in names:
            raise r.fail(f"{toml}.joints", f"unknown joint {j!r}; the robot has {', '.join(names)}")
    if len(set(joints)) != len(joints):
        raise r.fail(f"{toml}.joints", "a joint is listed twice")
    mode = tab.get("mode", "predict")
    if mode not in OBSERVER_MODES:
        raise r.fail(f"{toml}.mode", f"expected one of {', '.join(OBSERVER_MODES)}, got {mode!r}")
    latency: dict[str, float] = {j: float(r.ctx.sensor_latency.get(j, 0.0)) for j in joints}
    if "latency" in tab:
        lat = tab["latency"]
        if isinstance(lat, dict):
            for j, x in lat.items():
                if j not in joints:
                    raise r.unknown("observed joint", f"{toml}.latency.{j}", j, joints)
                latency[j] = r.number(x, f"{toml}.latency.{j}", nonneg=True)
        else:
            x = r.number(lat, f"{toml}.latency", nonneg=True)
            latency = {j: x for j in joints}
    return ObserverParams(
        h1=r.per_dof(r.need(tab, toml, "h1"), f"{toml}.h1", positive=True),
        h2=r.per_dof(r.need(tab, toml, "h2"), f"{toml}.h2", positive=True),
        joints=tuple(joints), mode=mode, latency=MappingProxyType(latency),
    )


def per_dof_array(value: Any, robot: Robot, fld: str, path: str | Path | None = None, *,
                  positive: bool = False) -> Array:
    """Expand a per-DoF parameter (a scalar, a list of nv, or a table by joint name) to (nv,), with the
    rules and error messages of control.toml (``path``: the file to name in errors)."""
    r = _Fields(Path(path) if path is not None else None, _Context.of(robot), MappingProxyType({}),
                frozenset())
    return r.per_dof(value, fld, positive=positive)
