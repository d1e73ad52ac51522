"""Several host periods of the simulator in one compiled call, for a host whose commands are known in advance
(``msk collect``'s simulated hand: its target depends on time only, msk.sim.hand).

One call of :func:`run_host_periods` does, per host period, what the host loop, the simulated hand and the
:class:`~msk.sim.backend.SimBackend` do one Python call at a time (issue 18: that Python was ~80% of a
session's time):

1. on the hand's periods: the hand's target (computed before the call by
   :meth:`msk.sim.hand.WorkspaceHand.target`, the same values) and the limb's weight the person carries,
   tau_G(alpha) of Eq. 4.14 by msk's own RNEA (:func:`msk.sim.dynamics.rnea_into`; Pinocchio's
   ``computeGeneralizedGravity`` in the per-period path -- the two agree to rounding, ~1e-16 Nm);
2. the period's ECU ticks and plant substeps (:func:`msk.sim.kernels.run_period`);
3. the joint sensors (:class:`msk.sim.sensors.JointSensors`): the ring buffer of the true state and the
   host's reading (sample times, latency, noise, offsets), the noise from standard normal draws made before
   the call in the order the per-period reads draw them;
4. the readings the host sees after the period (joints, spindle angles, forces, currents).

The ECUs' state machines, the session rows and the hand's coverage steering stay in Python
(:class:`HostBlocks`), once per block.  The per-period path remains the reference and the only path with
injections (fault drills); see docs/simulator.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from msk.backend.faults import Fault
from msk.core.errors import FaultError
from msk.ecu.low_level import M_CURRENT, M_FORCE, M_THETA
from msk.sim import kernels as kn
from msk.sim.dynamics import joint_transforms, rnea_into


@njit(cache=True)
def _perturb_quaternion(q, r, out):  # type: ignore[no-untyped-def]
    """out = q o exp(r / 2), normalised, Pinocchio order (x, y, z, w): msk.sim.sensors._perturb_quaternion,
    with its norms as numpy takes them (sqrt of BLAS's dot)."""
    th = np.sqrt(np.dot(r, r))
    if th < 1e-15:
        for a in range(4):
            out[a] = q[a]
        return
    s, c = np.sin(th / 2), np.cos(th / 2)
    dx, dy, dz, dw = r[0] / th * s, r[1] / th * s, r[2] / th * s, c
    x, y, z, w = q[0], q[1], q[2], q[3]
    out[0] = w * dx + x * dw + y * dz - z * dy
    out[1] = w * dy - x * dz + y * dw + z * dx
    out[2] = w * dz + x * dy - y * dx + z * dw
    out[3] = w * dw - x * dx - y * dy - z * dz
    n = np.sqrt(np.dot(out, out))
    for a in range(4):
        out[a] = out[a] / n


@njit(cache=True)
def read_joints(t, tick, ring_t, ring_q, ring_v, head, count, s_int, s_flt, s_off, z, zi, last_k, held_ok,
                held_t, held_q, held_v, alpha, vel):  # type: ignore[no-untyped-def]
    """The host's reading of the joint sensors at robot time t [s] (msk.sim.sensors.JointSensors.read): per
    joint the newest sample k / rate with k = floor((t - latency) rate), taken from the ring buffer of the
    true state, with noise ``noise z`` (z: standard normal draws, used from index zi on, in read()'s order)
    and the constant offset; a sample already read is held.  Writes alpha (nq) and vel (nv, NaN where no
    velocity is reported); returns the next unused index of z.

    s_int (nj, 6): idx_q, nq, idx_v, nv, spherical, velocity; s_flt (nj, 5): rate, latency, noise,
    velocity noise, has offset; s_off (nj, 3): the offset."""
    n_ring = ring_t.shape[0]
    qbuf = np.empty(4)
    rbuf = np.empty(3)
    for n in range(s_int.shape[0]):
        iq, nq, iv, nv = s_int[n, 0], s_int[n, 1], s_int[n, 2], s_int[n, 3]
        spherical, velocity = s_int[n, 4] != 0, s_int[n, 5] != 0
        rate, latency, noise, vnoise = s_flt[n, 0], s_flt[n, 1], s_flt[n, 2], s_flt[n, 3]
        k = np.int64(np.floor((t - latency) * rate + 1e-9))
        if k != last_k[n] or not held_ok[n]:
            ts = k / rate
            # the recorded state nearest to ts (equally spaced ticks: index arithmetic)
            back = np.int64(np.rint((ring_t[head] - ts) / tick))
            hi = min(count, n_ring) - 1
            if back > hi:
                back = hi
            if back < 0:
                back = 0
            i = head - back
            if i < 0:
                i += n_ring
            for a in range(nq):
                held_q[n, a] = ring_q[i, iq + a]
            for a in range(nv):
                held_v[n, a] = ring_v[i, iv + a]
            if noise > 0.0:
                if spherical:
                    for a in range(3):
                        rbuf[a] = 0.0 + noise * z[zi + a]
                    zi += 3
                    _perturb_quaternion(held_q[n], rbuf, qbuf)
                    for a in range(4):
                        held_q[n, a] = qbuf[a]
                else:
                    for a in range(nq):
                        held_q[n, a] = held_q[n, a] + (0.0 + noise * z[zi])
                        zi += 1
            if s_flt[n, 4] != 0.0:
                if spherical:
                    for a in range(3):
                        rbuf[a] = s_off[n, a]
                    _perturb_quaternion(held_q[n], rbuf, qbuf)
                    for a in range(4):
                        held_q[n, a] = qbuf[a]
                else:
                    for a in range(nq):
                        held_q[n, a] = held_q[n, a] + s_off[n, a]
            if velocity and vnoise > 0.0:
                for a in range(nv):
                    held_v[n, a] = held_v[n, a] + (0.0 + vnoise * z[zi])
                    zi += 1
            held_t[n] = ts
            held_ok[n] = True
            last_k[n] = k
        for a in range(nq):
            alpha[iq + a] = held_q[n, a]
        for a in range(nv):
            vel[iv + a] = held_v[n, a] if velocity else np.nan
    return zi


@njit(cache=True)
def run_host_periods(n_periods, ticks, t0, ticks_done, hand_period, hand_q_tab, hand_v_tab,
                     nsub, dt, full_model, v_bound, f_bound, load_end, tree_i, axis, rot0, pos0, inertia, gravity,
                     mus_i, mus_pts, w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c,
                     hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
                     q, v, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp,
                     mode, gains, setpoint, ecu_state, enabled, meas, theta_prev, noise,
                     ring_t, ring_q, ring_v, ring_hc, s_int, s_flt, s_off, z, last_k, held_ok, held_t, held_q,
                     held_v, out_t, out_alpha, out_theta, out_force, out_current):  # type: ignore[no-untyped-def]
    """``n_periods`` host periods of ``ticks`` ECU ticks each (see the module docstring).

    t0 [s], ticks_done: the plant's time origin and ticks so far (its time is t0 + ticks dt);
    hand_period (n_periods,): the row of hand_q_tab / hand_v_tab (the hand's target) to set before the
    period, or -1; noise (n_periods ticks, m): the force sensors' noise [N]; ring_*: the joint sensors' ring
    buffer, ring_hc = (head, count); z: the joint sensors' standard normal draws; last_k, held_*: each
    sensor's last sample; out_*: per period, the time and what the host reads after it.

    Returns (status, periods completed, ticks run, draws of z used); on a status other than OK the
    plant's state is where :func:`msk.sim.kernels.run_period` stopped."""
    parent, kind, idx_q, idx_v = tree_i[:, 0], tree_i[:, 1], tree_i[:, 2], tree_i[:, 3]
    nq, nv, m = q.shape[0], v.shape[0], theta.shape[0]
    nj = parent.shape[0]
    g_R = np.empty((nj, 3, 3))
    g_p = np.empty((nj, 3))
    g_zero = np.zeros(nv)
    g_V = np.empty((nj, 6))
    g_A = np.empty((nj, 6))
    g_F = np.empty((nj, 6))
    rec_q = np.empty((ticks, nq))
    rec_v = np.empty((ticks, nv))
    rec_volt = np.empty((ticks, m))
    rec_fd = np.empty((ticks, m))
    rec_fl = np.empty((ticks, m))
    vel = np.empty(nv)
    scratch = kn.period_scratch(nj, nq, nv)
    n_ring = ring_t.shape[0]
    head, count = ring_hc[0], ring_hc[1]
    zi = 0
    done_ticks = ticks_done
    for p in range(n_periods):
        r = hand_period[p]
        if r >= 0:
            for a in range(nq):
                hand_q[a] = hand_q_tab[r, a]
            for a in range(nv):
                hand_v[a] = hand_v_tab[r, a]
            # the person carries the limb: tau_ext = tau_G(alpha) (Eq. 4.14), RNEA with v = a = 0
            joint_transforms(parent, kind, idx_q, axis, rot0, pos0, q, g_R, g_p)
            rnea_into(parent, kind, idx_v, axis, inertia, gravity, g_R, g_p, g_zero, g_zero, True, tau_ext, g_V,
                      g_A, g_F)
        st, k = kn.run_period_into(scratch, ticks, nsub, dt, full_model, v_bound, f_bound, load_end, tree_i, axis,
                                   rot0, pos0, inertia, gravity, mus_i, mus_pts, w_rot, w_radius, mp, jf, tendon_eps,
                                   lim, lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext, q, v, i_a,
                                   theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp, mode, gains,
                                   setpoint, ecu_state, enabled, meas, theta_prev, noise[p * ticks:(p + 1) * ticks],
                                   rec_q, rec_v, rec_volt, rec_fd, rec_fl)
        done_ticks += k
        if st != kn.OK:
            ring_hc[0], ring_hc[1] = head, count
            return st, p, done_ticks, zi
        # the joint sensors record every tick's end state (JointSensors.record)
        for i in range(ticks):
            head += 1
            if head >= n_ring:
                head = 0
            ring_t[head] = t0 + (done_ticks - ticks + 1 + i) * dt
            for a in range(nq):
                ring_q[head, a] = rec_q[i, a]
            for a in range(nv):
                ring_v[head, a] = rec_v[i, a]
        count += ticks
        t = t0 + done_ticks * dt
        out_t[p] = t
        zi = read_joints(t, dt, ring_t, ring_q, ring_v, head, count, s_int, s_flt, s_off, z, zi, last_k, held_ok,
                         held_t, held_q, held_v, out_alpha[p], vel)
        for i in range(m):
            out_theta[p, i] = meas[i, M_THETA]
            out_force[p, i] = meas[i, M_FORCE]
            out_current[p, i] = meas[i, M_CURRENT]
    ring_hc[0], ring_hc[1] = head, count
    return kn.OK, n_periods, done_ticks, zi


@dataclass
class BlockReadings:
    """What the host reads after each period of a block (rows): robot time t [s], the joint sensors' alpha
    (nq), and per muscle theta [rad], force [N], current [A]."""

    t: np.ndarray
    alpha: np.ndarray
    theta: np.ndarray
    force: np.ndarray
    current: np.ndarray


class HostBlocks:
    """Host periods of a :class:`~msk.sim.backend.SimBackend` in blocks, one :func:`run_host_periods` call
    each (see the module docstring); the backend's objects (plant, sensors, state machines, random sources)
    are left as the per-period path leaves them."""

    def __init__(self, backend, stiffness: float, damping: float) -> None:  # type: ignore[no-untyped-def]
        self.backend = backend
        self.rig = backend.rig
        self.plant = backend.plant
        self.sensors = self.rig.sensors
        self.ticks = int(backend.ticks_per_period)
        self.stiffness, self.damping = float(stiffness), float(damping)
        self._s_int, self._s_flt, self._s_off, self._draws = self._plan_arrays(self.sensors)
        self._zeros: dict[int, np.ndarray] = {}

    @staticmethod
    def _plan_arrays(sensors) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:  # type: ignore[no-untyped-def]
        """The joint sensors' plan (:class:`msk.sim.sensors.JointSensors`) as :func:`read_joints`' arrays,
        and the most standard normal draws one reading makes (each sample is drawn once)."""
        plan = sensors._plan
        nj = len(plan)
        s_int = np.zeros((nj, 6), dtype=np.int64)
        s_flt = np.zeros((nj, 5))
        s_off = np.zeros((nj, 3))
        draws = 0
        for n, iq, nq, iv, nv, spherical, rate, latency, noise, velocity, vnoise, off in plan:
            s_int[n] = (iq, nq, iv, nv, int(spherical), int(velocity))
            s_flt[n] = (rate, latency, noise, vnoise, 0.0 if off is None else 1.0)
            if off is not None:
                s_off[n, :len(off)] = off
            draws += ((3 if spherical else nq) if noise > 0.0 else 0) + (nv if velocity and vnoise > 0.0 else 0)
        return s_int, s_flt, s_off, draws

    @staticmethod
    def supports(backend) -> bool:  # type: ignore[no-untyped-def]
        """Whether ``backend`` can run in blocks: the simulator with its compiled dynamics, no injection
        pending (fault drills take the per-period path) and no fault injected so far."""
        from msk.sim.backend import SimBackend

        if not isinstance(backend, SimBackend):
            return False
        rig = backend.rig
        return (rig.plant.options.dynamics == "compiled" and not backend.pending_injections and not rig.nan_muscles
                and backend._heartbeat and backend.fault is None)

    def run(self, n: int, hand_rows: np.ndarray, hand_q: np.ndarray, hand_v: np.ndarray) -> BlockReadings:
        """Run ``n`` host periods; before period p the hand's target becomes row ``hand_rows[p]`` of
        hand_q (., nq) / hand_v (., nv) (-1: unchanged) and the person carries the limb's weight at the
        pose.  Returns what the host reads after each period; a diverging simulation raises
        :class:`~msk.core.errors.FaultError` (as the per-period path does) after ``readings_before_fault``
        is set to the readings of the periods completed before it."""
        be, rig, plant, sens = self.backend, self.rig, self.plant, self.sensors
        m, nq = plant.m, plant.nq
        ticks = self.ticks
        if rig._force_noise > 0:
            noise = rig._rng_force.normal(0.0, rig._force_noise, (n * ticks, m))
        else:
            noise = self._zeros.get(n)
            if noise is None:
                noise = self._zeros[n] = np.zeros((n * ticks, m))
        rng = sens.rng
        if self._draws:
            saved = rng.bit_generator.state
            z = rng.standard_normal(n * self._draws)
        else:
            z = np.zeros(1)
        last_k = sens._last_k
        held = sens._held
        nj = len(held)
        held_ok = np.zeros(nj, dtype=np.bool_)
        held_t = np.zeros(nj)
        held_q = np.zeros((nj, 4))
        held_v = np.zeros((nj, 3))
        for j, h in enumerate(held):
            if h is not None:
                held_ok[j] = True
                held_t[j] = h[0]
                held_q[j, :h[1].shape[0]] = h[1]
                held_v[j, :h[2].shape[0]] = h[2]
        ring_hc = np.array([sens._head, sens._count], dtype=np.int64)
        out = BlockReadings(np.empty(n), np.empty((n, nq)), np.empty((n, m)), np.empty((n, m)), np.empty((n, m)))
        const, state = plant._kernel_args()
        t0, ticks0 = plant._t0, plant._ticks
        status, periods, done, used = run_host_periods(
            n, ticks, t0, ticks0, hand_rows, hand_q, hand_v, *const, True, plant._hand_q, plant._hand_v,
            self.stiffness, self.damping, *state, noise, sens._t, sens._q, sens._v, ring_hc, self._s_int,
            self._s_flt, self._s_off, z, last_k, held_ok, held_t, held_q, held_v, out.t, out.alpha, out.theta,
            out.force, out.current)
        # leave the objects as the per-period path would
        if self._draws:
            rng.bit_generator.state = saved
            if used:
                rng.standard_normal(used)
        for j in range(nj):
            if held_ok[j]:
                held[j] = (float(held_t[j]), held_q[j, :self._s_int[j, 1]].copy(), held_v[j, :self._s_int[j, 3]].copy())
        sens._head, sens._count = int(ring_hc[0]), int(ring_hc[1])
        plant._hand_on, plant._hand_k, plant._hand_c = True, self.stiffness, self.damping
        plant._set_hand_args()
        plant._ticks = int(done)
        plant.state.t = t0 + plant._ticks * plant.options.ecu_period
        rig.ticked = rig.ticked or done > ticks0
        ran = periods + (status != kn.OK)
        # the ECUs' state machines: the host's heartbeat every second period, their timeout check with it
        # (the last one counts: a heartbeat followed by its own check leaves nothing else behind)
        first = be._period + 1
        even = [p for p in range(ran) if (first + p) % 2 == 0]
        if even:
            t_hb = t0 + (ticks0 + even[-1] * ticks) * plant.options.ecu_period
            for f in be.fsm:
                f.heartbeat(t_hb)
                f.tick(t_hb)
            rig.sync_motors()
        be._period += ran
        if status != kn.OK:
            self.readings_before_fault = BlockReadings(out.t[:periods], out.alpha[:periods], out.theta[:periods],
                                                       out.force[:periods], out.current[:periods])
            t = plant.state.t
            what = "a non-finite state" if status == kn.NONFINITE else "a diverging state"
            err = FaultError("diverged", f"simulation stopped at t = {t:.4f} s: {what} "
                                         "(joint velocity or muscle force beyond its bound)", t=t, source="sim")
            be._fault = Fault.from_error(err)
            raise err
        return out
