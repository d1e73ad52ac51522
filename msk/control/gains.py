"""The low-level gains file (``msk tune-force -o gains.toml``), the robot defaults and the ECU C header.

* :func:`force_control_settings` reads a robot's defaults from ``control.toml`` ``[force_control]``
  (top-level keys, then ``[force_control.actuators.NAME]`` and ``[force_control.muscles.NAME]`` overrides);
* :func:`design_robot` designs every (or some) muscle(s) with those defaults and optional overrides;
* :func:`default_gains` is that design as a :class:`GainSet` -- what ``msk tune-force --robot R -o FILE``
  writes and what the simulator uses when it is given no gains file;
* :func:`write_gains` / :func:`load_gains` write and read the TOML file (schema ``gains/1``);
* :func:`write_c_header` emits the per-muscle gains for ECU firmware;
* :func:`designs_document` is the JSON document of ``msk tune-force --json``.

ECU laws the gains are for (``x = (i_A, theta_dot, f)``, clamp to ``+-voltage_limit``, hold for one period):

* force, state feedback: ``v_A = -k . x + V f_ref``;
* force, PD baseline: ``v_A = pd_kp (f_ref - f) - pd_kd (f[n] - f[n-1]) / period + pd_ff f_ref``;
* actuator position PD: ``v_A = position_kp (theta_ref - theta) - position_kd theta_dot + position_ff f``.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core.arrays import readonly as _ro
from msk.core.errors import DataFileError, InputError, RobotDescriptionError
from msk.ecu.gainset import GainSet, MuscleGains, ecu_gains
from msk.model.robot import Muscle, Robot, load_robot

Array = NDArray[np.float64]

#: Schema of the gains file.
SCHEMA = "gains/1"
#: Used when control.toml has no [periods] ecu [s].
DEFAULT_PERIOD = 1e-3

#: Built-in defaults, used for keys that control.toml's [force_control] does not set.
BUILTIN_SETTINGS: dict[str, float | None] = {
    "zeta": 1.0,
    "omega": 12.0,
    "pole3": -3000.0,
    "operating_force": None,
    "pd_derivative_time": 0.002,
    "pd_kp": None,
    "position_zeta": 1.0,
    "position_omega": 100.0,
}
_KEY_HELP = {
    "zeta": "damping ratio of the complex pair [-]",
    "omega": "natural frequency of the complex pair [rad/s]",
    "pole3": "s-plane location of the real third pole [rad/s], negative",
    "operating_force": "linearisation force for a progressive spring [N]",
    "pd_derivative_time": "PD baseline kd/kp [s]",
    "pd_kp": "PD baseline kp [V/N] (default: tuned to the state-feedback design's peak voltage)",
    "position_zeta": "actuator position PD damping ratio [-]",
    "position_omega": "actuator position PD natural frequency [rad/s]",
}


# ---------------------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class ForceControlSettings:
    """One muscle's design settings (see :data:`BUILTIN_SETTINGS`; units as in control.toml)."""

    zeta: float
    omega: float
    pole3: float
    operating_force: float | None
    pd_derivative_time: float
    pd_kp: float | None
    position_zeta: float
    position_omega: float


def _control_toml(robot: Robot, control: str | Path | None = None) -> tuple[Path, dict[str, Any]]:
    if control is None:
        path = robot.file("control.toml")
        if not path.is_file():
            return path, {}
    else:
        path = Path(control)
        if not path.is_file():
            raise InputError(f"control file {str(path)!r} not found")
    try:
        return path, tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise RobotDescriptionError(path, None, f"not valid TOML: {e}") from e


def ecu_period(robot: Robot, control: str | Path | None = None) -> float:
    """The robot's ECU period [s]: control.toml ``[periods] ecu``, else :data:`DEFAULT_PERIOD`.
    ``control`` is another control file to read instead of the robot's control.toml."""
    path, raw = _control_toml(robot, control)
    val = raw.get("periods", {}).get("ecu", DEFAULT_PERIOD)
    if isinstance(val, bool) or not isinstance(val, int | float) or not val > 0:
        raise RobotDescriptionError(path, "periods.ecu", f"must be a positive number of seconds, got {val!r}")
    return float(val)


def _read_overrides(path: Path, table: Any, where: str) -> dict[str, float]:
    if not isinstance(table, dict):
        raise RobotDescriptionError(path, where, "expected a table")
    out: dict[str, float] = {}
    for key, val in table.items():
        if key not in BUILTIN_SETTINGS:
            raise RobotDescriptionError(path, f"{where}.{key}", "unknown key; valid: " + ", ".join(
                f"{k} ({h})" for k, h in _KEY_HELP.items()))
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise RobotDescriptionError(path, f"{where}.{key}", f"expected a finite number, got {val!r}")
        out[key] = float(val)
    return out


def force_control_settings(robot: Robot,
                           control: str | Path | None = None) -> dict[str, ForceControlSettings]:
    """Per-muscle design settings from control.toml ``[force_control]`` (robot.toml order of muscles);
    ``control`` is another control file to read instead (e.g. ``robots/anthrob/control_shoulder.toml``).

    Precedence: ``[force_control.muscles.NAME]`` > ``[force_control.actuators.NAME]`` > ``[force_control]``
    > :data:`BUILTIN_SETTINGS`.  Malformed entries raise :class:`RobotDescriptionError` naming the field.
    """
    path, raw = _control_toml(robot, control)
    fc = raw.get("force_control", {})
    if not isinstance(fc, dict):
        raise RobotDescriptionError(path, "force_control", "expected a table")
    top = {k: v for k, v in fc.items() if k not in ("actuators", "muscles")}
    base = dict(BUILTIN_SETTINGS)
    base.update(_read_overrides(path, top, "force_control"))
    per_act = fc.get("actuators", {})
    per_mus = fc.get("muscles", {})
    for name in per_act:
        if name not in robot.actuators:
            raise RobotDescriptionError(path, f"force_control.actuators.{name}", "unknown actuator; "
                                        f"robot.toml defines {', '.join(robot.actuators)}")
    for name in per_mus:
        if name not in robot.muscle_names:
            raise RobotDescriptionError(path, f"force_control.muscles.{name}", "unknown muscle; robot.toml "
                                        f"defines {', '.join(robot.muscle_names)}")
    out: dict[str, ForceControlSettings] = {}
    for m in robot.muscles:
        s = dict(base)
        if m.actuator.name in per_act:
            where = f"force_control.actuators.{m.actuator.name}"
            s.update(_read_overrides(path, per_act[m.actuator.name], where))
        if m.name in per_mus:
            s.update(_read_overrides(path, per_mus[m.name], f"force_control.muscles.{m.name}"))
        out[m.name] = ForceControlSettings(**s)  # type: ignore[arg-type]
    return out


def muscle_gains(design: Any, muscle: Muscle) -> MuscleGains:
    """The :class:`MuscleGains` of a solved :class:`~msk.control.force_design.ForceDesign`."""
    sf = design.state_feedback
    p = design.poles_spec
    return MuscleGains(name=design.name, k=_ro(sf.k), V=float(sf.V), pd_kp=design.pd.kp, pd_kd=design.pd.kd,
                       pd_ff=design.pd.ff, position_kp=design.position.kp, position_kd=design.position.kd,
                       position_ff=design.position.ff, voltage_limit=float(muscle.actuator.voltage_limit),
                       zeta=p.zeta, omega=p.omega, pole3=p.pole3, poles=_ro(sf.poles, complex),
                       poles_discrete=_ro(sf.poles_discrete, complex),
                       operating_force=design.model.operating_force, stiffness=design.model.stiffness)


def design_robot(robot: Robot | str | Path, muscles: list[str] | None = None, *, period: float | None = None,
                 zeta: float | None = None, omega: float | None = None, pole3: float | None = None,
                 operating_force: float | None = None, steps: bool = True,
                 control: str | Path | None = None, pd_kp: float | None = None) -> list[Any]:
    """Design the force controllers of ``muscles`` (default: all, robot.toml order) of ``robot``.

    Settings come from :func:`force_control_settings`; any keyword given here overrides them for every
    designed muscle.  ``period`` [s] defaults to :func:`ecu_period`; ``control`` is a control file to read
    instead of the robot's control.toml.  ``steps`` simulates the step responses of Fig. 5.3 (and checks the
    saturation warning); without it only what the gains need is simulated.  Returns the list of
    :class:`~msk.control.force_design.ForceDesign`.  Raises :class:`InputError` for an unknown muscle and
    :class:`~msk.core.errors.DesignError` for an infeasible design.
    """
    from msk.control.force_design import PoleSpec, build_force_design, solve_force_design

    r = robot if isinstance(robot, Robot) else load_robot(robot)
    names = list(muscles) if muscles else r.muscle_names
    unknown = [n for n in names if n not in r.muscle_names]
    if unknown:
        raise InputError(f"unknown muscle {unknown[0]!r} for robot {r.name}; valid: "
                         f"{', '.join(r.muscle_names)}")
    names = [n for n in r.muscle_names if n in names]  # robot.toml order
    T = ecu_period(r, control) if period is None else float(period)
    settings = force_control_settings(r, control)
    designs = []
    for name in names:
        s = settings[name]
        over = {k: v for k, v in (("zeta", zeta), ("omega", omega), ("pole3", pole3),
                                  ("operating_force", operating_force), ("pd_kp", pd_kp)) if v is not None}
        s = replace(s, **over)
        m = r.muscle(name)
        problem = build_force_design(m, T, PoleSpec(s.zeta, s.omega, s.pole3),
                                     operating_force=s.operating_force, pd_kd_ratio=s.pd_derivative_time,
                                     pd_kp=s.pd_kp, position_zeta=s.position_zeta,
                                     position_omega=s.position_omega, steps=steps)
        designs.append(solve_force_design(problem))
    return designs


def gain_set(robot: Robot, designs: list[Any], source: str = "") -> GainSet:
    """A :class:`GainSet` from solved designs (robot.toml order)."""
    if not designs:
        raise InputError("no designs to make a gain set from")
    order = {n: i for i, n in enumerate(robot.muscle_names)}
    ds = sorted(designs, key=lambda d: order[d.name])
    return GainSet(robot=robot.name, period=float(ds[0].period),
                   muscles=tuple(muscle_gains(d, robot.muscle(d.name)) for d in ds), source=source)


def default_gains(robot: Robot | str | Path, control: str | Path | None = None) -> GainSet:
    """The gains designed from the robot's control.toml defaults (or those of the control file ``control``),
    for every muscle: what ``msk tune-force --robot R -o FILE`` writes, and the simulator's gains when it
    is given no gains file."""
    r = robot if isinstance(robot, Robot) else load_robot(robot)
    src = control if control is not None else r.file("control.toml")
    return gain_set(r, design_robot(r, steps=False, control=control), source=f"defaults of {src}")


def default_ecu_gains(robot: Robot, control: str | Path | None = None) -> NDArray[np.float64]:
    """The (m x G) ECU gain array of :func:`default_gains` (:func:`msk.ecu.gainset.ecu_gains`)."""
    return ecu_gains(robot, default_gains(robot, control))


# ------------------------------------------------------------------------------------------------- TOML
def _tv(v: Any) -> str:
    """A TOML value (numbers at full precision, strings JSON-quoted, lists and inline tables)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_tv(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_tv(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _pairs(poles: Any) -> list[list[float]]:
    return [[float(np.real(p)), float(np.imag(p))] for p in poles]


def gains_toml(gains: GainSet, robot: Robot, designs: list[Any] | None = None) -> str:
    """The text of a gains file (schema :data:`SCHEMA`); step figures are added when ``designs`` are given."""
    from msk import __version__

    by_name = {d.name: d for d in designs or []}
    lines = [
        "# Low-level ECU gains written by `msk tune-force` (thesis Section 5.1). Schema gains/1.",
        "# Laws (x = (i_A, theta_dot, f); clamp to +-voltage_limit; hold for one period):",
        "#   force, state feedback:  v_A = -k . x + V f_ref",
        "#   force, PD baseline:     v_A = pd.kp (f_ref - f) - pd.kd (f[n] - f[n-1]) / period + pd.ff f_ref",
        "#   actuator position PD:   v_A = position.kp (theta_ref - theta) - position.kd theta_dot",
        "#                                 + position.ff f",
        "# Units: k = [V/A, V s/rad, V/N], V/pd.kp/pd.ff/position.ff [V/N], pd.kd [V s/N],",
        "#        position.kp [V/rad], position.kd [V s/rad], poles [rad/s] as [re, im], period [s].",
        f"schema = {_tv(SCHEMA)}",
        f"robot = {_tv(gains.robot)}",
        f"period = {_tv(gains.period)}",
        f"created = {_tv(datetime.now(UTC).isoformat(timespec='seconds'))}",
        f"msk_version = {_tv(__version__)}",
        f"convention = {_tv('v_A = -k . (i_A, theta_dot, f) + V f_ref')}",
    ]
    for g in gains.muscles:
        m = robot.muscle(g.name)
        lines += [
            "",
            "[[muscles]]",
            f"name = {_tv(g.name)}",
            f"actuator = {_tv(m.actuator.name)}",
            f"ecu = {_tv({'node': m.ecu_node, 'channel': m.ecu_channel})}",
            f"voltage_limit = {_tv(g.voltage_limit)}",
            f"zeta = {_tv(g.zeta)}",
            f"omega = {_tv(g.omega)}",
            f"pole3 = {_tv(g.pole3)}",
            f"operating_force = {_tv(g.operating_force)}",
            f"stiffness = {_tv(g.stiffness)}",
            f"k = {_tv(list(g.k))}",
            f"V = {_tv(g.V)}",
            f"poles = {_tv(_pairs(g.poles))}",
            f"poles_discrete = {_tv(_pairs(g.poles_discrete))}",
            f"pd = {_tv({'kp': g.pd_kp, 'kd': g.pd_kd, 'ff': g.pd_ff})}",
            f"position = {_tv({'kp': g.position_kp, 'kd': g.position_kd, 'ff': g.position_ff})}",
        ]
        d = by_name.get(g.name)
        if d is not None and d.steps:
            for key, label in (("large", "step"), ("small", "step_small")):
                lines.append(f"{label} = {_tv(_figures(d.steps[key]))}")
                lines.append(f"pd_{label} = {_tv(_figures(d.pd_steps[key]))}")
    return "\n".join(lines) + "\n"


def write_gains(path: str | Path, gains: GainSet, robot: Robot, designs: list[Any] | None = None) -> Path:
    """Write a gains file (see :func:`gains_toml`); returns its path."""
    p = Path(path)
    try:
        p.write_text(gains_toml(gains, robot, designs))
    except OSError as e:
        raise InputError(f"cannot write the gains file {p}: {e.strerror or e}") from e
    return p


def _num(path: Path, tab: dict[str, Any], key: str, where: str) -> float:
    if key not in tab:
        raise DataFileError(path, f"{where}: missing {key!r}")
    v = tab[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise DataFileError(path, f"{where}.{key}: expected a finite number, got {v!r}")
    return float(v)


def _opt_num(path: Path, tab: dict[str, Any], key: str, where: str, default: float = math.nan) -> float:
    """An optional (informational) number: ``default`` when missing."""
    return _num(path, tab, key, where) if key in tab else float(default)


def _complex_list(path: Path, tab: dict[str, Any], key: str, where: str) -> NDArray[np.complex128]:
    v = tab.get(key, [])
    try:
        return _ro([complex(float(re), float(im)) for re, im in v], complex)
    except (TypeError, ValueError) as e:
        raise DataFileError(path, f"{where}.{key}: expected a list of [re, im] pairs") from e


def load_gains(path: str | Path, robot: Robot | str | Path) -> GainSet:
    """Read a gains file written by ``msk tune-force -o`` for ``robot`` (a Robot, name or robot.toml path).

    The file must have schema :data:`SCHEMA`, be for this robot and hold every muscle (any order; the result
    is in robot.toml order).  Problems raise :class:`DataFileError` naming the file, the entry and the fix.
    """
    p = Path(path)
    r = robot if isinstance(robot, Robot) else load_robot(robot)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError as e:
        raise DataFileError(p, "gains file not found (write one with `msk tune-force --robot "
                               f"{r.name} -o {p}`)") from e
    except OSError as e:
        raise DataFileError(p, f"cannot read: {e.strerror or e}") from e
    except tomllib.TOMLDecodeError as e:
        raise DataFileError(p, f"not valid TOML: {e}") from e
    schema = raw.get("schema")
    if schema != SCHEMA:
        raise DataFileError(p, f"schema is {schema!r}, expected {SCHEMA!r} (a gains file of "
                               "`msk tune-force`)")
    if raw.get("robot") != r.name:
        raise DataFileError(p, f"the gains are for robot {raw.get('robot')!r}, not {r.name!r}; run "
                               f"`msk tune-force --robot {r.name} -o {p}`")
    period = _num(p, raw, "period", "period")
    if period <= 0:
        raise DataFileError(p, f"period must be positive, got {period}")
    entries = raw.get("muscles")
    if not isinstance(entries, list):
        raise DataFileError(p, "no [[muscles]] entries")
    found: dict[str, MuscleGains] = {}
    for i, entry in enumerate(entries):
        where = f"muscles[{i}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise DataFileError(p, f"{where}: expected a table with a name")
        name = entry["name"]
        where = f"muscles[{i}] ({name})"
        if name not in r.muscle_names:
            raise DataFileError(p, f"{where}: robot {r.name} has no such muscle; it has "
                                   f"{', '.join(r.muscle_names)}")
        if name in found:
            raise DataFileError(p, f"{where}: duplicate entry")
        k = entry.get("k")
        if (not isinstance(k, list) or len(k) != 3 or any(
                isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) for x in k)):
            raise DataFileError(p, f"{where}.k: expected 3 finite numbers, got {k!r}")
        pd_t = entry.get("pd", {})
        pos_t = entry.get("position", {})
        if not isinstance(pd_t, dict) or not isinstance(pos_t, dict):
            raise DataFileError(p, f"{where}: pd and position must be tables")
        m = r.muscle(name)
        found[name] = MuscleGains(
            name=name, k=_ro([float(x) for x in k]), V=_num(p, entry, "V", where),
            pd_kp=_num(p, pd_t, "kp", f"{where}.pd"), pd_kd=_num(p, pd_t, "kd", f"{where}.pd"),
            pd_ff=_num(p, pd_t, "ff", f"{where}.pd"),
            position_kp=_num(p, pos_t, "kp", f"{where}.position"),
            position_kd=_num(p, pos_t, "kd", f"{where}.position"),
            position_ff=_num(p, pos_t, "ff", f"{where}.position"),
            voltage_limit=_opt_num(p, entry, "voltage_limit", where, m.actuator.voltage_limit),
            zeta=_opt_num(p, entry, "zeta", where), omega=_opt_num(p, entry, "omega", where),
            pole3=_opt_num(p, entry, "pole3", where), poles=_complex_list(p, entry, "poles", where),
            poles_discrete=_complex_list(p, entry, "poles_discrete", where),
            operating_force=_opt_num(p, entry, "operating_force", where),
            stiffness=_opt_num(p, entry, "stiffness", where))
    missing = [n for n in r.muscle_names if n not in found]
    if missing:
        raise DataFileError(p, f"no gains for muscle(s) {', '.join(missing)}; write a complete file with "
                               f"`msk tune-force --robot {r.name} -o {p}` (without --muscle)")
    return GainSet(robot=r.name, period=period, muscles=tuple(found[n] for n in r.muscle_names),
                   source=str(p))


# -------------------------------------------------------------------------------------------- C header
def _c_float(x: float) -> str:
    s = f"{float(x):.9g}"
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + "f"


def c_header(gains: GainSet, robot: Robot) -> str:
    """A C header with the per-muscle gains, indexed like robot.toml and addressed by ECU node/channel."""
    guard = "MSK_FORCE_GAINS_H"
    lines = [
        f"/* Low-level ECU gains for robot \"{gains.robot}\", written by `msk tune-force` (schema {SCHEMA}).",
        " * Laws (x = (i_A, theta_dot, f); clamp |v_A| to voltage_limit; hold for one period):",
        " *   state feedback: v_A = -(k[0] i_A + k[1] theta_dot + k[2] f) + V f_ref",
        " *   PD force:       v_A = pd_kp (f_ref - f) - pd_kd (f[n] - f[n-1]) / MSK_ECU_PERIOD + pd_ff f_ref",
        " *   position PD:    v_A = pos_kp (theta_ref - theta) - pos_kd theta_dot + pos_ff f",
        " * Units: SI (A, rad, rad/s, N, V, s). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define MSK_ECU_PERIOD {_c_float(gains.period)}",
        f"#define MSK_NUM_MUSCLES {len(gains.muscles)}",
        "",
        "typedef struct {",
        "    const char *name;",
        "    unsigned char node;     /* CAN node of the ECU */",
        "    unsigned char channel;  /* motor channel on that ECU (0 or 1) */",
        "    float k[3];             /* state feedback [V/A, V s/rad, V/N] */",
        "    float V;                /* pre-filter [V/N] */",
        "    float pd_kp, pd_kd, pd_ff;     /* [V/N], [V s/N], [V/N] */",
        "    float pos_kp, pos_kd, pos_ff;  /* [V/rad], [V s/rad], [V/N] */",
        "    float voltage_limit;    /* [V] */",
        "} msk_muscle_gains_t;",
        "",
        "static const msk_muscle_gains_t MSK_MUSCLE_GAINS[MSK_NUM_MUSCLES] = {",
    ]
    for g in gains.muscles:
        m = robot.muscle(g.name)
        k = ", ".join(_c_float(x) for x in g.k)
        lines.append(f"    {{\"{g.name}\", {m.ecu_node}, {m.ecu_channel}, {{{k}}}, {_c_float(g.V)}, "
                     f"{_c_float(g.pd_kp)}, {_c_float(g.pd_kd)}, {_c_float(g.pd_ff)}, "
                     f"{_c_float(g.position_kp)}, {_c_float(g.position_kd)}, {_c_float(g.position_ff)}, "
                     f"{_c_float(g.voltage_limit)}}},")
    lines += ["};", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def write_c_header(path: str | Path, gains: GainSet, robot: Robot) -> Path:
    """Write :func:`c_header` to ``path``."""
    p = Path(path)
    try:
        p.write_text(c_header(gains, robot))
    except OSError as e:
        raise InputError(f"cannot write the C header {p}: {e.strerror or e}") from e
    return p


# ------------------------------------------------------------------------------------------------- JSON
def _figures(resp: Any) -> dict[str, float]:
    return resp.figures.as_dict()


def design_dict(design: Any) -> dict[str, Any]:
    """One muscle's entry of the ``--json`` document (matrices as nested lists, poles as [re, im])."""
    sf = design.state_feedback
    m = design.model
    p = design.poles_spec
    out: dict[str, Any] = {
        "name": design.name,
        "A": m.A.tolist(), "b": m.b.tolist(), "c": m.c.tolist(), "g": m.g.tolist(),
        "Ad": sf.Ad.tolist(), "bd": sf.bd.tolist(),
        "k": sf.k.tolist(), "V": sf.V,
        "poles": _pairs(sf.poles), "poles_discrete": _pairs(sf.poles_discrete),
        "zeta": p.zeta, "omega": p.omega, "pole3": p.pole3,
        "operating_force": m.operating_force, "stiffness": m.stiffness,
        "pd_gains": {"kp": design.pd.kp, "kd": design.pd.kd, "ff": design.pd.ff},
        "position_gains": {"kp": design.position.kp, "kd": design.position.kd, "ff": design.position.ff,
                           "zeta": design.position.zeta, "omega": design.position.omega,
                           "poles_discrete": _pairs(design.position.poles_discrete)},
    }
    if design.steps:
        out["step"] = _figures(design.steps["large"])
        out["pd"] = _figures(design.pd_steps["large"])
        out["step_small"] = _figures(design.steps["small"])
        out["pd_small"] = _figures(design.pd_steps["small"])
    out["warnings"] = list(design.warnings)
    return out


def designs_document(designs: list[Any]) -> dict[str, Any]:
    """The ``msk tune-force --json`` document ``{"period": T, "muscles": [...]}`` (:func:`design_dict`)."""
    period = designs[0].period if designs else None
    return {"period": period, "muscles": [design_dict(d) for d in designs]}
