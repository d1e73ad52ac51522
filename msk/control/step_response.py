"""Force step responses of one muscle on its non-linear model, as in Fig. 5.3 of the thesis.

The plant is the full actuator model (Eq. 4.25, gearbox switching of Eq. 4.26, spindle Eq. 4.27-4.28)
advanced by :func:`msk.model.actuator_dynamics.actuator_step` in ``substeps`` sub-steps per ECU period,
with the muscle length held fixed (``l_dot = 0``), so that the force is the robot's spring
``f = g(R_S theta + l - l0)`` (Eq. 4.30; ``l - l0 = 0`` here, which only shifts ``theta``).  The force is
re-evaluated from ``theta`` after every sub-step.  The ECU samples ``(i_A, theta_dot, f)`` once per period,
computes its law, clamps the voltage to ``+-voltage_limit`` and holds it until the next sample (zero-order
hold, no computation delay).  Every step starts from the steady state at the initial force: the motor
stalled (``theta_dot = 0``) with the holding current of Eq. 5.5.

ECU laws (the same formulas the simulator's emulated ECUs use; ``f_ref`` [N], voltages [V]):

* state feedback (Section 5.1.2): ``v_A = -k . (i_A, theta_dot, f) + V f_ref``;
* PD force control with feed-forward (Fig. 5.3a):
  ``v_A = kp (f_ref - f) - kd (f[n] - f[n-1]) / T + ff f_ref``, the derivative acting on the measured
  force (no derivative kick at a reference step) and ``ff`` the holding-voltage coefficient of Eq. 5.5,
  ``R_A R_S / (c_M c_FF r_G)`` [V/N];
* (the actuator position PD of Section 5.1.1 is designed by :mod:`msk.control.force_design`, not stepped).

The simulator's emulated ECUs run the laws of :mod:`msk.ecu.low_level` with the same gains.

Figures of a step (:class:`StepFigures`): rise time 10-90 % [s], overshoot [%], settling time into a
+-2 % band [s], steady-state error ``f_ref - f`` at the end of the window [N], peak applied ``|v_A|`` [V],
peak commanded (unclamped) ``|v_A|`` [V], and the fraction of the rise (10-90 %) spent at the voltage limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from msk.model.actuator_dynamics import actuator_params, actuator_step
from msk.model.robot import Muscle
from msk.model.spring import spring_force

Array = NDArray[np.float64]

#: Law identifiers of :func:`simulate_force_step`.
STATE_FEEDBACK = 0
PD_FORCE = 1

#: Settling band of :class:`StepFigures` (fraction of the step size).
SETTLING_BAND = 0.02


@numba.njit(cache=True)
def _state_feedback_law(k0: float, k1: float, k2: float, V: float, i_A: float, theta_dot: float, f: float,
                        f_ref: float) -> float:
    """State-feedback force law ``v_A = -k . (i_A, theta_dot, f) + V f_ref`` [V] (Eq. 5.14, discrete)."""
    return -(k0 * i_A + k1 * theta_dot + k2 * f) + V * f_ref


@numba.njit(cache=True)
def _pd_force_law(kp: float, kd: float, ff: float, f: float, f_prev: float, f_ref: float,
                  period: float) -> float:
    """PD force law with the Eq. 5.5 feed-forward: ``kp (f_ref - f) - kd (f - f_prev)/T + ff f_ref`` [V]."""
    return kp * (f_ref - f) - kd * (f - f_prev) / period + ff * f_ref


@numba.njit(cache=True)
def _simulate(R_A: float, L_A: float, c_M: float, J_T: float, r_G: float, c_FF: float, mu_v: float,
              R_S: float, k0: float, hardening: float, v_limit: float, law: int, gains: Array, f0: float,
              f1: float, theta0: float, duration: float, period: float, substeps: int,
              full_model: bool) -> tuple[Array, Array, Array, Array, Array, Array]:
    n_periods = int(math.ceil(duration / period - 1e-9))
    n = n_periods * substeps + 1
    t = np.empty(n)
    force = np.empty(n)
    v_app = np.empty(n)
    v_cmd = np.empty(n)
    cur = np.empty(n)
    vel = np.empty(n)
    h = period / substeps
    theta = theta0
    w = 0.0
    f = spring_force(k0, hardening, R_S * theta)
    i = R_S * f / (c_M * c_FF * r_G)  # holding current (Eq. 5.5)
    f_prev = f
    idx = 0
    t[0] = 0.0
    force[0] = f
    cur[0] = i
    vel[0] = w
    for _ in range(n_periods):
        if law == 0:
            u = _state_feedback_law(gains[0], gains[1], gains[2], gains[3], i, w, f, f1)
        else:
            u = _pd_force_law(gains[0], gains[1], gains[2], f, f_prev, f1, period)
        f_prev = f
        ua = min(max(u, -v_limit), v_limit)
        v_cmd[idx] = u
        v_app[idx] = ua
        for _s in range(substeps):
            i, theta, w = actuator_step(R_A, L_A, c_M, J_T, r_G, c_FF, mu_v, R_S, full_model, i, theta, w, ua,
                                        f, h)
            f = spring_force(k0, hardening, R_S * theta)
            idx += 1
            t[idx] = idx * h
            force[idx] = f
            cur[idx] = i
            vel[idx] = w
            v_cmd[idx] = u
            v_app[idx] = ua
    return t, force, v_app, v_cmd, cur, vel


@dataclass(frozen=True)
class StepFigures:
    """Figures of one force step (see the module docstring); NaN where a figure is not reached in the
    simulated window."""

    rise_time: float
    overshoot: float
    settling_time: float
    steady_state_error: float
    peak_voltage: float
    peak_command: float
    saturated_fraction: float

    def as_dict(self) -> dict[str, float]:
        return {"rise_time": self.rise_time, "overshoot": self.overshoot, "settling_time": self.settling_time,
                "steady_state_error": self.steady_state_error, "peak_voltage": self.peak_voltage,
                "peak_command": self.peak_command, "saturated_fraction": self.saturated_fraction}


@dataclass(frozen=True)
class StepResponse:
    """A simulated force step: time ``t`` [s] (reference steps at t = 0), force ``f`` [N], applied and
    commanded voltage [V], current [A], spindle velocity [rad/s], and its :class:`StepFigures`."""

    f0: float
    f1: float
    t: Array
    force: Array
    voltage: Array
    command: Array
    current: Array
    velocity: Array
    voltage_limit: float
    figures: StepFigures


def _crossing(t: Array, y: Array, level: float) -> float:
    """First time the (rising, normalised) signal y reaches ``level``, linearly interpolated; NaN if never."""
    above = np.nonzero(y >= level)[0]
    if above.size == 0:
        return math.nan
    j = int(above[0])
    if j == 0:
        return float(t[0])
    y0, y1 = y[j - 1], y[j]
    return float(t[j - 1] + (level - y0) / (y1 - y0) * (t[j] - t[j - 1]))


def step_figures(t: Array, force: Array, voltage: Array, command: Array, f0: float, f1: float,
                 voltage_limit: float) -> StepFigures:
    """Rise time (10-90 %), overshoot [%], 2 % settling time, steady-state error, peak voltages (see the
    module docstring) of a step from ``f0`` to ``f1`` [N] at t = 0."""
    step = f1 - f0
    y = (force - f0) / step  # normalised: 0 -> 1 whatever the direction of the step
    t10 = _crossing(t, y, 0.1)
    t90 = _crossing(t, y, 0.9)
    rise = t90 - t10
    overshoot = max(0.0, float(np.max(y)) - 1.0) * 100.0
    outside = np.nonzero(np.abs(y - 1.0) > SETTLING_BAND)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(y) - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    n_end = max(1, len(t) // 20)
    sse = float(f1 - np.mean(force[-n_end:]))
    sat_frac = math.nan
    if math.isfinite(t10) and math.isfinite(t90) and t90 > t10:
        mask = (t >= t10) & (t <= t90)
        if np.any(mask):
            sat_frac = float(np.mean(np.abs(command[mask]) >= voltage_limit * (1.0 - 1e-9)))
    return StepFigures(rise_time=float(rise), overshoot=overshoot, settling_time=settling,
                       steady_state_error=sse, peak_voltage=float(np.max(np.abs(voltage))),
                       peak_command=float(np.max(np.abs(command))), saturated_fraction=sat_frac)


def simulate_force_step(muscle: Muscle, law: int, gains: tuple[float, ...] | Array, f0: float, f1: float, *,
                        period: float, duration: float, substeps: int = 10, full_model: bool = True,
                        voltage_limit: float | None = None) -> StepResponse:
    """Step the force reference from ``f0`` to ``f1`` [N] at t = 0, starting from the steady state at ``f0``.

    ``law`` is :data:`STATE_FEEDBACK` with ``gains = (k_i, k_w, k_f, V)`` or :data:`PD_FORCE` with
    ``gains = (kp [V/N], kd [V s/N], ff [V/N])``.  ``period`` [s] is the ECU period, ``duration`` [s] the
    window, ``substeps`` the plant sub-steps per period.  ``voltage_limit`` defaults to the actuator's.
    """
    act = muscle.actuator
    vlim = act.voltage_limit if voltage_limit is None else float(voltage_limit)
    theta0 = float(muscle.spring.expansion(f0)) / muscle.spindle_radius
    g = np.zeros(4)
    g[: len(gains)] = np.asarray(gains, dtype=float)
    t, f, va, vc, i, w = _simulate(*actuator_params(act, muscle.spindle_radius),  # type: ignore[call-arg, arg-type]
                                   float(muscle.spring.stiffness), float(muscle.spring.hardening), vlim,
                                   int(law), g, float(f0), float(f1), theta0, float(duration), float(period),
                                   int(substeps), bool(full_model))
    figs = step_figures(t, f, va, vc, f0, f1, vlim)
    for a in (t, f, va, vc, i, w):
        a.setflags(write=False)
    return StepResponse(f0=float(f0), f1=float(f1), t=t, force=f, voltage=va, command=vc, current=i,
                        velocity=w, voltage_limit=vlim, figures=figs)


def plot_steps(designs: list[Any], path: str | Path, dpi: int = 110) -> Path:
    """A PNG of Fig. 5.3: for each design (a :class:`~msk.control.force_design.ForceDesign` with simulated
    steps) the 5 -> 10 N and 5 -> 80 N force steps (top row) and their voltages (bottom row), state
    feedback and PD baseline side by side.  Uses matplotlib's Agg backend; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [d for d in designs if d.steps]
    if not rows:
        raise ValueError("no simulated steps to plot")
    fig, axes = plt.subplots(2 * len(rows), 2, figsize=(11, 4.6 * len(rows) + 0.4), squeeze=False,
                             gridspec_kw={"height_ratios": [2, 1] * len(rows)}, layout="constrained")
    for r, d in enumerate(rows):
        for c, key in enumerate(("small", "large")):
            ss, pd = d.steps[key], d.pd_steps[key]
            axf, axv = axes[2 * r, c], axes[2 * r + 1, c]
            t_end = float(ss.t[-1])
            pre = -0.04 * t_end
            axf.plot([pre, 0.0, 0.0, t_end], [ss.f0, ss.f0, ss.f1, ss.f1], "k--", lw=0.9, label="reference")
            for resp, lw, name in ((ss, 1.6, "state feedback"), (pd, 1.3, "PD + FFW")):
                axf.plot(np.r_[pre, resp.t], np.r_[resp.f0, resp.force], lw=lw,
                         label=f"{name} (rise {resp.figures.rise_time * 1e3:.0f} ms)")
            axf.set_title(f"{d.name}: {ss.f0:g} N -> {ss.f1:g} N")
            axf.set_ylabel("force [N]")
            axf.grid(alpha=0.3)
            axf.legend(loc="lower right", fontsize=8)
            axv.plot(ss.t, ss.voltage, lw=1.2, drawstyle="steps-post", label="state feedback")
            axv.plot(pd.t, pd.voltage, lw=1.0, drawstyle="steps-post", label="PD + FFW")
            axv.axhline(ss.voltage_limit, color="0.5", lw=0.8, ls=":")
            axv.axhline(-ss.voltage_limit, color="0.5", lw=0.8, ls=":")
            axv.set_xlim(axf.get_xlim())
            axv.set_ylabel("voltage [V]")
            axv.set_xlabel("time [s]")
            axv.grid(alpha=0.3)
    fig.suptitle("Force steps on the non-linear muscle (length fixed, voltage limit, Eq. 4.26 gearbox)")
    p = Path(path)
    fig.savefig(p, dpi=dpi)
    plt.close(fig)
    return p
