"""Compiled inner loop of the simulator: muscle geometry, forces, friction, joint limits, the linearly
implicit skeleton step and the ECU tick.  The physics is documented in :mod:`msk.sim.plant`.

All functions are ``@njit(cache=True)`` with plain array arguments; :class:`msk.sim.plant.Plant` owns the
arrays and calls them in a fixed order.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from msk.ecu.low_level import M_CURRENT, M_FORCE, M_THETA, M_THETA_DOT, ecu_law
from msk.model.actuator_dynamics import actuator_step
from msk.model.muscle_geometry import muscle_geometry_into
from msk.model.spring import series_spring_force
from msk.model.tree import integrate_config
from msk.sim.dynamics import mass_matrix_and_bias_into

# muscle parameter columns (MP[:, k])
(MP_RA, MP_LA, MP_CM, MP_JT, MP_RG, MP_CFF, MP_MUV, MP_RS, MP_K0, MP_B, MP_L0, MP_MUC, MP_VLIM, MP_QUANT,
 MP_WRAD, MP_CT) = range(16)
N_MP = 16

# status codes
OK, DIVERGED, NONFINITE = 0, 1, 2


@njit(cache=True, inline="always")
def _stribeck(v, fv, eps, fs, fc, vs, ds):  # type: ignore[no-untyped-def]
    """Extended Stribeck friction torque (Eq. A.61) and its secant conductance tau / v (>= 0)."""
    a = abs(v)
    if a < eps:
        return fs * v / eps, fs / eps
    e = np.exp(-((a / vs) ** ds))
    sgn = 1.0 if v > 0 else -1.0
    tau = sgn * (fc + (fs - fc) * e) + fv * v
    return tau, tau / v


@njit(cache=True)
def plant_forces(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, tendon_eps,
                 lim_lo, lim_hi, lim_axis, lim_k, lim_c,
                 hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
                 f_drive, f_load, tau, damp):  # type: ignore[no-untyped-def]
    """Forces and generalised torques at the start of a substep.

    * f_drive [N]: force of the elastic element, g(R_S theta + l - l0) (Eq. 4.30), which loads the spindle
      (tau_act = R_S f, Eq. 4.28); with a cable compliance c = MP_CT [m/N] in series, the f with
      g^-1(f) + c f = R_S theta + l - l0 (:func:`msk.model.spring.series_spring_force`);
    * f_load [N]: force at the insertion after Coulomb friction in the tendon routing, proportional to the
      transmitted force (Section 6.1.4, Eq. A.57): f_load = f_drive (1 - mu_c sat(s / eps)), s = -L v the
      tendon's sliding velocity towards the motor [m/s];
    * tau [Nm] = -L^T f_load (Eq. 4.52) - tau_F(v) (joint friction, Eq. A.61) + joint-limit torques +
      the external "hand" (an impedance towards hand_q, hand_v) + tau_ext;
    * damp (nv x nv): d(-tau)/dv of the stiff velocity-dependent terms (friction zones, limit and hand
      damping), used by the linearly implicit step.
    ``jf`` = (viscous, epsilon, static, coulomb, v_s, delta_s) of the joint friction.
    """
    m = l.shape[0]
    nv = v.shape[0]
    tau[:] = tau_ext
    damp[:, :] = 0.0
    for i in range(m):
        dx = mp[i, MP_RS] * theta[i] + l[i] - mp[i, MP_L0]
        fd = series_spring_force(mp[i, MP_K0], mp[i, MP_B], mp[i, MP_CT], dx)
        f_drive[i] = fd
        mu = mp[i, MP_MUC]
        fl = fd
        if mu > 0.0 and fd > 0.0:
            s = 0.0
            for k in range(nv):
                s -= L[i, k] * v[k]
            r = s / tendon_eps
            if r > 1.0:
                fl = fd * (1.0 - mu)
                g = fd * mu / s
            elif r < -1.0:
                fl = fd * (1.0 + mu)
                g = -fd * mu / s
            else:
                fl = fd * (1.0 - mu * r)
                g = fd * mu / tendon_eps
            # secant conductance of the routing friction (friction force / sliding velocity >= 0), taken
            # implicitly: the friction force fd mu sat(s/eps) ~ g s, s = -L v, acts on the joints as L^T (g L v)
            for a in range(nv):
                for b in range(nv):
                    damp[a, b] += g * L[i, a] * L[i, b]
        f_load[i] = fl
        for k in range(nv):
            tau[k] -= L[i, k] * fl
    # joint friction (per velocity component)
    if jf[2] > 0.0 or jf[0] > 0.0 or jf[3] > 0.0:
        for k in range(nv):
            t_f, s_f = _stribeck(v[k], jf[0], jf[1], jf[2], jf[3], jf[4], jf[5])
            tau[k] -= t_f
            damp[k, k] += s_f
    # joint limits and the hand
    for j in range(1, kind.shape[0]):
        iq, iv = idx_q[j], idx_v[j]
        if kind[j] == 2:
            x, y, z, w = q[iq], q[iq + 1], q[iq + 2], q[iq + 3]
            # cone: tilt of the joint's limit axis a (moving frame) from its rest direction (parent frame)
            ax, ay, az = lim_axis[j, 0], lim_axis[j, 1], lim_axis[j, 2]
            # d = R(q) a
            r00 = 1 - 2 * (y * y + z * z)
            r01 = 2 * (x * y - w * z)
            r02 = 2 * (x * z + w * y)
            r10 = 2 * (x * y + w * z)
            r11 = 1 - 2 * (x * x + z * z)
            r12 = 2 * (y * z - w * x)
            r20 = 2 * (x * z - w * y)
            r21 = 2 * (y * z + w * x)
            r22 = 1 - 2 * (x * x + y * y)
            dxv = r00 * ax + r01 * ay + r02 * az
            dyv = r10 * ax + r11 * ay + r12 * az
            dzv = r20 * ax + r21 * ay + r22 * az
            cth = min(max(ax * dxv + ay * dyv + az * dzv, -1.0), 1.0)
            tilt = np.arccos(cth)
            if tilt > lim_hi[j] and lim_k > 0.0:
                # n = d x a (parent frame) turns d back towards a; torque in the moving frame: R^T n
                nx, ny, nz = dyv * az - dzv * ay, dzv * ax - dxv * az, dxv * ay - dyv * ax
                nn = np.sqrt(nx * nx + ny * ny + nz * nz)
                if nn > 1e-12:
                    mag = lim_k * (tilt - lim_hi[j]) / nn
                    mx = r00 * nx + r10 * ny + r20 * nz
                    my = r01 * nx + r11 * ny + r21 * nz
                    mz = r02 * nx + r12 * ny + r22 * nz
                    tau[iv] += mag * mx
                    tau[iv + 1] += mag * my
                    tau[iv + 2] += mag * mz
                    for k in range(3):
                        damp[iv + k, iv + k] += lim_c
            # twist about a: 2 atan2(eps . a, eta)
            tw = 2.0 * np.arctan2(x * ax + y * ay + z * az, w)
            if tw > np.pi:
                tw -= 2 * np.pi
            if tw < -np.pi:
                tw += 2 * np.pi
            excess = 0.0
            if tw > lim_axis[j, 4]:
                excess = tw - lim_axis[j, 4]
            elif tw < lim_axis[j, 3]:
                excess = tw - lim_axis[j, 3]
            if excess != 0.0 and lim_k > 0.0:
                for k in range(3):
                    tau[iv + k] -= lim_k * excess * lim_axis[j, k]
                    damp[iv + k, iv + k] += lim_c
            if hand_on:
                hx, hy, hz, hw = hand_q[iq], hand_q[iq + 1], hand_q[iq + 2], hand_q[iq + 3]
                if hw * w + hx * x + hy * y + hz * z < 0.0:
                    hx, hy, hz, hw = -hx, -hy, -hz, -hw
                # moving-frame error vec(Q~ o Q_h) (Eq. 5.19, moving frame), x 2 ~ rotation vector
                ex = w * hx - hw * x + (hy * z - hz * y)
                ey = w * hy - hw * y + (hz * x - hx * z)
                ez = w * hz - hw * z + (hx * y - hy * x)
                tau[iv] += hand_k * 2.0 * ex + hand_c * (hand_v[iv] - v[iv])
                tau[iv + 1] += hand_k * 2.0 * ey + hand_c * (hand_v[iv + 1] - v[iv + 1])
                tau[iv + 2] += hand_k * 2.0 * ez + hand_c * (hand_v[iv + 2] - v[iv + 2])
                for k in range(3):
                    damp[iv + k, iv + k] += hand_c
        else:
            qq = q[iq]
            if lim_k > 0.0:
                if qq > lim_hi[j]:
                    tau[iv] -= lim_k * (qq - lim_hi[j])
                    damp[iv, iv] += lim_c
                elif qq < lim_lo[j]:
                    tau[iv] -= lim_k * (qq - lim_lo[j])
                    damp[iv, iv] += lim_c
            if hand_on:
                tau[iv] += hand_k * (hand_q[iq] - qq) + hand_c * (hand_v[iv] - v[iv])
                damp[iv, iv] += hand_c


@njit(cache=True)
def _solve_inplace(a, b, x):  # type: ignore[no-untyped-def]
    """x = a^-1 b by Gaussian elimination with partial pivoting (a, b overwritten; n is small)."""
    n = b.shape[0]
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[piv, c]):
                piv = r
        if piv != c:
            for k in range(n):
                a[c, k], a[piv, k] = a[piv, k], a[c, k]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, n):
            fct = a[r, c] / a[c, c]
            for k in range(c, n):
                a[r, k] -= fct * a[c, k]
            b[r] -= fct * b[c]
    for c in range(n - 1, -1, -1):
        acc = b[c]
        for k in range(c + 1, n):
            acc -= a[c, k] * x[k]
        x[c] = acc / a[c, c]


@njit(cache=True)
def implicit_velocity_step(v, a0, minv, damp, h, v_out):  # type: ignore[no-untyped-def]
    """Linearly implicit Euler for the stiff velocity terms: (I + h M^-1 D) dv = h a0, v_out = v + dv.

    a0 = ABA(q, v, tau) [rad/s^2]; minv = H^-1 (symmetric); D = damp (d(-tau)/dv).
    """
    nv = v.shape[0]
    a = np.empty((nv, nv))
    rhs = np.empty(nv)
    for i in range(nv):
        for j in range(nv):
            acc = 0.0
            for k in range(nv):
                acc += minv[i, k] * damp[k, j]
            a[i, j] = h * acc + (1.0 if i == j else 0.0)
        rhs[i] = h * a0[i]
    _solve_inplace(a, rhs, v_out)
    for k in range(nv):
        v_out[k] += v[k]


@njit(cache=True)
def actuators_step(mp, full_model, i_a, theta, theta_dot, voltage, f_drive, h):  # type: ignore[no-untyped-def]
    """Advance every muscle's motor, gearbox and spindle (Eq. 4.18-4.28) by h [s] (in place)."""
    for i in range(i_a.shape[0]):
        i_a[i], theta[i], theta_dot[i] = actuator_step(
            mp[i, MP_RA], mp[i, MP_LA], mp[i, MP_CM], mp[i, MP_JT], mp[i, MP_RG], mp[i, MP_CFF],
            mp[i, MP_MUV], mp[i, MP_RS], full_model, i_a[i], theta[i], theta_dot[i], voltage[i], f_drive[i], h)


@njit(cache=True)
def ecu_tick(mode, gains, setpoint, state, enabled, mp, theta, i_a, f_drive, f_load, load_end, noise,
             theta_meas_prev, dt, meas, voltage):  # type: ignore[no-untyped-def]
    """One 1 kHz tick of every emulated ECU: sample the ECU's own sensors, run its law, write the voltage.

    Encoder: theta quantised to ``MP_QUANT`` [rad] (0: ideal); theta_dot by the encoder difference over the
    tick; current i_A; force: f_drive (driving end) or f_load (load end, Fig. 7.1) plus ``noise`` [N].
    Muscles whose ECU is not in its On state (``enabled`` 0) get 0 V (motor off, Fig. B.1).
    """
    for i in range(theta.shape[0]):
        qn = mp[i, MP_QUANT]
        th = theta[i] if qn <= 0.0 else np.round(theta[i] / qn) * qn
        if np.isnan(theta_meas_prev[i]):
            thd = 0.0
        else:
            thd = (th - theta_meas_prev[i]) / dt
        theta_meas_prev[i] = th
        meas[i, M_THETA] = th
        meas[i, M_THETA_DOT] = thd
        meas[i, M_CURRENT] = i_a[i]
        meas[i, M_FORCE] = (f_load[i] if load_end else f_drive[i]) + noise[i]
        if enabled[i]:
            voltage[i] = ecu_law(mode[i], gains[i], setpoint[i], meas[i], state[i], dt)
        else:
            voltage[i] = 0.0


@njit(cache=True)
def _advance(h, full_model, v_bound, f_bound, kind, idx_q, idx_v, parent, axis, rot0, pos0, mus_i, mus_pts,
             w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c,
             tau_ext, q, v, dv, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp, qnew,
             rot, pos):  # type: ignore[no-untyped-def]
    """The common part of a substep once dv is known: the actuators over h, v += dv, alpha (+) h v, then the
    geometry and forces at the new state; returns the state check's status."""
    return _advance_into(h, full_model, v_bound, f_bound, kind, idx_q, idx_v, parent, axis, rot0, pos0, mus_i,
                         mus_pts, w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c, hand_on, hand_q, hand_v,
                         hand_k, hand_c, tau_ext, q, v, dv, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive,
                         f_load, tau, damp, qnew, rot, pos, np.empty(3), np.empty(3), np.empty(3),
                         np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)))


@njit(cache=True)
def _advance_into(h, full_model, v_bound, f_bound, kind, idx_q, idx_v, parent, axis, rot0, pos0, mus_i, mus_pts,
                  w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c,
                  tau_ext, q, v, dv, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp, qnew,
                  rot, pos, g_p, g_x, g_c, g_r, g_rj, g_tmp):  # type: ignore[no-untyped-def]
    """:func:`_advance` with the geometry's scratch arrays given (g_p, g_x, g_c (3,), g_r, g_rj, g_tmp (3, 3))."""
    actuators_step(mp, full_model, i_a, theta, theta_dot, voltage, f_drive, h)
    for a in range(v.shape[0]):
        v[a] += dv[a]
    integrate_config(kind, idx_q, idx_v, q, v, h, qnew)
    q[:] = qnew
    muscle_geometry_into(parent, kind, idx_q, idx_v, axis, rot0, pos0,
                         mus_i[0], mus_pts[0], mus_i[1], mus_pts[1], mus_i[3], mus_i[2],
                         mus_pts[2], w_rot, w_radius, mus_i[4:], q, rot, pos, l, L, wstatus,
                         g_p, g_x, g_c, g_r, g_rj, g_tmp)
    plant_forces(mp, theta, l, L, v, q, kind, idx_q, idx_v, jf, tendon_eps, lim[:, 0], lim[:, 1],
                 lim[:, 2:7], lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
                 f_drive, f_load, tau, damp)
    return check_state(q, v, i_a, theta_dot, f_drive, v_bound, f_bound)


@njit(cache=True)
def substep(a0, minv_upper, h, full_model, v_bound, f_bound,
            tree_i, axis, rot0, pos0, mus_i, mus_pts, w_rot, w_radius, mp,
            jf, tendon_eps, lim, lim_k, lim_c, hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
            q, v, i_a, theta, theta_dot, voltage,
            l, L, wstatus, f_drive, f_load, tau, damp):  # type: ignore[no-untyped-def]
    """One plant substep after Pinocchio's ABA (module docstring of msk.sim.plant): the implicit velocity
    update, the actuators, the configuration update, then geometry and forces at the new state.
    Returns a status code (OK, NONFINITE, DIVERGED).  ``minv_upper``: H^-1 with its upper triangle valid."""
    nv = v.shape[0]
    minv = np.empty((nv, nv))
    for a in range(nv):
        for b in range(nv):
            minv[a, b] = minv_upper[a, b] if a <= b else minv_upper[b, a]
    vnew = np.empty(nv)
    implicit_velocity_step(v, a0, minv, damp, h, vnew)
    dv = vnew - v
    parent, kind, idx_q, idx_v = tree_i[:, 0], tree_i[:, 1], tree_i[:, 2], tree_i[:, 3]
    nj = parent.shape[0]
    return _advance(h, full_model, v_bound, f_bound, kind, idx_q, idx_v, parent, axis, rot0, pos0, mus_i,
                    mus_pts, w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c, hand_on, hand_q, hand_v,
                    hand_k, hand_c, tau_ext, q, v, dv, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive,
                    f_load, tau, damp, np.empty(q.shape[0]), np.empty((nj, 3, 3)), np.empty((nj, 3)))


@njit(cache=True)
def check_state(q, v, i_a, theta_dot, f_drive, v_max, f_max):  # type: ignore[no-untyped-def]
    """OK, NONFINITE (a NaN/inf anywhere) or DIVERGED (a velocity or force beyond its bound)."""
    for x in q:
        if not np.isfinite(x):
            return NONFINITE
    for x in v:
        if not np.isfinite(x):
            return NONFINITE
        if abs(x) > v_max:
            return DIVERGED
    for k in range(i_a.shape[0]):
        if not (np.isfinite(i_a[k]) and np.isfinite(theta_dot[k]) and np.isfinite(f_drive[k])):
            return NONFINITE
        if f_drive[k] > f_max[k]:
            return DIVERGED
    return OK


@njit(cache=True)
def period_scratch(nj, nq, nv):  # type: ignore[no-untyped-def]
    """The scratch arrays of :func:`run_period_into` (allocated once per caller, not per tick)."""
    return (np.empty((nv, nv)), np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nq), np.empty((nj, 3, 3)),
            np.empty((nj, 3)), np.empty((nj, 3, 3)), np.empty((nj, 3)), np.empty(nv), np.empty(nv),
            np.empty(nv), np.empty((nj, 6)), np.empty((nj, 6)), np.empty((nj, 6)), np.empty(3), np.empty(3),
            np.empty(3), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)))


@njit(cache=True)
def run_period(n, nsub, dt, full_model, v_bound, f_bound, load_end, tree_i, axis, rot0, pos0, inertia, gravity,
               mus_i, mus_pts, w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c,
               hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
               q, v, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp,
               mode, gains, setpoint, ecu_state, enabled, meas, theta_prev, noise,
               rec_q, rec_v, rec_volt, rec_fd, rec_fl):  # type: ignore[no-untyped-def]
    """``n`` ECU periods of the plant with the compiled dynamics (msk.sim.dynamics): each the ECU tick, then
    ``nsub`` substeps of the scheme of msk.sim.plant with (H + h D) dv = h (tau - C v - tau_G) for the
    linearly implicit velocity update.  Records each tick's end state.  Returns (status, ticks done)."""
    return run_period_into(period_scratch(tree_i.shape[0], q.shape[0], v.shape[0]), n, nsub, dt, full_model,
                           v_bound, f_bound, load_end, tree_i, axis, rot0, pos0, inertia, gravity, mus_i, mus_pts,
                           w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c, hand_on, hand_q, hand_v, hand_k,
                           hand_c, tau_ext, q, v, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau,
                           damp, mode, gains, setpoint, ecu_state, enabled, meas, theta_prev, noise, rec_q, rec_v,
                           rec_volt, rec_fd, rec_fl)


@njit(cache=True)
def run_period_into(scratch, n, nsub, dt, full_model, v_bound, f_bound, load_end, tree_i, axis, rot0, pos0, inertia,
                    gravity, mus_i, mus_pts, w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c,
                    hand_on, hand_q, hand_v, hand_k, hand_c, tau_ext,
                    q, v, i_a, theta, theta_dot, voltage, l, L, wstatus, f_drive, f_load, tau, damp,
                    mode, gains, setpoint, ecu_state, enabled, meas, theta_prev, noise,
                    rec_q, rec_v, rec_volt, rec_fd, rec_fl):  # type: ignore[no-untyped-def]
    """:func:`run_period` with its scratch arrays given (:func:`period_scratch`)."""
    parent, kind, idx_q, idx_v = tree_i[:, 0], tree_i[:, 1], tree_i[:, 2], tree_i[:, 3]
    nv = v.shape[0]
    h = dt / nsub
    (H, bias, rhs, dv, qnew, rot, pos, s_R, s_p, s_zero, s_e, s_col, s_V, s_A, s_F, g_p, g_x, g_c, g_r,
     g_rj, g_tmp) = scratch
    for k in range(n):
        ecu_tick(mode, gains, setpoint, ecu_state, enabled, mp, theta, i_a, f_drive, f_load, load_end, noise[k],
                 theta_prev, dt, meas, voltage)
        for _s in range(nsub):
            mass_matrix_and_bias_into(parent, kind, idx_q, idx_v, axis, rot0, pos0, inertia, gravity, q, v, H, bias,
                                      s_R, s_p, s_zero, s_e, s_col, s_V, s_A, s_F)
            for a in range(nv):
                rhs[a] = h * (tau[a] - bias[a])
                for b in range(nv):
                    H[a, b] += h * damp[a, b]
            _solve_inplace(H, rhs, dv)
            st = _advance_into(h, full_model, v_bound, f_bound, kind, idx_q, idx_v, parent, axis, rot0, pos0,
                               mus_i, mus_pts, w_rot, w_radius, mp, jf, tendon_eps, lim, lim_k, lim_c, hand_on,
                               hand_q, hand_v, hand_k, hand_c, tau_ext, q, v, dv, i_a, theta, theta_dot, voltage, l,
                               L, wstatus, f_drive, f_load, tau, damp, qnew, rot, pos, g_p, g_x, g_c,
                               g_r, g_rj, g_tmp)
            if st != OK:
                return st, k
        rec_q[k] = q
        rec_v[k] = v
        rec_volt[k] = voltage
        rec_fd[k] = f_drive
        rec_fl[k] = f_load
    return OK, n
