"""The simulated plant: skeleton, muscle paths, muscles, friction and the emulated ECUs' 1 kHz loop.

Model (thesis Chapter 4, Appendix A.5)
--------------------------------------
* Skeleton: H(alpha) a + C v + tau_G = tau (Eq. 4.14), forward dynamics by Pinocchio's ABA.
* Muscle paths: the exact shortest paths of :mod:`msk.model.wrapping` (straight lines, wraps around spheres
  and cylinders) give l(alpha) and L(alpha) (Eq. 4.44-4.46); joint torques tau = -L^T f (Eq. 4.52).
* Muscles: DC motor + gearbox + spindle (Eq. 4.18-4.28) with the gearbox efficiency switching of Eq. 4.26,
  full model with inductance (Eq. 4.33) or reduced (Eq. 4.35); the elastic element f = g(R_S theta + l - l0)
  (Eq. 4.29-4.30), linear or progressive, optionally with a cable compliance c in series (g^-1(f) + c f =
  R_S theta + l - l0, ``PlantOptions.tendon_compliance``); a slack tendon pulls nothing.  ``l0`` is each
  muscle's path length at the neutral pose (plus ``PlantOptions.length_offset``), so theta = 0 there means a
  just-taut tendon.
* Friction: joint friction by the extended Stribeck model (Eq. A.61) per velocity component; Coulomb
  friction in the tendon routing, proportional to the transmitted force (mu_c of Table B.3):
  f_load = f_drive (1 - mu_c sat(s/eps_t)), s the sliding velocity of the tendon towards the motor, with a
  linear zone of half width eps_t (``tendon_epsilon``) as in the extended Stribeck model.  The force sensor
  measures f_drive (driving end) or f_load (load end), Fig. 7.1.
* Joint limits: stiff spring-dampers beyond the robot's workspace ranges widened by ``limit_margin``.

Integration scheme (fixed step)
-------------------------------
The electrical time constant (60 us) and the stiction zone of Eq. A.61 (slope f_s/eps = 1000 Nm s/rad for
eps = 1e-5 rad/s) make the equations stiff.  Each substep of length h (the ECU period / ``substeps``):

1. kinematics, l, L and all forces at the start of the step (numba);
2. skeleton: a0 = ABA(alpha, v, tau); the stiff velocity-dependent terms are taken implicitly,
   (I + h H^-1 D) dv = h a0 (linearly implicit Euler).  For the friction laws D holds their *secant*
   conductance tau_F(v)/v >= 0 (f_s/eps inside the stiction zone), not their tangent slope: the Coulomb and
   Stribeck parts are discontinuous at v = 0, and with the secant the step can bring a sliding joint to
   rest inside the zone without overshooting into a sign-alternating limit cycle; hand and limit damping
   enter with their own coefficients;
   v+ = v + dv, then alpha+ = alpha (+) h v+ on the manifold (semi-implicit/symplectic Euler for the
   conservative part, exact quaternion exponential, Eq. A.43-A.44);
3. muscles: each actuator's linear 2x2 electromechanical system is solved exactly over h under the held
   voltage and spindle load (msk.model.actuator_dynamics), which is L-stable for the 60 us mode.

The ECU law runs once per ECU period before the substeps and holds its voltage (zero-order hold).  A
non-finite or diverging state raises :class:`~msk.core.errors.FaultError` (kind ``diverged``) before anything
non-finite reaches an output.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from msk.core.errors import FaultError, InputError
from msk.ecu import low_level as ll
from msk.model.muscle_geometry import muscle_arrays, paths_into
from msk.model.robot import Robot
from msk.model.tree import tree_from_skeleton
from msk.sim import kernels as kn


@dataclass
class PlantOptions:
    """Options of the simulated plant (all have defaults; see the module docstring for the model).

    friction: preset name of robot.toml ``[friction.NAME]`` (None: the robot's default);
    force_sensor: ``driving-end`` or ``load-end`` (None: the robot's [sensors] setting);
    muscle_model: ``full`` (with inductance, Eq. 4.33) or ``reduced`` (Eq. 4.35);
    substeps: plant substeps per ECU period; ecu_period [s];
    sensor_noise: apply the robot's sensor noise and quantisation (False: ideal sensors);
    tendon_epsilon [m/s]: half width of the linear zone of the tendon friction;
    limit_margin [rad]: joint stops lie this far outside the workspace ranges;
    limit_stiffness [Nm/rad], limit_damping [Nm s/rad]: the joint stops;
    velocity_bound [rad/s]: a joint faster than this is a diverged simulation;
    dynamics: ``compiled`` (msk's own RNEA-based forward dynamics, checked against Pinocchio to 1e-10, the
    whole host period in one compiled call) or ``pinocchio`` (Pinocchio's ABA and H^-1 called from a Python
    loop every substep; the same trajectory to rounding, about 2x slower).

    Plant deviations (``msk run --plant``, :mod:`msk.sim.deviation`; None: none), one entry per muscle or
    joint velocity component:
    tendon_friction [-]: mu_c of the routing friction added to the friction preset's (Section 6.1.4);
    tendon_compliance [m/N]: a cable compliance in series with the elastic element;
    length_offset [m]: each tendon's length error, added to l0 (Eq. 4.30; positive: a longer, slacker tendon);
    joint_offset (nv) [rad]: a constant offset of each joint sensor (a rotation vector for a spherical joint).
    """

    friction: str | None = None
    force_sensor: str | None = None
    muscle_model: str = "full"
    substeps: int = 1
    ecu_period: float = 1e-3
    sensor_noise: bool = True
    tendon_epsilon: float = 1e-3
    limit_margin: float = 0.2
    limit_stiffness: float = 50.0
    limit_damping: float = 0.5
    velocity_bound: float = 100.0
    dynamics: str = "compiled"
    tendon_friction: tuple[float, ...] | None = None
    tendon_compliance: tuple[float, ...] | None = None
    length_offset: tuple[float, ...] | None = None
    joint_offset: tuple[float, ...] | None = None

    def to_dict(self) -> dict[str, object]:
        return dict(self.__dict__)


@dataclass
class PlantState:
    """The plant's full state: time t [s], alpha (nq), v (nv), and per muscle i_A [A], theta [rad],
    theta_dot [rad/s]."""

    t: float
    alpha: np.ndarray
    v: np.ndarray
    current: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray


@dataclass
class TickRecord:
    """What one call of :meth:`Plant.run_ticks` produced, per ECU tick (rows) — for sensors and logs."""

    t: np.ndarray                       # (k,) time at the end of each tick [s]
    alpha: np.ndarray                   # (k, nq)
    v: np.ndarray                       # (k, nv)
    voltage: np.ndarray                 # (k, m) [V]
    f_drive: np.ndarray                 # (k, m) [N]
    f_load: np.ndarray                  # (k, m) [N]


class Plant:
    """The simulated robot with its emulated ECUs' low-level loop (see module docstring)."""

    def __init__(self, robot: Robot, options: PlantOptions | None = None) -> None:
        self.robot = robot
        self.options = opt = options or PlantOptions()
        if opt.muscle_model not in ("full", "reduced"):
            raise InputError(f"muscle model must be 'full' or 'reduced', got {opt.muscle_model!r}")
        if opt.dynamics not in ("compiled", "pinocchio"):
            raise InputError(f"dynamics must be 'compiled' or 'pinocchio', got {opt.dynamics!r}")
        if opt.substeps < 1:
            raise InputError(f"substeps must be >= 1, got {opt.substeps}")
        if not opt.ecu_period > 0:
            raise InputError(f"the ECU period must be positive, got {opt.ecu_period}")
        self.friction = robot.friction_preset(opt.friction)
        m = len(robot.muscles)
        for key in ("tendon_friction", "tendon_compliance", "length_offset"):
            val = getattr(opt, key)
            if val is not None and len(val) != m:
                raise InputError(f"plant option {key}: expected {m} entries (one per muscle), got {len(val)}")
        if opt.joint_offset is not None and len(opt.joint_offset) != robot.skeleton.nv:
            raise InputError(f"plant option joint_offset: expected {robot.skeleton.nv} entries, got "
                             f"{len(opt.joint_offset)}")
        self.force_sensor = opt.force_sensor or robot.sensors.force_sensor
        if self.force_sensor not in ("driving-end", "load-end"):
            raise InputError(f"force sensor must be driving-end or load-end, got {self.force_sensor!r}")
        sk = robot.skeleton
        self.model = sk.model
        self.data = sk.model.createData()
        self.tree = tree_from_skeleton(sk)
        from msk.sim.dynamics import body_inertias

        self._inertia = body_inertias(sk)
        self._gravity = np.array(sk.model.gravity.linear, dtype=float)
        nj = self.model.njoints
        m = len(robot.muscles)
        self.m, self.nq, self.nv = m, sk.nq, sk.nv
        self._rot = np.zeros((nj, 3, 3))
        self._pos = np.zeros((nj, 3))
        # geometry outputs (allocated before _build_muscles, which evaluates the neutral pose for l0)
        self.l = np.zeros(m)
        self.L = np.zeros((m, sk.nv))
        self._wstatus = np.zeros(m, dtype=np.int64)
        self._build_muscles()
        self._build_limits()
        jf = self.friction.joint
        self._jf = np.array([jf.viscous, jf.epsilon, jf.static, jf.coulomb, jf.stribeck_velocity,
                             jf.stribeck_exponent])
        self._full = opt.muscle_model == "full"
        # working arrays
        self.f_drive = np.zeros(m)
        self.f_load = np.zeros(m)
        self._tau = np.zeros(sk.nv)
        self._damp = np.zeros((sk.nv, sk.nv))
        self.tau_ext = np.zeros(sk.nv)
        self._hand_on = False
        self._hand_q = sk.neutral()
        self._hand_v = np.zeros(sk.nv)
        self._hand_k = 0.0
        self._hand_c = 0.0
        # ECU arrays
        self.mode = np.zeros(m, dtype=np.int64)
        self.gains = np.zeros((m, ll.G))
        self.gains[:, ll.G_VLIM] = self._mp[:, kn.MP_VLIM]
        self.gains[:, ll.G_FMAX] = np.array([mu.force_max for mu in robot.muscles])
        self.gains[:, ll.G_FMIN] = 0.0
        self.setpoint = np.zeros((m, ll.S))
        self.ecu_state = np.zeros((m, ll.X))
        self.enabled = np.zeros(m, dtype=np.bool_)
        self.voltage = np.zeros(m)
        self.meas = np.zeros((m, ll.M))
        self._theta_prev = np.full(m, np.nan)
        self._f_max_bound = 20.0 * np.array([mu.force_max for mu in robot.muscles]) + 100.0
        #: muscles whose tendon ruptured (:meth:`rupture`)
        self.ruptured = np.zeros(m, dtype=bool)
        self.state = PlantState(0.0, sk.neutral(), np.zeros(sk.nv), np.zeros(m), np.zeros(m), np.zeros(m))
        self._t0, self._ticks = 0.0, 0
        # run_period's argument groups (_kernel_args), the hand's (set_hand) and zero noise per tick count
        self._k_const: tuple | None = None  # type: ignore[type-arg]
        self._k_state_of: PlantState | None = None
        self._k_state: tuple = ()  # type: ignore[type-arg]
        self._zero_noise: dict[int, np.ndarray] = {}
        self._set_hand_args()
        self._update_geometry()

    # ---- construction ---------------------------------------------------------------------------------
    def _build_muscles(self) -> None:
        robot, sk = self.robot, self.robot.skeleton
        m = self.m
        tree = self.tree
        self._tree_i = tree.indices()
        mp = np.zeros((m, kn.N_MP))
        noise = self.options.sensor_noise
        counts = robot.sensors.encoder_counts if noise else 0
        geo = muscle_arrays(robot, tree)

        for i, mu in enumerate(robot.muscles):
            a = mu.actuator
            mp[i] = [a.resistance, a.inductance, a.torque_constant, a.total_inertia, a.gear_ratio,
                     a.gear_efficiency, a.viscous_friction, mu.spindle_radius, mu.spring.stiffness,
                     mu.spring.hardening, 0.0, self.friction.muscle.coulomb, a.voltage_limit,
                     (2 * np.pi / (counts * a.gear_ratio)) if counts > 0 else 0.0, geo.w_radius[i], 0.0]
            if self.options.tendon_friction is not None:
                mp[i, kn.MP_MUC] += self.options.tendon_friction[i]
                if not 0.0 <= mp[i, kn.MP_MUC] < 1.0:
                    raise InputError(f"muscle {mu.name}: routing friction mu_c = {mp[i, kn.MP_MUC]:g} (preset plus "
                                     "deviation) must be in [0, 1)")
            if self.options.tendon_compliance is not None:
                mp[i, kn.MP_CT] = self.options.tendon_compliance[i]
        self._mp = mp
        # the paths as the compiled kernels' arrays (msk.model.muscle_geometry.MuscleArrays)
        self._mus_i, self._mus_pts, self._w_rot = geo.mus_i, geo.mus_pts, geo.w_rot
        self._w_radius = geo.w_radius.copy()
        # l0: path lengths at the neutral pose
        self._geometry(sk.neutral())
        mp[:, kn.MP_L0] = self.l.copy()
        if self.options.length_offset is not None:
            mp[:, kn.MP_L0] += np.asarray(self.options.length_offset, dtype=float)

    def _build_limits(self) -> None:
        robot, sk = self.robot, self.robot.skeleton
        lim = np.zeros((self.model.njoints, 7))     # lo, hi (cone for spherical), axis (3), twist lo, hi
        lim[:, 0], lim[:, 1] = -np.inf, np.inf
        margin = self.options.limit_margin
        for j in sk.joints:
            rng = robot.ranges[j.name]
            if j.is_spherical:
                lim[j.index, 1] = rng.cone + margin
                lim[j.index, 2:5] = rng.axis
                lim[j.index, 5] = rng.twist_lower - margin
                lim[j.index, 6] = rng.twist_upper + margin
            else:
                lim[j.index, 0] = rng.lower - margin
                lim[j.index, 1] = rng.upper + margin
        self._lim = lim

    # ---- geometry -------------------------------------------------------------------------------------
    def _geometry(self, q: np.ndarray) -> None:
        t = self.tree
        paths_into(self._tree_i, t.axis, t.rot0, t.pos0, self._mus_i, self._mus_pts, self._w_rot, self._w_radius, q,
                   self._rot, self._pos, self.l, self.L, self._wstatus)

    def _update_geometry(self) -> None:
        self._geometry(self.state.alpha)
        self._forces()

    def _forces(self) -> None:
        s, t = self.state, self.tree
        lim = self._lim
        kn.plant_forces(self._mp, s.theta, self.l, self.L, s.v, s.alpha, t.kind, t.idx_q, t.idx_v, self._jf,
                        self.options.tendon_epsilon, lim[:, 0], lim[:, 1], lim[:, 2:7],
                        self.options.limit_stiffness, self.options.limit_damping,
                        self._hand_on, self._hand_q, self._hand_v, self._hand_k, self._hand_c, self.tau_ext,
                        self.f_drive, self.f_load, self._tau, self._damp)

    # ---- tendon faults (--inject rupture / slip) ----------------------------------------------------------
    def rupture(self, i: int) -> None:
        """Muscle ``i``'s tendon breaks: the elastic element and the cable carry no force from now on
        (f_drive = f_load = 0, Eq. 4.29-4.30 with g = 0), so nothing loads the spindle (tau_act = R_S f = 0,
        Eq. 4.28) and the motor spins free against its own friction (viscous mu_V and the gearbox, Eq.
        4.18-4.27).  For good: :meth:`reset` does not mend it."""
        self._mp[i, kn.MP_K0] = 0.0
        self._mp[i, kn.MP_B] = 0.0
        self._mp[i, kn.MP_CT] = 0.0
        self.ruptured[i] = True
        self._forces()

    def slip(self, i: int, dl: float) -> None:
        """Muscle ``i``'s tendon slips ``dl`` [m] on its spindle at once: l0 of Eq. 4.30 grows by ``dl``
        (positive: more cable off the spindle, a slacker tendon; f = g(R_S theta + l - l0) drops by about
        K dl until the force loop winds it back)."""
        self._mp[i, kn.MP_L0] += float(dl)
        self._forces()

    @property
    def l0(self) -> np.ndarray:
        """Each muscle's l0 [m]: its path length at the neutral pose (Eq. 4.30)."""
        return self._mp[:, kn.MP_L0].copy()

    def lengths_and_jacobian(self, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact l(alpha) [m] and L(alpha) (m x nv) of the simulated paths (copies)."""
        self._geometry(np.asarray(alpha, dtype=float))
        l, L = self.l.copy(), self.L.copy()
        self._geometry(self.state.alpha)
        return l, L

    # ---- state ----------------------------------------------------------------------------------------
    def reset(self, alpha: np.ndarray, v: np.ndarray | None = None, forces: np.ndarray | float = 0.0,
              t: float = 0.0) -> None:
        """Put the robot at rest at ``alpha`` (normalised) with each tendon stretched to hold ``forces`` [N]
        (spindle angles from Eq. 4.30: R_S theta = g^-1(f) - l + l0); motors unpowered, ECUs' memory cleared."""
        sk = self.robot.skeleton
        a = sk.normalize(alpha)
        vv = np.zeros(self.nv) if v is None else np.asarray(v, dtype=float).copy()
        self._geometry(a)
        f = np.broadcast_to(np.asarray(forces, dtype=float), (self.m,))
        mp = self._mp
        theta = np.array([(mu.spring.expansion(fi) + c * max(fi, 0.0) - li + l0) / mu.spindle_radius
                          for mu, fi, li, l0, c in zip(self.robot.muscles, f, self.l, mp[:, kn.MP_L0], mp[:, kn.MP_CT],
                                                       strict=True)])
        self.state = PlantState(float(t), a, vv, np.zeros(self.m), theta, np.zeros(self.m))
        self._t0, self._ticks = float(t), 0
        self.ecu_state[:] = 0.0
        self._theta_prev[:] = np.nan
        self._forces()

    def set_hand(self, alpha: np.ndarray | None, v: np.ndarray | None = None, stiffness: float = 0.0,
                 damping: float = 0.0) -> None:
        """An external hand holding the limb: an impedance torque stiffness * dq(alpha_h) + damping * (v_h - v)
        (dq the moving-frame Eq. 5.23 error, x2 for spherical joints); ``alpha=None`` lets go."""
        if alpha is None:
            self._hand_on = False
            self._set_hand_args()
            return
        self._hand_on = True
        self._hand_q = np.asarray(alpha, dtype=float).copy()
        self._hand_v = np.zeros(self.nv) if v is None else np.asarray(v, dtype=float).copy()
        self._hand_k, self._hand_c = float(stiffness), float(damping)
        self._set_hand_args()

    def _set_hand_args(self) -> None:
        self._k_hand = (self._hand_on, self._hand_q, self._hand_v, self._hand_k, self._hand_c)

    # ---- ECUs -----------------------------------------------------------------------------------------
    def configure_ecus(self, mode: int | np.ndarray, gains: np.ndarray | None = None) -> None:
        """Load each ECU's law (mode) and gains (m x G); resets the laws' memory."""
        if gains is not None and np.shape(gains) != (self.m, ll.G):
            raise ValueError(f"gains must have shape {(self.m, ll.G)}")
        modes = np.broadcast_to(np.asarray(mode), (self.m,))
        for i in range(self.m):
            self.configure_ecu(i, int(modes[i]), None if gains is None else gains[i])

    def configure_ecu(self, i: int, mode: int, gains: np.ndarray | None = None) -> None:
        """Load muscle ``i``'s law and gains (G,) (a MuscleInit sequence); resets its law's memory.  A voltage
        limit of 0 (or above the actuator's) means the actuator's own."""
        self.mode[i] = mode
        if gains is not None:
            g = np.asarray(gains, dtype=float)
            self.gains[i] = g
            vlim = self._mp[i, kn.MP_VLIM]
            self.gains[i, ll.G_VLIM] = min(g[ll.G_VLIM], vlim) if g[ll.G_VLIM] > 0 else vlim
        self.ecu_state[i] = 0.0

    # ---- stepping -------------------------------------------------------------------------------------
    def _kernel_args(self) -> tuple[tuple, tuple]:  # type: ignore[type-arg]
        """The argument groups of :func:`msk.sim.kernels.run_period` that live as long as the plant's
        arrays: the constants (looked up once) and the state and ECU arrays (again after :meth:`reset`,
        which replaces the state's arrays).  The hand's group is rebuilt by :meth:`set_hand`."""
        s = self.state
        if self._k_state_of is not s:
            self._k_state_of = s
            self._k_state = (self.tau_ext, s.alpha, s.v, s.current, s.theta, s.theta_dot, self.voltage, self.l,
                             self.L, self._wstatus, self.f_drive, self.f_load, self._tau, self._damp, self.mode,
                             self.gains, self.setpoint, self.ecu_state, self.enabled, self.meas, self._theta_prev)
        if self._k_const is None:
            opt, tree = self.options, self.tree
            self._k_const = (opt.substeps, opt.ecu_period,
                             self._full, opt.velocity_bound, self._f_max_bound, self.force_sensor == "load-end",
                             self._tree_i, tree.axis, tree.rot0, tree.pos0, self._inertia, self._gravity,
                             self._mus_i, self._mus_pts, self._w_rot, self._w_radius, self._mp, self._jf,
                             opt.tendon_epsilon, self._lim, opt.limit_stiffness, opt.limit_damping)
        return self._k_const, self._k_state

    def _run_compiled(self, n: int, force_noise: np.ndarray | None) -> TickRecord:
        """:meth:`run_ticks` with the compiled dynamics: the whole call is one :func:`kernels.run_period`."""
        s = self.state
        dt = self.options.ecu_period
        m, nq, nv = self.m, self.nq, self.nv
        rec = TickRecord(np.empty(n), np.empty((n, nq)), np.empty((n, nv)), np.empty((n, m)), np.empty((n, m)),
                         np.empty((n, m)))
        if force_noise is None:
            noise = self._zero_noise.get(n)
            if noise is None:
                noise = self._zero_noise[n] = np.zeros((n, m))
        else:
            noise = force_noise
        const, state = self._kernel_args()
        status, done = kn.run_period(n, *const, *self._k_hand, *state, noise, rec.alpha, rec.v, rec.voltage,
                                     rec.f_drive, rec.f_load)
        self._ticks += done
        rec.t[:] = self._t0 + (self._ticks - done + 1 + np.arange(n)) * dt
        s.t = self._t0 + self._ticks * dt
        if status != kn.OK:
            what = "a non-finite state" if status == kn.NONFINITE else "a diverging state"
            raise FaultError("diverged", f"simulation stopped at t = {s.t:.4f} s: {what} "
                                         "(joint velocity or muscle force beyond its bound)", t=s.t, source="sim")
        return rec

    def run_ticks(self, n: int, force_noise: np.ndarray | None = None) -> TickRecord:
        """Advance ``n`` ECU periods: each runs the ECUs' laws on their sensors, then integrates the plant
        over the period with the voltages held.  ``force_noise`` (n, m) [N] is added to the sensed force."""
        if self.options.dynamics == "compiled":
            return self._run_compiled(n, force_noise)
        s = self.state
        opt = self.options
        dt = opt.ecu_period
        nsub = opt.substeps
        h = dt / nsub
        m, nq = self.m, self.nq
        rec = TickRecord(np.empty(n), np.empty((n, nq)), np.empty((n, self.nv)), np.empty((n, m)),
                         np.empty((n, m)), np.empty((n, m)))
        load_end = self.force_sensor == "load-end"
        model, data, tree = self.model, self.data, self.tree
        noise = force_noise if force_noise is not None else np.zeros((n, m))
        lim, mp, mus_i, mus_pts, w_rot, w_rad = (self._lim, self._mp, self._mus_i, self._mus_pts, self._w_rot,
                                                 self._w_radius)
        tree_i, full, vb, fb = self._tree_i, self._full, opt.velocity_bound, self._f_max_bound
        hand_on, hand_q, hand_v, hand_k, hand_c = (self._hand_on, self._hand_q, self._hand_v, self._hand_k,
                                                   self._hand_c)
        axis, rot0, pos0 = tree.axis, tree.rot0, tree.pos0
        jf, teps, lim_k, lim_c, tau_ext = (self._jf, opt.tendon_epsilon, opt.limit_stiffness, opt.limit_damping,
                                           self.tau_ext)
        alpha, v, cur, theta, thd = s.alpha, s.v, s.current, s.theta, s.theta_dot
        l, L, wst, fd, fl, tau, damp = self.l, self.L, self._wstatus, self.f_drive, self.f_load, self._tau, self._damp
        mode, gains, sp, est, en, meas, volt, tprev = (self.mode, self.gains, self.setpoint, self.ecu_state,
                                                      self.enabled, self.meas, self.voltage, self._theta_prev)
        aba, minv_fn, substep, ecu_tick = pin.aba, pin.computeMinverse, kn.substep, kn.ecu_tick
        for k in range(n):
            ecu_tick(mode, gains, sp, est, en, mp, theta, cur, fd, fl, load_end, noise[k], tprev, dt, meas, volt)
            for _ in range(nsub):
                a0 = aba(model, data, alpha, v, tau)
                minv = minv_fn(model, data, alpha)
                status = substep(a0, minv, h, full, vb, fb, tree_i, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_rad,
                                 mp, jf, teps, lim, lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
                                 alpha, v, cur, theta, thd, volt, l, L, wst, fd, fl, tau, damp)
                if status != kn.OK:
                    s.t += h
                    what = "a non-finite state" if status == kn.NONFINITE else "a diverging state"
                    raise FaultError("diverged", f"simulation stopped at t = {s.t:.4f} s: {what} "
                                                 "(joint velocity or muscle force beyond its bound)", t=s.t,
                                     source="sim")
            self._ticks += 1
            rec.t[k] = self._t0 + self._ticks * dt   # no drift from summing h
            rec.alpha[k] = alpha
            rec.v[k] = v
            rec.voltage[k] = volt
            rec.f_drive[k] = fd
            rec.f_load[k] = fl
        s.t = rec.t[-1] if n else s.t
        return rec
