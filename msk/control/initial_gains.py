"""Starting gains for a new robot (``msk robot init-control``): every control.toml section the controllers
read, derived from the robot description itself, each value with its unit and the rule behind it.

    from msk.control.initial_gains import initial_gains
    ig = initial_gains(robot)            # InitialGains
    ig.value("backstepping.Kd")          # [Nm s/rad] per DoF
    ig.toml()                            # the dict tomli-w writes as control.toml

What is measured on the robot (:class:`RobotFigures`): the mass matrix H(q) and the gravity torque
tau_G(q) over poses sampled uniformly in robot.toml's workspace (Pinocchio, :mod:`msk.model.skeleton`),
the geometric muscle Jacobian L(q) over the same poses (:class:`msk.model.path.MusclePaths`), each
muscle's voltage-limited force rate K R_S theta_dot_max and its motor's mechanical time constant, the CAN
bus load per host rate (:mod:`msk.deploy.busload`), the friction preset and the joint sensors.

The rules, from the inside out (the thesis' DSC stability conditions, Eq. 6.62-6.66, only ask mu_i small
enough, Kd, Lambda_2 large enough and Lambda_3 > 0; they give no numbers, so each rule names where its
number comes from):

* periods: the ECU period of Section 3.5 (1 ms); the host period the shortest multiple of it at which
  the worst-case bus load stays below 70 % (msk deploy bus-load's warning).
* force loop (``[force_control]``, Eq. 5.9, 5.13): omega_i proportional to the muscle's voltage-limited
  force rate K R_S theta_dot_max, with the ratio of the Anthrob's tuned designs (msk tune-force).
* DSC filters (Eq. 6.45): mu_1 = 4 host periods (phi_1 is a staircase at the host rate), mu_2 = mu_1 / 2.
* Lambda_3 (Eq. 6.52): the motor's own mechanical pole c_M^2 / (R_A J_T), at most 0.5 / ECU period.
* Lambda_2 (Eq. 6.50): one rate for every muscle, the median force-loop omega, at most 1 / (3 mu_1) so
  the filter stays three times faster than the force error it differentiates.
* Lambda_1 (Eq. 6.21): Lambda_2 / 1.5 (time-scale separation of the skeleton and force levels).
* Kd (Eq. 6.21): critically damped r-dynamics, Kd_i = Lambda_1 max_q H_ii(q); at least the torque that
  holds the default preset's static friction at the target error; at most 0.5 H_ii,min / T_host (the
  explicit damping of one host period).
* reference filter (Eq. 5.37-5.39), CFC (Eq. 5.35), CMV (Eq. 5.27), adaptive networks (Eq. 7.9-7.15),
  high-gain observer (Eq. 8.2), collect: see each rule's text.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from msk.core.arrays import readonly as _ro
from msk.core.errors import InputError

if TYPE_CHECKING:
    from msk.model.robot import Robot

Array = NDArray[np.float64]

#: ECU period of Section 3.5 [s] (the 1 kHz low-level loop).
ECU_PERIOD = 1e-3
#: Largest worst-case CAN bus load msk accepts for the host period (msk deploy bus-load warns above).
BUS_LOAD_LIMIT = 0.70
#: Host periods considered, as multiples of the ECU period.
HOST_MULTIPLES = tuple(range(2, 11))
#: Force-loop omega per unit of voltage-limited force rate [1/N]: the Anthrob's tuned [force_control]
#: designs (omega 14, 11, 18, 9, 4.5 rad/s for force rates 245, 196, 313, 163, 91 N/s) all sit at 0.049-0.058.
FORCE_OMEGA_PER_RATE = 0.057
#: Damping ratio of the force loop (the gearbox efficiency switch of Eq. 4.26; robots/anthrob/control.toml).
FORCE_ZETA = 1.1
#: Filter time constant mu_1 in host periods, and mu_2 / mu_1.
MU1_HOST_PERIODS = 4.0
MU2_OVER_MU1 = 0.5
#: Lambda_2 <= 1 / (SEPARATION_FILTER mu_1); Lambda_1 = Lambda_2 / SEPARATION_LEVELS.
SEPARATION_FILTER = 3.0
SEPARATION_LEVELS = 1.5
#: Lambda_3 <= LAMBDA3_ECU / ECU period.
LAMBDA3_ECU = 0.5
#: Kd_i / H_ii <= KD_HOST / host period.
KD_HOST = 0.5
#: The joint error the friction floor of Kd is designed for [rad].
DEFAULT_ERROR_TARGET = 0.01
#: Reference filter bandwidth = Lambda_1 / REFERENCE_SEPARATION, damping REFERENCE_ZETA.
REFERENCE_SEPARATION = 7.0
REFERENCE_ZETA = 0.9
#: Fallback bounds where robot.toml's friction presets give nothing to learn.
JOINT_BOUND_GRAVITY_FRACTION = 0.02
MUSCLE_BOUND_FRACTION = 0.25
#: Table B.8's learning factors and the output ranges they were given for (Gamma scales with the range).
TABLE_B8_JOINT = (-0.005, 0.04)      # Gamma_JF [-], bound [Nm]
TABLE_B8_MUSCLE = (60.0, 50.0)       # Gamma_MF [-], median force_max of the Anthrob [N]
SIGMA = 0.1                          # sigma-modification [1/s], Tables B.4, B.6, B.8
#: Collect: force loop omega bounded by the ECU period, force band held by the hand [N].
COLLECT_OMEGA_ECU = 0.1
COLLECT_FORCE_BAND = 2.0


@dataclass(frozen=True)
class Gain:
    """One control.toml value: ``key`` (dotted, e.g. ``backstepping.Kd``), ``value`` (a number, a list per
    DoF or per muscle, or a string), ``unit`` and the ``rule`` that gave it (with its thesis equation)."""

    key: str
    value: Any
    unit: str
    rule: str


@dataclass(frozen=True)
class Check:
    """A condition the gains must meet (time-scale separation, observer stability): ``ok`` and a text."""

    name: str
    ok: bool
    text: str


@dataclass(frozen=True, eq=False)
class RobotFigures:
    """What the rules read off the robot (arrays in robot order; units in brackets).

    ``H_diag_max``/``H_diag_min`` (nv,) [kg m^2] the extremes of H_ii(q) over the sampled poses,
    ``H_eig_max``/``H_eig_min`` [kg m^2], ``H_rest``/``tau_G_rest`` at the neutral pose [kg m^2]/[Nm],
    ``tau_G_max`` (nv,) [Nm] max |tau_G| over the poses, ``lever_max`` (m,) [m] max |L| entry per muscle,
    ``force_rate`` (m,) [N/s] K R_S theta_dot_max, ``motor_pole`` (m,) [1/s] c_M^2 / (R_A J_T),
    ``bus_load`` {host period [s]: worst-case load [-]}.
    """

    poses: int
    H_diag_max: Array
    H_diag_min: Array
    H_eig_max: float
    H_eig_min: float
    H_rest: Array
    tau_G_rest: Array
    tau_G_max: Array
    lever_max: Array
    force_rate: Array
    motor_pole: Array
    bus_load: Mapping[float, float]


@dataclass(frozen=True, eq=False)
class InitialGains:
    """The result of :func:`initial_gains`: the gains in control.toml order, the figures, the checks."""

    robot: str
    gains: tuple[Gain, ...]
    figures: RobotFigures
    checks: tuple[Check, ...]

    def gain(self, key: str) -> Gain:
        for g in self.gains:
            if g.key == key:
                return g
        raise KeyError(f"no gain {key!r}; have {', '.join(g.key for g in self.gains)}")

    def value(self, key: str) -> Any:
        return self.gain(key).value

    def toml(self) -> dict[str, Any]:
        """The nested dict of control.toml (what ``tomli_w.dumps`` writes)."""
        out: dict[str, Any] = {}
        for g in self.gains:
            *path, name = g.key.split(".")
            tab = out
            for p in path:
                tab = tab.setdefault(p, {})
            tab[name] = g.value
        return out


def _sig(x: float, digits: int = 2) -> float:
    """``x`` rounded to ``digits`` significant digits (a gain is a starting value, not a measurement)."""
    if x == 0 or not math.isfinite(x):
        return float(x)
    return float(round(x, digits - 1 - int(math.floor(math.log10(abs(x))))))


def _sigs(a: Array) -> list[float]:
    return [_sig(float(x)) for x in a]


def _fmt(a: Any) -> str:
    if isinstance(a, list):
        return "[" + ", ".join(_fmt(x) for x in a) + "]"
    if isinstance(a, float):
        return f"{a:.3g}"
    return str(a)


def robot_figures(robot: Robot, poses: int = 200, seed: int = 0) -> RobotFigures:
    """Sample ``poses`` poses of the workspace and measure H, tau_G (Eq. 4.16), L (Eq. 4.39) on them, and the
    actuators' force rate and mechanical pole (Eq. 4.18-4.28); see :class:`RobotFigures` for units."""
    from msk.deploy.busload import bus_load
    from msk.model.path import MusclePaths
    from msk.model.workspace import Workspace

    if poses < 1:
        raise InputError(f"poses must be at least 1, got {poses}")
    sk = robot.skeleton
    alphas = np.vstack([sk.neutral()[None, :], Workspace(robot).sample(np.random.default_rng(seed), poses)])
    H = np.array([sk.mass_matrix(a) for a in alphas])
    G = np.array([sk.gravity(a) for a in alphas])
    paths = MusclePaths(robot)
    L = np.array([paths.jacobian(a) for a in alphas])
    diag = np.diagonal(H, axis1=1, axis2=2)
    eig = np.linalg.eigvalsh(H)
    rate, pole = [], []
    for m in robot.muscles:
        a = m.actuator
        spindle_speed = a.voltage_limit / a.torque_constant / a.gear_ratio  # no-load [rad/s] at the spindle
        rate.append(m.spring.stiffness * m.spindle_radius * spindle_speed)
        pole.append(a.torque_constant ** 2 / (a.resistance * a.total_inertia))
    loads = {k * ECU_PERIOD: float(bus_load(robot, 1.0 / (k * ECU_PERIOD))["load_worst"]) for k in HOST_MULTIPLES}
    return RobotFigures(
        poses=len(alphas), H_diag_max=_ro(diag.max(0)), H_diag_min=_ro(diag.min(0)),
        H_eig_max=float(eig.max()), H_eig_min=float(eig.min()), H_rest=_ro(H[0]), tau_G_rest=_ro(G[0]),
        tau_G_max=_ro(np.abs(G).max(0)), lever_max=_ro(np.abs(L).max(axis=(0, 2))),
        force_rate=_ro(np.array(rate)), motor_pole=_ro(np.array(pole)), bus_load=loads)


def initial_gains(robot: Robot, *, poses: int = 200, seed: int = 0, friction: str | None = None,
                  error_target: float = DEFAULT_ERROR_TARGET) -> InitialGains:
    """Starting gains of every controller for ``robot`` (the rules of the module docstring).

    ``poses`` workspace samples (seed ``seed``), ``friction`` the preset the robot will run with (default:
    robot.toml's default), ``error_target`` [rad] the joint error the friction floor of Kd is sized for.
    """
    from msk.model.workspace import Workspace

    if not error_target > 0:
        raise InputError(f"error_target must be positive, got {error_target}")
    fig = robot_figures(robot, poses, seed)
    preset = robot.friction_preset(friction)
    gains: list[Gain] = []
    checks: list[Check] = []
    add = gains.append
    m = len(robot.muscles)

    # ---- periods (Section 3.5)
    T_ecu = ECU_PERIOD
    fitting = [T for T, load in sorted(fig.bus_load.items()) if load <= BUS_LOAD_LIMIT]
    if not fitting:
        raise InputError(f"robot {robot.name}: {m} muscles load the 1 Mbit/s bus beyond "
                         f"{BUS_LOAD_LIMIT:.0%} even at a {max(fig.bus_load) * 1e3:.0f} ms host period; "
                         "split the muscles over several buses")
    T_host = fitting[0]
    add(Gain("periods.host", T_host, "s",
             f"the shortest multiple of the ECU period whose worst-case CAN load stays <= {BUS_LOAD_LIMIT:.0%}: "
             f"{fig.bus_load[T_host]:.1%} at {1 / T_host:.0f} Hz for {m} muscles (Section 3.5, msk deploy "
             "bus-load)"))
    add(Gain("periods.ecu", T_ecu, "s", "the 1 kHz low-level loop of Section 3.5"))

    # ---- force loop (Eq. 5.9, 5.13)
    omega_f = np.array([_sig(FORCE_OMEGA_PER_RATE * r) for r in fig.force_rate])
    omega_top = _sig(float(np.median(omega_f)))
    add(Gain("force_control.zeta", FORCE_ZETA, "-",
             "slightly over-damped: the gearbox efficiency switch of Eq. 4.26 would hold an overshoot above "
             "the reference"))
    add(Gain("force_control.omega", omega_top, "rad/s",
             f"the median of the muscles' omega_i = {FORCE_OMEGA_PER_RATE} 1/N x K R_S theta_dot_max "
             f"(voltage-limited force rate {_fmt(_sigs(fig.force_rate))} N/s; the ratio of the Anthrob's tuned "
             "designs, Fig. 5.3d)"))
    add(Gain("force_control.pole3", _sig(-3.0 / T_ecu), "rad/s",
             "e^-3 per ECU period, near the motor's current dynamics: little current feedback"))
    for mu, w in zip(robot.muscles, omega_f, strict=True):
        if w != omega_top:
            add(Gain(f"force_control.muscles.{mu.name}.omega", float(w), "rad/s",
                     f"{FORCE_OMEGA_PER_RATE} 1/N x its force rate"))

    # ---- DSC filters, Lambda_3, Lambda_2, Lambda_1 (Section 6.2)
    mu1 = _sig(MU1_HOST_PERIODS * T_host)
    mu2 = _sig(MU2_OVER_MU1 * mu1)
    lam3 = np.array([_sig(min(p, LAMBDA3_ECU / T_ecu)) for p in fig.motor_pole])
    lam2_force = float(np.median(omega_f))
    lam2 = _sig(min(lam2_force, 1.0 / (SEPARATION_FILTER * mu1)))
    lam1 = _sig(lam2 / SEPARATION_LEVELS)

    # ---- Kd (Eq. 6.21)
    tau_s = max(preset.joint.static, preset.joint.coulomb)
    kd_crit = lam1 * fig.H_diag_max
    kd_floor = tau_s / (lam1 * error_target)
    kd_cap = KD_HOST * fig.H_diag_min / T_host
    kd = np.array(_sigs(np.minimum(np.maximum(kd_crit, kd_floor), kd_cap)))
    reason = []
    for i in range(robot.skeleton.nv):
        if kd[i] == _sig(kd_cap[i]) and kd_cap[i] < max(kd_crit[i], kd_floor):
            reason.append("cap")
        elif kd_floor > kd_crit[i]:
            reason.append("friction")
        else:
            reason.append("critical")
    add(Gain("trajectory.P", _sig((lam1 / REFERENCE_SEPARATION) ** 2), "1/s^2",
             f"reference filter (Eq. 5.37) at omega_ref = Lambda1 / {REFERENCE_SEPARATION:g} = "
             f"{lam1 / REFERENCE_SEPARATION:.3g} rad/s: the reference moves well inside the tracking bandwidth"))
    add(Gain("trajectory.D", _sig(2 * REFERENCE_ZETA * lam1 / REFERENCE_SEPARATION), "1/s",
             f"2 zeta omega_ref, zeta = {REFERENCE_ZETA} (Eq. 5.37)"))
    add(Gain("cfc.P", _sig(lam2 ** 2), "1/s^2",
             f"critically damped error dynamics (Eq. 5.36) at the force loop's rate Lambda2 = {lam2:g} 1/s: "
             "CFC neglects the force loop, so it must not ask for a faster motion"))
    add(Gain("cfc.D", _sig(2 * lam2), "1/s", "2 x Lambda2 (zeta = 1, Eq. 5.36)"))
    add(Gain("cmv.P", _sig(lam1 / 2), "1/s",
             "Lambda1 / 2: CMV (Eq. 5.27) has no force feedback, the spring's stretch lags its position command"))
    labels = [j.name if j.nv == 1 else f"{j.name}[{k}]" for j in robot.joints for k in range(j.nv)]
    kd_text = "; ".join(f"{lab}: {kd[i]:g} ({reason[i]})" for i, lab in enumerate(labels))
    add(Gain("backstepping.Kd", [float(x) for x in kd], "Nm s/rad",
             f"critically damped r-dynamics H r' = -Kd r (double pole at -Lambda1): Kd_i = Lambda1 max_q H_ii = "
             f"{_fmt(_sigs(kd_crit))}; at least the static friction of preset {preset.name!r} "
             f"({tau_s:g} Nm) at the target error, tau_s / (Lambda1 {error_target:g} rad) = {kd_floor:.3g}; at "
             f"most {KD_HOST} H_ii,min / T_host = {_fmt(_sigs(kd_cap))} (Eq. 6.21, 6.64). Per DoF: {kd_text}"))
    add(Gain("backstepping.Lambda1", lam1, "1/s",
             f"Lambda2 / {SEPARATION_LEVELS:g}: the skeleton level slower than the force level it commands "
             "(Eq. 6.21)"))
    add(Gain("backstepping.Lambda2", lam2, "1/s",
             f"one force-error rate for every muscle (Eq. 6.50): the median force-loop omega {lam2_force:.3g} "
             f"rad/s, at most 1 / ({SEPARATION_FILTER:g} mu1) = {1 / (SEPARATION_FILTER * mu1):.3g} 1/s"))
    add(Gain("backstepping.Lambda3", [float(x) for x in lam3], "1/s",
             f"the motor's own mechanical pole c_M^2 / (R_A J_T) = {_fmt(_sigs(fig.motor_pole))} 1/s (Eq. 6.52), at "
             f"most {LAMBDA3_ECU} / T_ecu = {LAMBDA3_ECU / T_ecu:g} 1/s"))
    add(Gain("dsc.mu1", mu1, "s",
             f"{MU1_HOST_PERIODS:g} host periods: phi_1 arrives as a {T_host * 1e3:g} ms staircase, the filter "
             "(Eq. 6.45) smooths it before its derivative (Eq. 6.47) is used"))
    add(Gain("dsc.mu2", mu2, "s", f"mu1 x {MU2_OVER_MU1:g}: the inner filter faster than the outer (Eq. 6.62-6.63)"))

    # ---- time-scale separation checks
    sk = robot.skeleton
    rate_max = 0.0
    for a in Workspace(robot).sample(np.random.default_rng(seed + 1), 50):
        rate_max = max(rate_max, float(np.max(np.real(np.linalg.eigvals(np.linalg.solve(sk.mass_matrix(a),
                                                                                       np.diag(kd)))))))
    checks.append(Check("mu1 >= 2 T_host", mu1 >= 2 * T_host - 1e-12,
                        f"mu1 = {mu1 * 1e3:g} ms vs host period {T_host * 1e3:g} ms"))
    checks.append(Check("mu2 >= 5 T_ecu", mu2 >= 5 * T_ecu - 1e-12,
                        f"mu2 = {mu2 * 1e3:g} ms vs ECU period {T_ecu * 1e3:g} ms"))
    checks.append(Check("Lambda2 <= 1/(3 mu1)", lam2 <= 1 / (SEPARATION_FILTER * mu1) + 1e-9,
                        f"Lambda2 = {lam2:g} 1/s vs filter bandwidth 1/mu1 = {1 / mu1:g} 1/s"))
    checks.append(Check("Lambda3 >= 1/mu2", bool(np.all(lam3 >= 1 / mu2 * 0.5)),
                        f"Lambda3 {min(lam3):g}..{max(lam3):g} 1/s vs 1/mu2 = {1 / mu2:g} 1/s (within 2x)"))
    checks.append(Check("eig(H^-1 Kd) T_host <= 1", rate_max * T_host <= 1.0,
                        f"the fastest skeleton-level rate over the workspace {rate_max:.3g} 1/s x {T_host * 1e3:g} ms "
                        f"= {rate_max * T_host:.2f}"))

    # ---- adaptive friction compensation (Eq. 7.9-7.15, 7.31)
    jb = max((p.joint.coulomb for p in robot.friction.values()), default=0.0)
    if jb > 0:
        jb_text = f"the largest Coulomb joint friction of robot.toml's presets ({jb:g} Nm)"
    else:
        jb = _sig(JOINT_BOUND_GRAVITY_FRACTION * float(fig.tau_G_max.max()))
        jb_text = (f"no preset has joint friction: {JOINT_BOUND_GRAVITY_FRACTION:.0%} of the largest gravity "
                   f"torque over the workspace ({float(fig.tau_G_max.max()):.3g} Nm)")
    add(Gain("adaptive.joint_friction.gamma", _sig(TABLE_B8_JOINT[0] * jb / TABLE_B8_JOINT[1]), "-",
             f"Table B.8's {TABLE_B8_JOINT[0]} for a {TABLE_B8_JOINT[1]} Nm bound, scaled with this bound "
             "(Eq. 7.13; msk adapts with |Gamma|)"))
    add(Gain("adaptive.joint_friction.sigma", SIGMA, "1/s", "sigma-modification of Tables B.4, B.6, B.8 (Eq. 7.15)"))
    add(Gain("adaptive.joint_friction.bound", [-float(jb), float(jb)], "Nm", jb_text))
    mb = max((p.muscle.coulomb for p in robot.friction.values()), default=0.0)
    mb_text = (f"the largest tendon friction coefficient of robot.toml's presets ({mb:g})" if mb > 0 else
               f"no preset has tendon friction: Table B.8's {MUSCLE_BOUND_FRACTION:g}")
    mb = min(mb, 0.5) if mb > 0 else MUSCLE_BOUND_FRACTION
    fmed = float(np.median([mu.force_max for mu in robot.muscles]))
    add(Gain("adaptive.muscle_friction.gamma", _sig(TABLE_B8_MUSCLE[0] * fmed / TABLE_B8_MUSCLE[1]), "-",
             f"Table B.8's {TABLE_B8_MUSCLE[0]:g} for the Anthrob's median force_max {TABLE_B8_MUSCLE[1]:g} N, "
             f"scaled with this robot's {fmed:g} N (Eq. 7.31)"))
    add(Gain("adaptive.muscle_friction.sigma", SIGMA, "1/s", "as the joint networks (Eq. 7.15)"))
    add(Gain("adaptive.muscle_friction.bound_fraction", [0.0, float(mb)], "-", f"of force_max: {mb_text}"))
    add(Gain("adaptive.muscle_friction.input", "force", "-",
             "the thesis' force-input networks f_F(f) (msk's length-rate networks diverge where the preset has "
             "no tendon friction to learn; measured on the Anthrob)"))

    # ---- high-gain observer (Eq. 8.1-8.2)
    slow = [j for j in robot.joints if (s := robot.sensors.joints.get(j.name)) is not None
            and (s.rate < 1.0 / T_host or not s.velocity)]
    if slow:
        rates = [robot.sensors.joints[j.name].rate for j in slow]
        h1 = _sig(min(rates))
        w_ref = lam1 / REFERENCE_SEPARATION
        h2 = _sig(h1 * w_ref)
        age = max(robot.sensors.joints[j.name].latency + 1.0 / robot.sensors.joints[j.name].rate for j in slow) \
            + T_host
        noise = max(robot.sensors.joints[j.name].noise for j in slow)
        add(Gain("observer.h1", h1, "1/s",
                 f"the slowest observed sensor rate ({min(rates):g} Hz): one sample period's correction removes "
                 "about the whole angle error, faster would only pass the sensor noise (Eq. 8.2)"))
        add(Gain("observer.h2", h2, "1/s^2",
                 f"h1 x omega_ref ({w_ref:.3g} rad/s): the slow pole h2/h1 at the reference's bandwidth, so the "
                 f"velocity follows the reference's accelerations and averages the {noise:g} rad sensor noise"))
        add(Gain("observer.joints", [j.name for j in slow], "-",
                 "joints whose sensor is slower than the host or reports no velocity (robot.toml [sensors])"))
        checks.append(Check("observer age < h1/h2", age < h1 / h2,
                            f"the oldest sample's age {age * 1e3:.3g} ms vs h1/h2 = {h1 / h2 * 1e3:.3g} ms "
                            "(predict mode: trace -h1 + h2 age < 0)"))

    # ---- collect (Section 4.3.2)
    w_col = _sig(COLLECT_OMEGA_ECU / T_ecu)
    kl = max(mu.spring.stiffness * lv for mu, lv in zip(robot.muscles, fig.lever_max, strict=True))
    hand = _sig(COLLECT_FORCE_BAND * w_col / kl)
    add(Gain("collect.force_omega", w_col, "rad/s",
             f"{COLLECT_OMEGA_ECU:g} / T_ecu: sampling holds small forces far from the voltage limit, so the loop "
             "may be as fast as the ECU period allows"))
    add(Gain("collect.hand_speed", hand, "rad/s",
             f"the joint speed at which the stiffest, longest-lever muscle's length change K |L| v "
             f"(K |L| = {kl:.3g} N/rad) stays within {COLLECT_FORCE_BAND:g} N of force error at omega "
             f"{w_col:g} rad/s"))
    return InitialGains(robot=robot.name, gains=tuple(gains), figures=fig, checks=tuple(checks))
