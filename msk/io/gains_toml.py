"""The low-level gains file (schema ``gains/1``) of ``msk tune-force -o gains.toml``: read and written here.

    from msk.io.gains_toml import load_gains, write_gains
    gains = load_gains("robots/anthrob/gains.toml", robot)      # a GainSet, robot.toml order
    write_gains("gains.toml", gains, robot, steps)              # steps: optional step-response figures

The file is written with tomli-w (numbers at full precision: a write/read round trip is exact) under a comment
header that states the ECU laws the gains are for; :mod:`msk.control.gains` designs them, :mod:`msk.ecu.c_header`
writes them as a C header.
"""


from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from numpy.typing import NDArray

from msk.core.arrays import readonly as _ro
from msk.core.errors import DataFileError, InputError
from msk.ecu.gainset import SCHEMA, GainSet, MuscleGains
from msk.io.fields import check_number
from msk.model.robot import Robot, load_robot

__all__ = ["SCHEMA", "HEADER", "gains_document", "gains_toml", "write_gains", "load_gains"]

#: The comment lines at the top of every gains file.
HEADER = (
    "# Low-level ECU gains written by `msk tune-force` (thesis Section 5.1). Schema gains/1.\n"
    "# Laws (x = (i_A, theta_dot, f); clamp to +-voltage_limit; hold for one period):\n"
    "#   force, state feedback:  v_A = -k . x + V f_ref\n"
    "#   force, PD baseline:     v_A = pd.kp (f_ref - f) - pd.kd (f[n] - f[n-1]) / period + pd.ff f_ref\n"
    "#   actuator position PD:   v_A = position.kp (theta_ref - theta) - position.kd theta_dot\n"
    "#                                 + position.ff f\n"
    "# Units: k = [V/A, V s/rad, V/N], V/pd.kp/pd.ff/position.ff [V/N], pd.kd [V s/N],\n"
    "#        position.kp [V/rad], position.kd [V s/rad], poles [rad/s] as [re, im], period [s].\n"
)

#: Per muscle, optional step-response figures: ``{name: {"step": {...}, "pd_step": {...}, ...}}``.
StepFigures = Mapping[str, Mapping[str, Mapping[str, float]]]


def _pairs(poles: Any) -> list[list[float]]:
    return [[float(np.real(p)), float(np.imag(p))] for p in poles]


def gains_document(gains: GainSet, robot: Robot, steps: StepFigures | None = None) -> dict[str, Any]:
    """The gains file as a TOML document (plain Python values); ``steps`` adds each muscle's figures."""
    from msk import __version__

    muscles = []
    for g in gains.muscles:
        m = robot.muscle(g.name)
        entry: dict[str, Any] = {
            "name": g.name, "actuator": m.actuator.name,
            "ecu": {"node": int(m.ecu_node), "channel": int(m.ecu_channel)},
            "voltage_limit": float(g.voltage_limit), "zeta": float(g.zeta), "omega": float(g.omega),
            "pole3": float(g.pole3), "operating_force": float(g.operating_force),
            "stiffness": float(g.stiffness), "k": [float(x) for x in g.k], "V": float(g.V),
            "poles": _pairs(g.poles), "poles_discrete": _pairs(g.poles_discrete),
            "pd": {"kp": float(g.pd_kp), "kd": float(g.pd_kd), "ff": float(g.pd_ff)},
            "position": {"kp": float(g.position_kp), "kd": float(g.position_kd), "ff": float(g.position_ff)},
        }
        for label, figs in (steps or {}).get(g.name, {}).items():
            entry[label] = {str(k): float(v) for k, v in figs.items()}
        muscles.append(entry)
    return {"schema": SCHEMA, "robot": gains.robot, "period": float(gains.period),
            "created": datetime.now(UTC).isoformat(timespec="seconds"), "msk_version": __version__,
            "convention": "v_A = -k . (i_A, theta_dot, f) + V f_ref", "muscles": muscles}


def gains_toml(gains: GainSet, robot: Robot, steps: StepFigures | None = None) -> str:
    """The text of a gains file (schema :data:`SCHEMA`): :data:`HEADER` and :func:`gains_document`."""
    return HEADER + tomli_w.dumps(gains_document(gains, robot, steps))


def write_gains(path: str | Path, gains: GainSet, robot: Robot, steps: StepFigures | None = None) -> Path:
    """Write a gains file (see :func:`gains_toml`); returns its path."""
    p = Path(path)
    try:
        p.write_text(gains_toml(gains, robot, steps))
    except OSError as e:
        raise InputError(f"cannot write the gains file {p}: {e.strerror or e}") from e
    return p


def _fail(path: Path) -> Any:
    return lambda fld, problem: DataFileError(path, f"{fld}: {problem}")


def _num(path: Path, tab: dict[str, Any], key: str, where: str) -> float:
    if key not in tab:
        raise DataFileError(path, f"{where}: missing {key!r}")
    return check_number(tab[key], f"{where}.{key}", _fail(path))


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
    from msk.core.checks import read_text_file

    if not p.exists():
        raise DataFileError(p, "gains file not found (write one with `msk tune-force --robot "
                               f"{r.name} -o {p}`)")
    try:
        raw = tomllib.loads(read_text_file(p))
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
        if not isinstance(k, list) or len(k) != 3:
            raise DataFileError(p, f"{where}.k: expected 3 finite numbers, got {k!r}")
        kv = [check_number(x, f"{where}.k[{j}]", _fail(p)) for j, x in enumerate(k)]
        pd_t = entry.get("pd", {})
        pos_t = entry.get("position", {})
        if not isinstance(pd_t, dict) or not isinstance(pos_t, dict):
            raise DataFileError(p, f"{where}: pd and position must be tables")
        m = r.muscle(name)
        found[name] = MuscleGains(
            name=name, k=_ro(kv), V=_num(p, entry, "V", where),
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
