"""Plant-deviation files (docs/contracts.md, "Plant deviation file"): how the simulated robot differs from
its description.

``msk run --plant FILE|NAME`` and ``msk collect --plant FILE|NAME`` read one of these and give the simulated
plant a perturbed copy of the robot (:mod:`msk.sim.deviation`); the controller, the fitted model and the
gains keep the nominal description.  This module only reads and checks the file (strictly: an unknown key is
an :class:`~msk.core.errors.InputError` naming it); drawing the random entries and applying them is
:func:`msk.sim.deviation.perturbed_plant`.

Every number may instead be a distribution, ``{normal = [mean, std]}`` or ``{uniform = [lo, hi]}``, drawn
from the file's ``seed``; see :class:`Dist`.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from msk.core.errors import InputError

#: [muscles] keys (also allowed in a [muscles.NAME] override table) and their neutral values.
MUSCLE_KEYS: dict[str, float] = {
    "anchor_offset": 0.0,
    "stiffness_scale": 1.0,
    "length_offset": 0.0,
    "tendon_friction": 0.0,
    "tendon_compliance": 0.0,
}
#: The other sections, their keys and neutral values.
SECTIONS: dict[str, dict[str, float]] = {
    "skeleton": {"mass_scale": 1.0, "com_offset": 0.0},
    "actuators": {"resistance_scale": 1.0, "torque_constant_scale": 1.0},
    "friction": {"joint_scale": 1.0, "tendon_epsilon_scale": 1.0},
    "sensors": {"joint_offset": 0.0, "joint_latency": 0.0, "force_noise_scale": 1.0},
}
#: What a (drawn) value of each key must satisfy: "positive" (> 0), "nonneg" (>= 0), "fraction" (0 <= x < 1)
#: or "any".
CONSTRAINTS: dict[str, str] = {
    "mass_scale": "positive", "com_offset": "nonneg",
    "anchor_offset": "nonneg", "stiffness_scale": "positive", "length_offset": "nonneg",
    "tendon_friction": "fraction", "tendon_compliance": "nonneg",
    "resistance_scale": "positive", "torque_constant_scale": "positive",
    "joint_scale": "nonneg", "tendon_epsilon_scale": "positive",
    "joint_offset": "nonneg", "joint_latency": "nonneg", "force_noise_scale": "nonneg",
}
_TOP = {"seed", "description", "skeleton", "muscles", "actuators", "friction", "sensors"}


@dataclass(frozen=True)
class Dist:
    """A random entry: ``normal`` (a = mean, b = std) or ``uniform`` (a = lo, b = hi)."""

    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "normal":
            return float(rng.normal(self.a, self.b))
        return float(rng.uniform(self.a, self.b))

    def to_toml(self) -> dict[str, list[float]]:
        return {self.kind: [self.a, self.b]}


Value = float | Dist


@dataclass(frozen=True)
class PlantDeviation:
    """A parsed plant-deviation file.  ``values[(section, key)]`` holds each entry of a section (neutral
    where the file gives none); ``muscle_overrides[name][key]`` the [muscles.NAME] entries."""

    path: str
    seed: int = 0
    description: str = ""
    values: dict[tuple[str, str], Value] = field(default_factory=dict)
    muscle_overrides: dict[str, dict[str, Value]] = field(default_factory=dict)

    def value(self, section: str, key: str) -> Value:
        if (section, key) in self.values:
            return self.values[(section, key)]
        return MUSCLE_KEYS[key] if section == "muscles" else SECTIONS[section][key]

    def muscle_value(self, muscle: str, key: str) -> Value:
        """The [muscles.NAME] entry of ``muscle`` for ``key``, else the [muscles] one."""
        over = self.muscle_overrides.get(muscle, {})
        return over[key] if key in over else self.value("muscles", key)

    @property
    def is_neutral(self) -> bool:
        """True when no entry differs from its neutral value (such a file changes nothing)."""
        neutral = {**{("muscles", k): v for k, v in MUSCLE_KEYS.items()},
                   **{(s, k): v for s, t in SECTIONS.items() for k, v in t.items()}}
        if any(v != neutral[k] for k, v in self.values.items()):
            return False
        return all(v == MUSCLE_KEYS[k] for o in self.muscle_overrides.values() for k, v in o.items())


def plant_dir(robot_dir: Path) -> Path:
    """Where a robot's named plants live: ``robots/NAME/plants/``."""
    return Path(robot_dir) / "plants"


def resolve_plant_path(spec: str | Path, robot_dir: Path) -> Path:
    """``--plant`` semantics: a file path, or a NAME under the robot's ``plants/`` directory."""
    p = Path(spec)
    if p.is_file():
        return p.resolve()
    cand = plant_dir(robot_dir) / f"{spec}.toml"
    if p.suffix != ".toml" and "/" not in str(spec) and cand.is_file():
        return cand
    names = sorted(q.stem for q in plant_dir(robot_dir).glob("*.toml"))
    raise InputError(f"--plant {spec}: no such file and no plant of that name in {plant_dir(robot_dir)} "
                     f"(named plants: {', '.join(names) or 'none'})")


def _number(path: str, where: str, val: Any) -> Value:
    if isinstance(val, dict):
        if len(val) != 1 or next(iter(val)) not in ("normal", "uniform"):
            raise InputError(f"{path}: {where}: a distribution is {{normal = [mean, std]}} or "
                             f"{{uniform = [lo, hi]}}, got {val!r}")
        kind, ab = next(iter(val.items()))
        if (not isinstance(ab, list) or len(ab) != 2
                or any(isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x) for x in ab)):
            raise InputError(f"{path}: {where}.{kind}: expected a list of two finite numbers, got {ab!r}")
        a, b = float(ab[0]), float(ab[1])
        if kind == "normal" and b < 0:
            raise InputError(f"{path}: {where}.normal: the std must not be negative, got {b}")
        if kind == "uniform" and b < a:
            raise InputError(f"{path}: {where}.uniform: expected [lo, hi] with lo <= hi, got {ab}")
        return Dist(kind, a, b)
    if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
        raise InputError(f"{path}: {where}: expected a number or a distribution, got {val!r}")
    v = float(val)
    check_value(path, where, v)
    return v


def check_value(path: str, where: str, v: float) -> None:
    """Raise an InputError if ``v`` (given or drawn) breaks the constraint of the key ``where`` names."""
    rule = CONSTRAINTS[where.rsplit(".", 1)[-1]]
    bad = {"positive": not v > 0, "nonneg": v < 0, "fraction": not 0 <= v < 1}.get(rule, False)
    if bad:
        what = {"positive": "positive", "nonneg": "at least 0", "fraction": "in [0, 1)"}[rule]
        raise InputError(f"{path}: {where}: must be {what}, got {v:g}")


def parse_plant(raw: dict[str, Any], path: str = "<plant>") -> PlantDeviation:
    """Check a plant-deviation table (the parsed TOML) and return it typed; unknown keys are an InputError."""
    unknown = sorted(set(raw) - _TOP)
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(sorted(_TOP))}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"{path}: seed: expected a non-negative integer, got {seed!r}")
    desc = raw.get("description", "")
    if not isinstance(desc, str):
        raise InputError(f"{path}: description: expected a string, got {desc!r}")
    values: dict[tuple[str, str], Value] = {}
    for sec, keys in SECTIONS.items():
        tab = raw.get(sec, {})
        if not isinstance(tab, dict):
            raise InputError(f"{path}: [{sec}]: expected a table, got {tab!r}")
        bad = sorted(set(tab) - set(keys))
        if bad:
            raise InputError(f"{path}: [{sec}]: unknown key(s) {', '.join(bad)}; valid: {', '.join(keys)}")
        for k, v in tab.items():
            values[(sec, k)] = _number(path, f"{sec}.{k}", v)
    mus = raw.get("muscles", {})
    if not isinstance(mus, dict):
        raise InputError(f"{path}: [muscles]: expected a table, got {mus!r}")
    overrides: dict[str, dict[str, Value]] = {}
    for k, v in mus.items():
        if k in MUSCLE_KEYS:
            values[("muscles", k)] = _number(path, f"muscles.{k}", v)
        elif isinstance(v, dict) and not set(v) <= {"normal", "uniform"}:
            bad = sorted(set(v) - set(MUSCLE_KEYS))
            if bad:
                raise InputError(f"{path}: [muscles.{k}]: unknown key(s) {', '.join(bad)}; "
                                 f"valid: {', '.join(MUSCLE_KEYS)}")
            overrides[k] = {kk: _number(path, f"muscles.{k}.{kk}", vv) for kk, vv in v.items()}
        else:
            raise InputError(f"{path}: [muscles]: unknown key {k}; valid: {', '.join(MUSCLE_KEYS)}, or a "
                             "[muscles.NAME] table of per-muscle overrides")
    return PlantDeviation(str(path), int(seed), desc, values, overrides)


def load_plant(path: str | Path) -> PlantDeviation:
    """Read and check a plant-deviation file (see module docstring)."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{p}: not valid TOML: {e}") from e
    except OSError as e:
        raise InputError(f"{p}: cannot read: {e}") from e
    return parse_plant(raw, str(p))


def neutral_table() -> dict[str, Any]:
    """A plant-deviation table with every entry at its neutral value (a file that changes nothing)."""
    out: dict[str, Any] = {"seed": 0, "muscles": dict(MUSCLE_KEYS)}
    out.update({s: dict(t) for s, t in SECTIONS.items()})
    return out


__all__ = ["CONSTRAINTS", "Dist", "MUSCLE_KEYS", "PlantDeviation", "SECTIONS", "Value", "check_value",
           "load_plant", "neutral_table", "parse_plant", "plant_dir", "resolve_plant_path"]
