"""The design of the low-level force controllers: the robot defaults from control.toml, every muscle's design
and the gain set the ECUs run.

* :func:`force_control_settings` gives a robot's defaults from control.toml ``[force_control]`` (read by
  :mod:`msk.io.control_toml`: top-level keys, then ``[force_control.actuators.NAME]`` and
  ``[force_control.muscles.NAME]`` overrides);
* :func:`design_robot` designs every (or some) muscle(s) with those defaults and optional overrides;
* :func:`default_gains` is that design as a :class:`GainSet` -- what ``msk tune-force --robot R -o FILE``
  writes and what the simulator uses when it is given no gains file;
* :func:`step_figures` are the step-response figures that go into the gains file; the file itself is read
  and written by :mod:`msk.io.gains_toml` (:func:`load_gains`, :func:`write_gains`), the C header by
  :mod:`msk.ecu.c_header`;
* :func:`designs_document` is the JSON document of ``msk tune-force --json``.

ECU laws the gains are for (``x = (i_A, theta_dot, f)``, clamp to ``+-voltage_limit``, hold for one period):

* force, state feedback: ``v_A = -k . x + V f_ref``;
* force, PD baseline: ``v_A = pd_kp (f_ref - f) - pd_kd (f[n] - f[n-1]) / period + pd_ff f_ref``;
* actuator position PD: ``v_A = position_kp (theta_ref - theta) - position_kd theta_dot + position_ff f``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core.arrays import readonly as _ro
from msk.core.errors import InputError
from msk.ecu.gainset import SCHEMA, GainSet, MuscleGains, ecu_gains
from msk.io.control_toml import (
    BUILTIN_FORCE_CONTROL,
    DEFAULT_ECU_PERIOD,
    FORCE_CONTROL_HELP,
    ForceControlSettings,
    load_control_params,
)
from msk.io.gains_toml import load_gains, write_gains
from msk.model.robot import Muscle, Robot, load_robot

__all__ = ["SCHEMA", "BUILTIN_SETTINGS", "DEFAULT_PERIOD", "ForceControlSettings", "GainSet", "MuscleGains",
           "default_ecu_gains", "default_gains", "design_dict", "design_robot", "designs_document", "ecu_period",
           "force_control_settings", "gain_set", "load_gains", "muscle_gains", "step_figures", "write_gains"]

Array = NDArray[np.float64]

#: Used when control.toml has no [periods] ecu [s].
DEFAULT_PERIOD = DEFAULT_ECU_PERIOD
#: Built-in defaults, used for keys that control.toml's [force_control] does not set.
BUILTIN_SETTINGS = BUILTIN_FORCE_CONTROL
_KEY_HELP = FORCE_CONTROL_HELP


# ---------------------------------------------------------------------------------------------- settings
def ecu_period(robot: Robot, control: str | Path | None = None) -> float:
    """The robot's ECU period [s]: control.toml ``[periods] ecu``, else :data:`DEFAULT_PERIOD`.
    ``control`` is another control file to read instead of the robot's control.toml."""
    return load_control_params(robot, control).ecu_period


def force_control_settings(robot: Robot,
                           control: str | Path | None = None) -> dict[str, ForceControlSettings]:
    """Per-muscle design settings from control.toml ``[force_control]`` (robot.toml order of muscles);
    ``control`` is another control file to read instead (e.g. ``robots/anthrob/control_shoulder.toml``).

    Precedence: ``[force_control.muscles.NAME]`` > ``[force_control.actuators.NAME]`` > ``[force_control]``
    > :data:`BUILTIN_SETTINGS`.  Malformed entries raise :class:`~msk.core.errors.InputError` naming the file
    and the field (:func:`msk.io.control_toml.load_control_params`).
    """
    return dict(load_control_params(robot, control).force_control)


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
    params = load_control_params(r, control)
    T = params.ecu_period if period is None else float(period)
    settings = params.force_control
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


# ------------------------------------------------------------------------------------------ step figures
def step_figures(designs: list[Any] | None) -> dict[str, dict[str, dict[str, float]]]:
    """The step-response figures of solved designs for the gains file (``step``, ``pd_step``, ``step_small``,
    ``pd_step_small`` per muscle; designs without steps give none)."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for d in designs or []:
        if d.steps:
            out[d.name] = {}
            for key, label in (("large", "step"), ("small", "step_small")):
                out[d.name][label] = _figures(d.steps[key])
                out[d.name][f"pd_{label}"] = _figures(d.pd_steps[key])
    return out


# ------------------------------------------------------------------------------------------------- JSON
def _figures(resp: Any) -> dict[str, float]:
    return resp.figures.as_dict()


def _pairs(poles: Any) -> list[list[float]]:
    return [[float(np.real(p)), float(np.imag(p))] for p in poles]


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


def force_loop_radius(gains: MuscleGains, muscle: Muscle, period: float) -> float:
    """The spectral radius of one muscle's closed force loop ``Ad - bd k^T`` (Eq. 5.10-5.13: the model of
    Eq. 4.33 at the gains' operating force, zero-order hold over ``period`` [s], ``v_A = -k . x + V f_ref``);
    below 1 the loop is stable."""
    from msk.control.force_design import build_muscle_model, discretize_zoh

    f_op = float(gains.operating_force) if np.isfinite(gains.operating_force) else None
    model = build_muscle_model(muscle, f_op)
    ad, bd = discretize_zoh(model.A, model.b, period)
    return float(np.max(np.abs(np.linalg.eigvals(ad - np.outer(bd, np.asarray(gains.k, dtype=float))))))


def check_force_loops(gain_set: GainSet, robot: Robot, source: str) -> None:
    """Refuse a gains file whose state feedback makes a muscle's force loop unstable (a closed-loop pole
    outside the unit circle, :func:`force_loop_radius`): the ECU would drive the motor into its voltage
    limits.  The message names the muscle and the fix."""
    for mg in gain_set.muscles:
        rho = force_loop_radius(mg, robot.muscle(mg.name), gain_set.period)
        if not rho < 1.0:
            raise InputError(f"{source}: muscle {mg.name}: k = {list(mg.k)} makes its force loop unstable "
                             f"(a closed-loop pole of modulus {rho:.4g} >= 1); re-run `msk tune-force "
                             f"--robot {robot.name} -o FILE` or correct k")


def designs_document(designs: list[Any]) -> dict[str, Any]:
    """The ``msk tune-force --json`` document ``{"period": T, "muscles": [...]}`` (:func:`design_dict`)."""
    period = designs[0].period if designs else None
    return {"period": period, "muscles": [design_dict(d) for d in designs]}
