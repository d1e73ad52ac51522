"""Design of the ECUs' low-level force and position controllers of one muscle (thesis Section 5.1).

Build, then solve::

    problem = build_force_design(robot.muscle("m1"), period=1e-3, poles=PoleSpec(1.1, 14.0, -3000.0))
    design = solve_force_design(problem)      # -> ForceDesign: model, discrete model, k, V, baselines, steps
    design.state_feedback.k, design.state_feedback.V

The pieces, each usable on its own:

* :func:`build_muscle_model` -- the linear muscle model of Eq. 4.33 (states ``x = (i_A, theta_dot, f)``,
  input ``v_A``, disturbance ``l_dot``), a progressive spring linearised at an operating force (Eq. 4.34);
* :func:`discretize_zoh` -- the zero-order-hold model of Eq. 5.10-5.12, from the matrix exponential of the
  augmented matrix ``[[A, b], [0, 0]]``, which needs no ``A^-1`` and so also works for a singular ``A``;
* :class:`PoleSpec` -- the complex pair of Eq. 5.9 from ``zeta`` and ``omega`` and a real third pole
  left of it; :func:`discrete_poles` maps them by Eq. 5.13;
* :func:`ackermann` -- Ackermann's formula, ``k = e_n^T C^-1 phi(A)``;
* :func:`prefilter` -- the pre-filter ``V`` of Eq. 5.15-5.16 for the discrete closed loop (unit DC gain);
* :func:`pd_force_gains`, :func:`position_pd_gains` -- the baselines of Fig. 5.3a and Section 5.1.1.

Control law convention everywhere: ``v_A = -k . x + V f_ref`` with ``x = (i_A, theta_dot, f)``.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from msk.control import step_response as sr
from msk.core.errors import DesignError
from msk.model.actuator import Actuator, holding_voltage, muscle_state_space
from msk.model.robot import Muscle
from msk.model.spring import Spring

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: The steps of Fig. 5.3 [N]: (initial force, final force).
SMALL_STEP = (5.0, 10.0)
LARGE_STEP = (5.0, 80.0)
#: The large step ends at most this share of the muscle's force_max (a 60 N muscle is tested 5 -> 54 N).
LARGE_STEP_SHARE = 0.9


def design_steps(muscle: Muscle) -> dict[str, tuple[float, float]]:
    """The force steps [N] a design is tested with, scaled to the muscle's range: Fig. 5.3's 5 -> 10 N and
    5 -> 80 N, each clipped to ``[force_min, LARGE_STEP_SHARE * force_max]``.  A muscle too weak for the
    5 N start starts at ``force_min`` (at least 10 % of ``force_max``) instead."""
    top = LARGE_STEP_SHARE * float(muscle.force_max)
    f0 = max(float(muscle.force_min), min(SMALL_STEP[0], 0.1 * float(muscle.force_max)))
    large = (f0, min(LARGE_STEP[1], top))
    small = (f0, min(f0 + (SMALL_STEP[1] - SMALL_STEP[0]), f0 + 0.5 * (large[1] - f0)))
    return {"small": small, "large": large}
#: A design whose large step spends more than this fraction of its rise at the voltage limit is warned about.
SATURATION_WARNING_FRACTION = 0.5


def _frozen(a: ArrayLike, dtype: type = float) -> NDArray:
    out: NDArray = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------------------- continuous model
@dataclass(frozen=True)
class MuscleStateSpace:
    """The linear muscle model of Eq. 4.33 / 5.6: ``x_dot = A x + b v_A + g l_dot``, output ``f = c . x``.

    States ``x = (i_A [A], theta_dot [rad/s], f [N])``; ``stiffness`` is the spring's local K [N/m] at
    ``operating_force`` [N] (Eq. 4.34; the constant K of a linear spring), ``c_f`` the gearbox factor used.
    """

    name: str
    A: Array
    b: Array
    c: Array
    g: Array
    stiffness: float
    operating_force: float
    c_f: float
    actuator: Actuator
    spindle_radius: float
    spring: Spring


def build_muscle_model(muscle: Muscle, operating_force: float | None = None,
                       c_f: float | None = None) -> MuscleStateSpace:
    """The muscle's model of Eq. 4.33 at ``operating_force`` [N] (default: the middle of its force range).

    A progressive spring is linearised there, K = dg/d(dx) = K0 + b f (Eq. 4.34, 6.27); a linear spring has
    the same K everywhere.  ``c_f`` defaults to the forward efficiency c_FF (the motor drives the load).
    """
    f_op = 0.5 * (muscle.force_min + muscle.force_max) if operating_force is None else float(operating_force)
    if not math.isfinite(f_op) or f_op < 0.0:
        raise DesignError(f"muscle {muscle.name}: the operating force must be a finite force >= 0 N, "
                          f"got {f_op}")
    k = float(muscle.spring.stiffness_at_force(f_op))
    a, b, g = muscle_state_space(muscle.actuator, muscle.spindle_radius, k, c_f)
    return MuscleStateSpace(name=muscle.name, A=_frozen(a), b=_frozen(b), c=_frozen([0.0, 0.0, 1.0]), g=_frozen(g),
                       stiffness=k, operating_force=f_op,
                       c_f=muscle.actuator.gear_efficiency if c_f is None else float(c_f),
                       actuator=muscle.actuator, spindle_radius=muscle.spindle_radius, spring=muscle.spring)


# ------------------------------------------------------------------------------------------ discretisation
def discretize_zoh(A: ArrayLike, b: ArrayLike, period: float) -> tuple[Array, Array]:
    """Zero-order-hold discretisation (Eq. 5.10-5.12): ``x[k+1] = Ad x[k] + bd v_A[k]``.

    ``Ad = exp(A T)`` and ``bd = int_0^T exp(A s) ds b`` (= ``A^-1 (Ad - I) b`` of Eq. 5.12 when A is
    invertible) are read off ``exp([[A, b], [0, 0]] T) = [[Ad, bd], [0, 1]]``, which holds for any A.
    ``period`` T [s].
    """
    a = np.asarray(A, dtype=float)
    bb = np.asarray(b, dtype=float).reshape(-1)
    n = a.shape[0]
    if not (math.isfinite(period) and period > 0.0):
        raise DesignError(f"the ECU period must be a positive number of seconds, got {period}")
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = a
    m[:n, n] = bb
    e = scipy.linalg.expm(m * period)
    return e[:n, :n].copy(), e[:n, n].copy()


# ------------------------------------------------------------------------------------------------- poles
@dataclass(frozen=True)
class PoleSpec:
    """Closed-loop poles of a force controller: the pair of Eq. 5.9 and a real third pole.

    ``zeta`` [-] damping ratio and ``omega`` [rad/s] natural frequency of the pair
    ``p_1/2 = -zeta omega +- omega sqrt(zeta^2 - 1)``; ``pole3`` [rad/s] the real pole's location in the
    s-plane (negative, left of the pair).
    """

    zeta: float
    omega: float
    pole3: float

    def validate(self) -> None:
        """Raise :class:`DesignError` unless all three poles lie strictly in the left half plane."""
        for name, val in (("zeta", self.zeta), ("omega", self.omega), ("pole3", self.pole3)):
            if not math.isfinite(val):
                raise DesignError(f"--{name} must be a finite number, got {val}")
        if self.omega <= 0.0:
            raise DesignError(f"--omega must be positive (rad/s), got {self.omega}: the pair of Eq. 5.9 "
                              "would not lie in the left half plane")
        if self.zeta <= 0.0:
            raise DesignError(f"--zeta {self.zeta} puts the complex pair on or right of the imaginary axis "
                              f"(real part {-self.zeta * self.omega + 0.0:g} rad/s); use a damping ratio "
                              "> 0, e.g. 1.0")
        if self.pole3 >= 0.0:
            hint = f"; did you mean --pole3 {-self.pole3:g}?" if self.pole3 > 0 else ""
            raise DesignError(f"--pole3 {self.pole3:g} rad/s is not in the left half plane: it is the "
                              f"s-plane location of the real pole and must be negative{hint}")

    def continuous(self) -> CArray:
        """The three continuous poles [rad/s] (Eq. 5.9 and ``pole3``), pair first."""
        self.validate()
        root = cmath.sqrt(self.zeta * self.zeta - 1.0)
        p1 = -self.zeta * self.omega + self.omega * root
        p2 = -self.zeta * self.omega - self.omega * root
        return np.array([p1, p2, complex(self.pole3)], dtype=complex)


def discrete_poles(poles: ArrayLike, period: float) -> CArray:
    """Eq. 5.13: ``p_d = exp(p T)`` [-]."""
    return np.exp(np.asarray(poles, dtype=complex) * period)


def _check_discrete_poles(pd: CArray, period: float) -> None:
    for p in pd:
        if not abs(p) < 1.0 - 1e-12:
            raise DesignError(f"discrete pole {p.real:.6g}{p.imag:+.6g}j has |p_d| = {abs(p):.12g} >= 1 "
                              f"at the period {period:g} s: the closed loop would not be stable; choose "
                              "faster poles")


def _poly_real(poles: CArray) -> Array:
    c = np.asarray(np.poly(poles), dtype=complex)
    if np.max(np.abs(c.imag)) > 1e-9 * max(1.0, float(np.max(np.abs(c.real)))):
        raise DesignError("the requested poles are not closed under complex conjugation, so no real gain "
                          "places them")
    return np.asarray(c.real, dtype=float)


# --------------------------------------------------------------------------------- pole placement
def controllability_matrix(A: ArrayLike, b: ArrayLike) -> Array:
    """``C = [b, A b, ..., A^(n-1) b]``."""
    a = np.asarray(A, dtype=float)
    col = np.asarray(b, dtype=float).reshape(-1)
    cols = []
    for _ in range(a.shape[0]):
        cols.append(col)
        col = a @ col
    return np.column_stack(cols)


def _row_scaling(A: Array, b: Array) -> Array:
    """A diagonal state scaling d (x = d z) that makes the rows of the controllability matrix unit-norm."""
    c = controllability_matrix(A, b)
    d = np.linalg.norm(c, axis=1)
    d[d == 0.0] = 1.0
    return d


#: The longest ECU period a design accepts [s] (the thesis' ECUs run at 1 kHz).
MAX_ECU_PERIOD = 1.0


def controllability_ratio(A: ArrayLike, b: ArrayLike) -> float:
    """sigma_min / sigma_max of the row-scaled controllability matrix: 0 for an uncontrollable pair."""
    a = np.asarray(A, dtype=float)
    bb = np.asarray(b, dtype=float).reshape(-1)
    d = _row_scaling(a, bb)
    c = controllability_matrix(a, bb) / d[:, None]
    if not np.all(np.isfinite(c)):  # an overflowed discretisation: no usable design
        return 0.0
    s = np.linalg.svd(c, compute_uv=False)
    return float(s[-1] / s[0]) if s[0] > 0 else 0.0


def check_controllable(A: ArrayLike, b: ArrayLike, what: str, tol: float = 1e-10) -> None:
    """Raise :class:`DesignError` naming ``what`` if (A, b) is (numerically) uncontrollable."""
    r = controllability_ratio(A, b)
    if not r > tol:
        raise DesignError(f"{what} is not controllable from the voltage (controllability ratio {r:.3g}): "
                          "no state feedback can place its poles; check the muscle's stiffness, spindle "
                          "radius and motor constants")


def ackermann(A: ArrayLike, b: ArrayLike, poles: ArrayLike) -> Array:
    """Ackermann's formula: the gain k of ``u = -k . x`` that gives ``A - b k`` the characteristic polynomial
    ``phi(s) = prod (s - p_i)``: ``k = e_n^T C^-1 phi(A)``, C the controllability matrix.

    Works for any n; evaluated in a diagonally scaled state (rows of C of unit norm) for conditioning, which
    leaves the placed poles unchanged (k_x = k_z diag(d)^-1).  Raises :class:`DesignError` if (A, b) is
    uncontrollable or the poles are not conjugate-closed.
    """
    a = np.asarray(A, dtype=float)
    bb = np.asarray(b, dtype=float).reshape(-1)
    p = np.asarray(poles, dtype=complex).reshape(-1)
    n = a.shape[0]
    if a.shape != (n, n) or bb.shape != (n,) or p.shape != (n,):
        raise ValueError(f"ackermann: A {a.shape}, b {bb.shape} and poles {p.shape} do not match")
    check_controllable(a, bb, "the model")
    d = _row_scaling(a, bb)
    az = a * (1.0 / d)[:, None] * d[None, :]  # D^-1 A D
    bz = bb / d
    coeff = _poly_real(p)  # [1, c1, ..., cn]: phi(s) = s^n + c1 s^(n-1) + ... + cn
    phi = np.zeros((n, n))
    for c in coeff:  # Horner: phi = (...((A + c1) A + c2) A ...) + cn
        phi = phi @ az + c * np.eye(n)
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    w = np.linalg.solve(controllability_matrix(az, bz).T, e_n)  # w^T = e_n^T C^-1
    kz = w @ phi
    return kz / d


def prefilter(Ad: ArrayLike, bd: ArrayLike, c: ArrayLike, k: ArrayLike) -> float:
    """The pre-filter V that gives the discrete closed loop ``x[k+1] = (Ad - bd k) x[k] + bd V f_ref`` unit
    DC gain.

    Discrete form of Eq. 5.15-5.16: ``[Mx; Mu] = [[Ad - I, bd], [c, 0]]^-1 [0; 1]``, ``V = Mu + k . Mx``
    (``Mx``, ``Mu`` the steady state and input per newton of reference), which equals
    ``1 / (c (I - Ad + bd k)^-1 bd)``.  Raises :class:`DesignError` if the force cannot be held (the matrix
    is singular).
    """
    ad = np.asarray(Ad, dtype=float)
    b = np.asarray(bd, dtype=float).reshape(-1)
    cc = np.asarray(c, dtype=float).reshape(-1)
    kk = np.asarray(k, dtype=float).reshape(-1)
    n = ad.shape[0]
    acl = ad - np.outer(b, kk)
    try:
        dc = float(cc @ np.linalg.solve(np.eye(n) - acl, b))
    except np.linalg.LinAlgError as e:
        raise DesignError("the closed loop has a pole at z = 1, so no pre-filter gives it unit DC "
                          "gain") from e
    if not (math.isfinite(dc) and abs(dc) > 1e-300):
        raise DesignError("the closed loop has no DC gain from the voltage to the force (a zero at z = 1), "
                          "so no pre-filter V can make it track a force")
    return 1.0 / dc


def prefilter_eq_5_15(Ad: ArrayLike, bd: ArrayLike, c: ArrayLike, k: ArrayLike) -> tuple[Array, float, float]:
    """Eq. 5.15-5.16 in discrete time, literally: returns ``(Mx, Mu, V = Mu + k . Mx)``."""
    ad = np.asarray(Ad, dtype=float)
    n = ad.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = ad - np.eye(n)
    m[:n, n] = np.asarray(bd, dtype=float).reshape(-1)
    m[n, :n] = np.asarray(c, dtype=float).reshape(-1)
    rhs = np.zeros(n + 1)
    rhs[n] = 1.0
    try:
        sol = np.linalg.solve(m, rhs)
    except np.linalg.LinAlgError as e:
        raise DesignError("[[Ad - I, bd], [c, 0]] is singular: the force cannot be held at a steady "
                          "state") from e
    mx, mu = sol[:n], float(sol[n])
    return mx, mu, mu + float(np.asarray(k, dtype=float) @ mx)


# -------------------------------------------------------------------------------- state-feedback design
@dataclass(frozen=True)
class StateFeedbackDesign:
    """The discrete state-feedback force controller ``v_A[k] = -k . x[k] + V f_ref[k]`` of one muscle.

    ``Ad``, ``bd``: the ZOH model at ``period`` [s]; ``poles`` [rad/s] and ``poles_discrete`` the requested
    poles; ``closed_loop`` = ``Ad - bd k``; ``k`` = (k_i [V/A], k_w [V s/rad], k_f [V/N]); ``V`` [V/N].
    """

    period: float
    Ad: Array
    bd: Array
    poles: CArray
    poles_discrete: CArray
    k: Array
    V: float
    closed_loop: Array

    def dc_gain(self, c: ArrayLike = (0.0, 0.0, 1.0)) -> float:
        """Force per newton of reference at steady state of the discrete closed loop (1 by design)."""
        n = self.closed_loop.shape[0]
        return float(np.asarray(c) @ np.linalg.solve(np.eye(n) - self.closed_loop, self.bd) * self.V)


def design_state_feedback(model: MuscleStateSpace, period: float, poles: PoleSpec) -> StateFeedbackDesign:
    """Discrete pole placement for one muscle (Section 5.1.2): ZOH model (Eq. 5.10-5.12), poles of Eq. 5.9
    mapped by Eq. 5.13, Ackermann's formula, pre-filter V (Eq. 5.15-5.16).  Raises :class:`DesignError` for
    unstable poles, a non-positive period or an uncontrollable model."""
    p = poles.continuous()
    ad, bd = discretize_zoh(model.A, model.b, period)
    pd = discrete_poles(p, period)
    _check_discrete_poles(pd, period)
    check_controllable(model.A, model.b, f"muscle {model.name}'s model (Eq. 4.33)")
    check_controllable(ad, bd, f"muscle {model.name}'s discrete model at the period {period:g} s")
    k = ackermann(ad, bd, pd)
    v = prefilter(ad, bd, model.c, k)
    acl = ad - np.outer(bd, k)
    got = list(np.linalg.eigvals(acl))
    for want in pd:  # never hand out a gain that does not do what was asked
        j = int(np.argmin([abs(g - want) for g in got]))
        if abs(got[j] - want) > 1e-5:
            raise DesignError(f"muscle {model.name}: the placed pole {got[j]:.6g} misses the requested "
                              f"{want:.6g} (numerically ill-conditioned); choose poles closer to the plant's")
        got.pop(j)
    return StateFeedbackDesign(period=float(period), Ad=_frozen(ad), bd=_frozen(bd),
                               poles=_frozen(p, complex), poles_discrete=_frozen(pd, complex), k=_frozen(k),
                               V=float(v), closed_loop=_frozen(acl))


# ---------------------------------------------------------------------------------------------- baselines
def feedforward_gain(act: Actuator, spindle_radius: float) -> float:
    """The holding-voltage coefficient of Eq. 5.5, ``R_A R_S / (c_M c_F r_G)`` [V/N] (``FFW = ff f``)."""
    return float(holding_voltage(act, spindle_radius, 1.0))


@dataclass(frozen=True)
class PDForceGains:
    """PD force controller with feed-forward (Fig. 5.3a): ``v_A = kp (f_ref - f) - kd df/dt + ff f_ref``.

    ``kp`` [V/N], ``kd`` [V s/N] (acting on the measured force's backward difference), ``ff`` [V/N] (Eq. 5.5).
    """

    kp: float
    kd: float
    ff: float


@dataclass(frozen=True)
class PositionGains:
    """Actuator position PD with disturbance feed-forward (Section 5.1.1, Fig. 5.1b):
    ``v_A = kp (theta_ref - theta) - kd theta_dot + ff f``; ``kp`` [V/rad], ``kd`` [V s/rad], ``ff`` [V/N].

    Designed on the reduced model with the force compensated (the transfer function of Eq. 5.4,
    ``theta / v_A = beta / (s^2 + alpha s)``): the closed loop ``s^2 + (alpha + beta kd) s + beta kp`` gets
    damping ``zeta`` and natural frequency ``omega`` [rad/s]; ``poles_discrete`` are the poles of the
    discrete closed loop (full model, ZOH at the ECU period), all inside the unit circle.
    """

    kp: float
    kd: float
    ff: float
    zeta: float
    omega: float
    poles_discrete: CArray = field(default_factory=lambda: np.zeros(0, dtype=complex))


def position_pd_gains(muscle: Muscle, period: float, zeta: float, omega: float,
                      allow_overdamped: bool = False) -> PositionGains:
    """Actuator position PD gains from a damping ratio and natural frequency [rad/s] (see
    :class:`PositionGains`).  The derivative gain is kept >= 0 (the back-EMF already damps the motor); a
    request that needs negative damping raises :class:`DesignError` — or, with ``allow_overdamped``, gets
    kd = 0 and the back-EMF's own damping (effective zeta = alpha / (2 omega) > zeta) — as does an
    unstable discrete loop."""
    if not (math.isfinite(zeta) and zeta > 0.0 and math.isfinite(omega) and omega > 0.0):
        raise DesignError(f"muscle {muscle.name}: position poles need zeta > 0 and omega > 0 rad/s, "
                          f"got zeta {zeta}, omega {omega}")
    act = muscle.actuator
    jt, rg, cm = act.total_inertia, act.gear_ratio, act.torque_constant
    ra, cf = act.resistance, act.gear_efficiency
    alpha = act.viscous_friction / (rg * cf * jt) + cm * cm / (ra * jt)  # Eq. 4.35, damping of theta_dot
    beta = cm / (ra * jt * rg)  # Eq. 4.35 / 5.4, input gain [rad/s^2 / V]
    kp = omega * omega / beta
    kd = (2.0 * zeta * omega - alpha) / beta
    if kd < 0.0 and allow_overdamped:
        kd, zeta = 0.0, alpha / (2.0 * omega)
    if kd < 0.0:
        raise DesignError(f"muscle {muscle.name}: position poles zeta {zeta:g}, omega {omega:g} rad/s ask "
                          f"for less damping than the motor's back-EMF gives ({alpha:.4g} 1/s); raise "
                          f"zeta*omega above {alpha / 2:.4g} rad/s")
    # discrete check on the full model with states (i_A, theta_dot, theta), force compensated
    a, b, _ = muscle_state_space(act, muscle.spindle_radius, 0.0)
    a3 = np.zeros((3, 3))
    a3[:2, :2] = a[:2, :2]
    a3[2, 1] = 1.0
    b3 = np.array([b[0], 0.0, 0.0])
    ad, bd = discretize_zoh(a3, b3, period)
    kx = np.array([0.0, kd, kp])
    pd = np.linalg.eigvals(ad - np.outer(bd, kx))
    if np.max(np.abs(pd)) >= 1.0:
        raise DesignError(f"muscle {muscle.name}: the position PD (kp {kp:.4g} V/rad, kd {kd:.4g} V s/rad) "
                          f"is unstable at the period {period:g} s (|z| = {np.max(np.abs(pd)):.4f}); lower "
                          "its omega")
    return PositionGains(kp=float(kp), kd=float(kd), ff=feedforward_gain(act, muscle.spindle_radius),
                         zeta=float(zeta), omega=float(omega), poles_discrete=_frozen(pd, complex))


def pd_force_gains(muscle: Muscle, kp: float, kd: float) -> PDForceGains:
    """PD force gains with the Eq. 5.5 feed-forward of ``muscle`` (``kp`` [V/N], ``kd`` [V s/N])."""
    ff = feedforward_gain(muscle.actuator, muscle.spindle_radius)
    return PDForceGains(kp=float(kp), kd=float(kd), ff=ff)


def _step_duration(poles: PoleSpec) -> float:
    """The simulated window [s]: 20 time constants of the slowest requested pole, within 1.5 s .. 10 s (long
    enough for the state-feedback design to settle, and for a PD baseline to come close)."""
    slowest = min(poles.zeta * poles.omega if poles.zeta <= 1.0 else
                  poles.omega * (poles.zeta - math.sqrt(poles.zeta ** 2 - 1.0)), -poles.pole3)
    return float(min(10.0, max(1.5, 20.0 / slowest)))


def tune_pd_to_peak(muscle: Muscle, target_peak: float, kd_ratio: float, period: float, duration: float,
                    step: tuple[float, float] | None = None, substeps: int = 10,
                    iterations: int = 40) -> PDForceGains:
    """The PD baseline with the same peak commanded voltage [V] as a given design on ``step`` (default: the
    muscle's large test step, :func:`design_steps`).

    ``kd = kd_ratio * kp`` ([s], a derivative time); ``kp`` is found by bisection on the peak commanded
    (unclamped) voltage of the simulated step, which grows monotonically with ``kp``.  Matching the commanded
    rather than the applied peak keeps the comparison meaningful when both designs saturate.  The peak of
    this PD law comes at the step (the error only shrinks afterwards), so the first 0.5 s of the window are
    simulated; ``kp`` is converged to a relative 1e-7.
    """
    ff = feedforward_gain(muscle.actuator, muscle.spindle_radius)
    f0, f1 = design_steps(muscle)["large"] if step is None else step
    window = min(duration, 0.5)

    def peak(kp: float) -> float:
        r = sr.simulate_force_step(muscle, sr.PD_FORCE, (kp, kd_ratio * kp, ff), f0, f1, period=period,
                                   duration=window, substeps=substeps)
        return r.figures.peak_command

    lo, hi = 0.0, 1.0
    if peak(lo) >= target_peak:
        return PDForceGains(kp=0.0, kd=0.0, ff=ff)
    while peak(hi) < target_peak:
        hi *= 2.0
        if hi > 1e6:
            raise DesignError(f"muscle {muscle.name}: no PD gain reaches a peak voltage of "
                              f"{target_peak:.3g} V")
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if peak(mid) < target_peak:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-7 * hi:
            break
    kp = 0.5 * (lo + hi)
    return PDForceGains(kp=float(kp), kd=float(kd_ratio * kp), ff=ff)


# ------------------------------------------------------------------------------------ build, then solve
@dataclass(frozen=True)
class ForceDesignProblem:
    """Everything one muscle's design needs (see :func:`build_force_design`); inspect before solving."""

    muscle: Muscle
    model: MuscleStateSpace
    period: float
    poles: PoleSpec
    pd_kd_ratio: float
    pd_kp: float | None
    position_zeta: float
    position_omega: float
    substeps: int = 10
    steps: bool = True


@dataclass(frozen=True)
class ForceDesign:
    """The solved design of one muscle: model, state feedback, baselines and step responses.

    ``steps`` maps ``"small"`` (5 -> 10 N) and ``"large"`` (5 -> 80 N) to the state-feedback responses,
    ``pd_steps`` the same for the PD baseline (empty if steps were not simulated).  ``warnings`` are
    messages for the user (e.g. a design that saturates for most of its rise).
    """

    name: str
    model: MuscleStateSpace
    state_feedback: StateFeedbackDesign
    pd: PDForceGains
    position: PositionGains
    poles_spec: PoleSpec
    steps: dict[str, sr.StepResponse]
    pd_steps: dict[str, sr.StepResponse]
    warnings: tuple[str, ...]

    @property
    def period(self) -> float:
        return self.state_feedback.period


def build_force_design(muscle: Muscle, period: float, poles: PoleSpec, *,
                       operating_force: float | None = None, pd_kd_ratio: float = 0.002,
                       pd_kp: float | None = None, position_zeta: float = 1.0, position_omega: float = 100.0,
                       substeps: int = 10, steps: bool = True) -> ForceDesignProblem:
    """Build one muscle's design problem: validate the inputs and the model (Eq. 4.33 at ``operating_force``).

    ``period`` [s] the ECU period, ``poles`` the closed-loop poles, ``pd_kd_ratio`` [s] the PD baseline's
    derivative time kd/kp, ``pd_kp`` [V/N] its proportional gain (``None``: tuned to the state-feedback
    design's peak voltage, :func:`tune_pd_to_peak`), ``position_zeta``/``position_omega`` [rad/s] the actuator
    position PD's poles, ``substeps`` plant sub-steps per period in the step responses, ``steps`` whether to
    simulate the step responses of Fig. 5.3 (and check the saturation warning).
    """
    if not (isinstance(period, int | float) and math.isfinite(period) and 0.0 < period <= MAX_ECU_PERIOD):
        raise DesignError(f"--period must be a positive number of seconds, at most {MAX_ECU_PERIOD:g} s "
                          f"(an ECU period), got {period}")
    poles.validate()
    if not (math.isfinite(pd_kd_ratio) and pd_kd_ratio >= 0.0):
        raise DesignError(f"the PD baseline's derivative time kd/kp must be >= 0 s, got {pd_kd_ratio}")
    if pd_kp is not None and not (math.isfinite(pd_kp) and pd_kp >= 0.0):
        raise DesignError(f"the PD baseline's kp must be >= 0 V/N, got {pd_kp}")
    if substeps < 1:
        raise DesignError(f"substeps must be at least 1, got {substeps}")
    model = build_muscle_model(muscle, operating_force)
    return ForceDesignProblem(muscle=muscle, model=model, period=float(period), poles=poles,
                              pd_kd_ratio=float(pd_kd_ratio), pd_kp=None if pd_kp is None else float(pd_kp),
                              position_zeta=float(position_zeta), position_omega=float(position_omega),
                              substeps=int(substeps), steps=steps)


def solve_force_design(problem: ForceDesignProblem) -> ForceDesign:
    """Solve a :class:`ForceDesignProblem`: the state feedback, the baselines and the steps of Fig. 5.3.

    The PD baseline's kp is tuned (:func:`tune_pd_to_peak`) to the state-feedback design's peak commanded
    voltage on the large test step (:func:`design_steps`), so the two are compared at the same peak voltage.
    """
    pr = problem
    m = pr.muscle
    tests = design_steps(m)
    sf = design_state_feedback(pr.model, pr.period, pr.poles)
    position = position_pd_gains(m, pr.period, pr.position_zeta, pr.position_omega,
                                 allow_overdamped=True)
    warnings: list[str] = []
    steps: dict[str, sr.StepResponse] = {}
    pd_steps: dict[str, sr.StepResponse] = {}
    duration = _step_duration(pr.poles)
    sf_gains = (*sf.k, sf.V)
    if pr.steps or pr.pd_kp is None:
        steps["large"] = sr.simulate_force_step(m, sr.STATE_FEEDBACK, sf_gains, *tests["large"], period=pr.period,
                                                duration=duration, substeps=pr.substeps)
    if pr.pd_kp is None:
        pd = tune_pd_to_peak(m, steps["large"].figures.peak_command, pr.pd_kd_ratio, pr.period, duration,
                             substeps=pr.substeps)
    else:
        pd = pd_force_gains(m, pr.pd_kp, pr.pd_kd_ratio * pr.pd_kp)
    if pr.steps:
        steps["small"] = sr.simulate_force_step(m, sr.STATE_FEEDBACK, sf_gains, *tests["small"], period=pr.period,
                                                duration=duration, substeps=pr.substeps)
        for key, (f0, f1) in tests.items():
            pd_steps[key] = sr.simulate_force_step(m, sr.PD_FORCE, (pd.kp, pd.kd, pd.ff), f0, f1,
                                                   period=pr.period, duration=duration, substeps=pr.substeps)
        w = saturation_warning(pr, steps["large"], duration)
        if w:
            warnings.append(w)
    else:
        steps = {}  # only what the gains needed was simulated
    pair_re = min(abs(x.real) for x in sf.poles[:2])
    if -pr.poles.pole3 < pair_re:
        warnings.append(f"muscle {m.name}: --pole3 {pr.poles.pole3:g} rad/s lies right of the pole pair "
                        f"(real part -{pair_re:g} rad/s); the design of Section 5.1.2 places it left")
    return ForceDesign(name=m.name, model=pr.model, state_feedback=sf, pd=pd, position=position,
                       poles_spec=pr.poles, steps=steps, pd_steps=pd_steps, warnings=tuple(warnings))


def saturation_warning(problem: ForceDesignProblem, large: sr.StepResponse, duration: float) -> str | None:
    """A message if the large test step spends most of its rise at the voltage limit, or ``None``.

    It names the pole whose slowing (by 30 %) reduces that time most and suggests a value for it, found by
    bisection on that pole alone, at which the step is at the limit for at most half of its rise.
    """
    frac = large.figures.saturated_fraction
    if not (math.isfinite(frac) and frac > SATURATION_WARNING_FRACTION):
        return None
    pr = problem
    p = pr.poles
    m = pr.muscle

    def spec(knob: str, scale: float) -> PoleSpec:
        if knob == "--omega":
            return PoleSpec(p.zeta, scale * p.omega, p.pole3)
        return PoleSpec(p.zeta, p.omega, scale * p.pole3)

    def saturated(knob: str, scale: float) -> float:
        trial = spec(knob, scale)
        try:
            sf = design_state_feedback(pr.model, pr.period, trial)
        except DesignError:
            return math.inf
        r = sr.simulate_force_step(m, sr.STATE_FEEDBACK, (*sf.k, sf.V), *design_steps(m)["large"], period=pr.period,
                                   duration=max(duration, _step_duration(trial)), substeps=pr.substeps)
        f = r.figures.saturated_fraction
        return f if math.isfinite(f) else math.inf

    best = min(("--omega", "--pole3"), key=lambda knob: saturated(knob, 0.7))
    now = p.omega if best == "--omega" else p.pole3
    f0, f1 = design_steps(m)["large"]
    msg = (f"muscle {m.name}: the {f0:g} -> {f1:g} N step holds the voltage at its "
           f"{large.voltage_limit:g} V limit for {frac:.0%} of its rise; slow down {best} "
           f"(now {now:g} rad/s)")
    lo, hi = 0.1, 1.0  # scale factors: saturated(lo) should be acceptable, saturated(hi) is not
    if saturated(best, lo) > SATURATION_WARNING_FRACTION:
        return msg
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        if saturated(best, mid) > SATURATION_WARNING_FRACTION:
            hi = mid
        else:
            lo = mid
    return msg + f", e.g. {best} {_suggestion(lo * now, now)}"


def _suggestion(value: float, now: float) -> str:
    """``value`` with the fewest significant digits (2 to 6) that still differ from ``now`` when printed."""
    for digits in range(2, 7):
        text = f"{float(f'{value:.{digits}g}'):g}"
        if text != f"{now:g}":
            return text
    return f"{value:.6g}"
