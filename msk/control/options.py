"""The options of each high-level controller, declared with their types and defaults, and the registry of the
controllers by name.  Light on purpose (no controller code is imported), so that ``msk run --help`` can list
every controller and its options.

Options are the knobs of a controller that are not control parameters of control.toml: how the ECU part
is run (``extrapolate``, ``ecu_length_rate``, ``derivatives``), the force-distribution weights, the
variants of the adaptive laws.  They come from ``msk run --set NAME=VALUE`` (a value as typed: ``true``,
``0.5``, ``1,2,3``) or from :attr:`msk.control.controller.ControlContext.options`; a name the chosen
controller does not declare is an :class:`~msk.core.errors.InputError` listing the ones it does.

    opts = DscOptions.parse({"extrapolate": "false"}, "dsc")   # DscOptions(weights=None, ..., extrapolate=False)
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from msk.core.errors import InputError
from msk.io.fields import unknown_name

_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


def _opt(default: Any, kind: str | tuple[str, ...], help: str) -> Any:
    """A declared option: its default, its kind (``bool``, ``float``, ``floats`` or a tuple of choices)
    and what it does."""
    return field(default=default, metadata={"kind": kind, "help": help})


@dataclass(frozen=True)
class ControllerOptions:
    """The options every controller takes."""

    weights: tuple[float, ...] | None = _opt(
        None, "floats", "force-distribution weights, W = diag(weights) of Eq. 5.28, one per muscle (default 1)")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The option names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def describe(cls) -> list[tuple[str, str, Any, str]]:
        """``(name, kind, default, help)`` of every option."""
        out = []
        for f in dataclasses.fields(cls):
            kind = f.metadata["kind"]
            out.append((f.name, kind if isinstance(kind, str) else "|".join(kind), f.default, f.metadata["help"]))
        return out

    @classmethod
    def parse(cls, values: Mapping[str, Any], controller: str) -> Self:
        """The options of ``controller`` from ``values`` (typed values or strings as on a command line);
        the caller's mapping is not changed.  An unknown name or a bad value raises InputError."""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, val in values.items():
            if key not in fields:
                raise InputError(unknown_name(f"option of controller {controller}:", repr(key), key, fields))
            kwargs[key] = _convert(key, val, fields[key].metadata["kind"], controller)
        return cls(**kwargs)


def _convert(key: str, val: Any, kind: str | tuple[str, ...], controller: str) -> Any:
    where = f"option {key}={val!r} of controller {controller}"
    if val is None:
        return None
    if kind == "bool":
        if isinstance(val, bool | np.bool_):
            return bool(val)
        if isinstance(val, str) and val.strip().lower() in _TRUE + _FALSE:
            return val.strip().lower() in _TRUE
        raise InputError(f"{where}: expected true or false")
    if kind == "float":
        x = _number(val, where)
        return x
    if kind == "floats":
        if isinstance(val, str):
            s = val.strip()
            try:
                val = tomllib.loads(f"v = {s}")["v"] if s.startswith("[") else [x for x in s.split(",")]
            except tomllib.TOMLDecodeError:
                raise InputError(f"{where}: expected a list of numbers, e.g. 1,2,3") from None
        if isinstance(val, np.ndarray):
            val = val.tolist()
        if not isinstance(val, list | tuple):
            raise InputError(f"{where}: expected a list of numbers, e.g. 1,2,3")
        return tuple(_number(x, where) for x in val)
    assert isinstance(kind, tuple)
    if val not in kind:
        raise InputError(f"{where}: expected one of {', '.join(kind)}")
    return val


def _number(val: Any, where: str) -> float:
    if isinstance(val, str):
        try:
            val = float(val)
        except ValueError:
            raise InputError(f"{where}: expected a number") from None
    if isinstance(val, bool) or not isinstance(val, int | float | np.integer | np.floating):
        raise InputError(f"{where}: expected a number")
    x = float(val)
    if not math.isfinite(x):
        raise InputError(f"{where}: must be finite")
    return x


@dataclass(frozen=True)
class DscOptions(ControllerOptions):
    """Options of dynamic surface control and backstepping (the ECU part of :mod:`msk.ecu.dsc_ecu`)."""

    ecu_length_rate: bool = _opt(
        True, "bool", "the ECU refreshes the feed-forward from its own length-rate estimate at 1 kHz (false: "
                      "the host's value, held for the host period)")
    extrapolate: bool = _opt(
        True, "bool", "the ECU extrapolates phi_1 between host updates with its rate (false: held)")
    derivatives: bool = _opt(
        False, "bool", "with mu = 0 (backstepping): use the estimated controller derivatives instead of zero")


@dataclass(frozen=True)
class BacksteppingOptions(DscOptions):
    """Backstepping: the DSC options, with the controller derivatives estimated by default."""

    derivatives: bool = _opt(
        True, "bool", "use the estimated controller derivatives phi_1_dot, phi_2_dot (false: zero, as the "
                      "thesis, Section 6.1.4)")


@dataclass(frozen=True)
class JointFrictionOptions(DscOptions):
    """Adaptive DSC with joint friction compensation."""

    printed_gamma_sign: bool = _opt(
        False, "bool", "adapt with Gamma_JF as printed in Tables B.4-B.8 (false: its magnitude, see "
                       "docs/controllers.md)")


@dataclass(frozen=True)
class MuscleFrictionOptions(DscOptions):
    """Adaptive DSC with muscle friction compensation."""

    mf_input: str | None = _opt(
        None, ("force", "length-rate"), "input of the muscle-friction networks (default: control.toml "
                                        "[adaptive.muscle_friction] input)")
    mf_gamma: float | None = _opt(
        None, "float", "learning factor of the length-rate networks (default: control.toml rate_gamma)")


@dataclass(frozen=True)
class AdaptiveOptions(JointFrictionOptions, MuscleFrictionOptions):
    """Adaptive DSC with joint and muscle friction compensation."""


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: where its class is (``module:Class``) and the options it declares."""

    target: str
    options: type[ControllerOptions]


#: controller name -> its class, options and description (adding a controller is a file and a line here)
REGISTRY: dict[str, ControllerSpec] = {
    "cmv": ControllerSpec("msk.control.cmv:ComputedMotorVelocity", ControllerOptions),
    "cfc": ControllerSpec("msk.control.cfc:ComputedForceControl", ControllerOptions),
    "cmp": ControllerSpec("msk.control.cmp:ComputedMotorPosition", ControllerOptions),
    "backstepping": ControllerSpec("msk.control.backstepping:Backstepping", BacksteppingOptions),
    "dsc": ControllerSpec("msk.control.dsc:DynamicSurfaceControl", DscOptions),
    "dsc-jf": ControllerSpec("msk.control.adaptive:AdaptiveDscJointFriction", JointFrictionOptions),
    "dsc-mf": ControllerSpec("msk.control.adaptive:AdaptiveDscMuscleFriction", MuscleFrictionOptions),
    "dsc-adaptive": ControllerSpec("msk.control.adaptive:AdaptiveDsc", AdaptiveOptions),
}


def controller_spec(name: str) -> ControllerSpec:
    """The registered controller ``name``; InputError listing the valid names otherwise."""
    if name not in REGISTRY:
        raise InputError(unknown_name("controller", repr(name), name, REGISTRY))
    return REGISTRY[name]


def options_help() -> str:
    """One line per controller: its options (for ``msk run --help``)."""
    return "; ".join(f"{n}: {', '.join(spec.options.names())}" for n, spec in REGISTRY.items())
