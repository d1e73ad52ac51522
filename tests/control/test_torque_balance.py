"""msk.control.torque_balance: the filtered momentum balance against a skeleton integrated under known torques
(a driving torque and a joint friction whose coefficients it must give back), and the joint solve of lengths
and torques in msk.control.adaptation against the closed-form stacked least squares."""

from __future__ import annotations

import numpy as np

from msk.control.adaptation import AdaptationSettings, ChartBasis, LengthMonitor
from msk.control.torque_balance import TorqueBalance

DT = 0.005
T_FILTER = 0.05


def _simulate(sk, torque, seconds, sub=50):
    """The skeleton (Pinocchio's ABA, semi-implicit Euler at DT / sub) under ``torque(t, alpha, v)``;
    the pose and velocity every DT."""
    a, v = sk.neutral(), np.zeros(sk.nv)
    for j in sk.joints:
        if not j.is_spherical:
            a[j.idx_q] = 0.8
    h = DT / sub
    out = []
    for k in range(int(seconds / DT)):
        out.append((k * DT, a.copy(), v.copy()))
        for i in range(sub):
            t = k * DT + i * h
            v = v + h * sk.forward_dynamics(a, v, torque(t, a, v))
            a = sk.integrate(a, v, h)
    return out


def _hold(sk):
    """A PD torque about the start pose [Nm] (keeps the skeleton near it: speeds of a few rad/s)."""
    a0 = _simulate(sk, lambda t, a, v: np.zeros(sk.nv), DT)[0][1]

    def tau(a, v):
        return 0.5 * sk.difference(a, a0) - 0.02 * v
    return tau


def test_momentum_balance_is_the_filtered_torque_and_gives_back_the_friction(anthrob):
    sk = anthrob.skeleton
    nv = sk.nv
    w = np.array([3.0, 4.0, 5.0, 6.0])                      # rad/s: fast enough that C^T v matters
    amp = np.array([0.5, 0.5, 0.4, 0.3])                     # Nm about gravity
    b, c, eps = 0.05, 0.03, 0.01                            # viscous [Nm s/rad], Coulomb [Nm], smoothing [rad/s]

    hold = _hold(sk)

    def drive(t, a, v):
        return sk.gravity(a) + hold(a, v) + amp * np.sin(w * t)

    def total(t, a, v):
        return drive(t, a, v) - b * v - c * np.tanh(v / eps)

    traj = _simulate(sk, total, 3.0)
    # the model's muscle torque is the driving torque: L = -I, f = drive (tau = -L^T f)
    tb = TorqueBalance(sk, 0, DT, T_FILTER, smooth=eps)
    L = -np.eye(nv)
    ys, Xs, coriolis = [], [], []
    for t, a, v in traj:
        ready = tb.observe(a, v, drive(t, a, v), L, np.zeros((nv, 0)))
        coriolis.append(np.abs(sk.coriolis_matrix(a, v).T @ v).max())
        if ready:
            ys.append(tb.y.copy())
            Xs.append(tb.X.copy())
    Y, X = np.array(ys), np.array(Xs)
    assert len(Y) > 400 and max(coriolis) > 0.02             # the C^T v term is exercised
    assert max(np.abs(v).max() for _, _, v in traj) < 10.0
    # what is left of the torques is the friction: y = F[-b v - c tanh(v / eps)], linear in (b, c) per axis
    fit = np.linalg.lstsq(X.reshape(-1, 2 * nv), Y.reshape(-1), rcond=None)[0]
    np.testing.assert_allclose(fit[:nv], -b, rtol=0.1)
    np.testing.assert_allclose(fit[nv:], -c, rtol=0.1)
    resid = Y - X @ fit
    assert np.sqrt((resid ** 2).mean()) < 0.05 * np.sqrt((Y ** 2).mean())


def test_momentum_balance_of_a_wrong_model_is_its_torque_error(anthrob):
    """No friction; the model's Jacobian misses a known torque: y is that torque low-passed (the first-order
    filter's steady state for a sinusoid: gain 1 / sqrt(1 + (w T)^2), lag atan(w T) / w)."""
    sk = anthrob.skeleton
    nv = sk.nv
    w, amp = 2.0, np.array([0.1, -0.08, 0.06, 0.05])

    def missing(t):
        return amp * np.sin(w * t)

    hold = _hold(sk)
    traj = _simulate(sk, lambda t, a, v: sk.gravity(a) + hold(a, v) + missing(t), 4.0)
    tb = TorqueBalance(sk, 0, DT, T_FILTER)
    L = -np.eye(nv)
    gain, lag = 1.0 / np.sqrt(1.0 + (w * T_FILTER) ** 2), np.arctan(w * T_FILTER) / w
    err = []
    for t, a, v in traj:
        if tb.observe(a, v, sk.gravity(a) + hold(a, v), L, np.zeros((nv, 0))) and t > 1.0:
            # the difference of the momentum over a period belongs to the middle of that period
            err.append(tb.y - gain * amp * np.sin(w * (t - DT / 2 - lag)))
    assert np.abs(np.array(err)).max() < 0.05 * amp.max()
    assert max(np.abs(v).max() for _, _, v in traj) > 0.5          # it moved


class _Zero:
    """A model that is zero everywhere (lengths and Jacobian), for the joint solve."""

    def __init__(self, m, nv):
        self.m, self.nv = m, nv

    def lengths_and_jacobian(self, alpha):
        return np.zeros(self.m), np.zeros((self.m, self.nv))


def test_joint_solve_is_the_stacked_weighted_least_squares(anthrob):
    sk = anthrob.skeleton
    m, nv = len(anthrob.muscles), sk.nv
    basis = ChartBasis.for_skeleton(sk, 1)
    p = basis.p
    q = 3
    rng = np.random.default_rng(3)
    B = rng.normal(size=(m, q, p)) * 0.5
    B[:, 0, :] = 0.0
    B[:, 0, 0] = 1.0                                           # row 0: the offset
    settings = AdaptationSettings(memory=2.0, rho=1e-3, rho_offset=1e-3, significant_min=0.0, torque_min=0,
                                  torque_gate=np.inf, max_anchor=1.0)
    tb = TorqueBalance(sk, m * q, DT, T_FILTER)
    mon = LengthMonitor(anthrob, _Zero(m, nv), basis, DT, settings, subspace=B, applied=True, torque=tb)
    mon.shaped[:] = True
    # length samples (per muscle, their own features) and torque samples, fed through the buffers
    n = 40
    Psi = rng.normal(size=(n, m, q))
    R = rng.normal(size=(n, m)) * 1e-3
    Xt = rng.normal(size=(n, nv, tb.nx))
    Yt = rng.normal(size=(n, nv)) * 0.02
    N = settings.solve_every
    for s0 in range(0, n, N):
        mon._Pb[:] = Psi[s0:s0 + N]
        mon._Rb[:] = R[s0:s0 + N]
        mon._Ub[:] = True
        mon._Ob[:] = True
        mon._Eb[:] = 0.0
        mon._Xb[:] = Xt[s0:s0 + N]
        mon._Yb[:] = Yt[s0:s0 + N]
        mon._Tb[:] = True
        mon._nb = N
        mon._flush()
    w = mon._solve_joint(np.ones(m, dtype=bool))
    # the closed form: rows sqrt(lam^age) psi / sl for every length sample, sqrt(lam^age) X / st for every
    # torque sample, sqrt(rho) for the ridges
    lam = 1.0 - DT / settings.memory
    sl, st = settings.length_sigma, settings.torque_sigma
    nx = tb.nx
    rows, rhs = [], []
    for k in range(n):
        g = np.sqrt(lam ** (n - 1 - k))
        for i in range(m):
            r = np.zeros(nx)
            r[i * q:(i + 1) * q] = Psi[k, i]
            rows.append(g * r / sl)
            rhs.append(g * R[k, i] / sl)
        rows += list(g * Xt[k] / st)
        rhs += list(g * Yt[k] / st)
    ridge = np.concatenate([np.tile([settings.rho_offset] + [settings.rho] * (q - 1), m),
                            np.full(2 * nv, settings.rho_friction)])
    rows += list(np.diag(np.sqrt(ridge / sl ** 2)))
    rhs += [0.0] * nx
    ref = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    np.testing.assert_allclose(mon._xt, ref, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(w, ref[:m * q].reshape(m, q), rtol=1e-6, atol=1e-10)


def _feed(mon, X, Y):
    """Feed torque samples through the monitor's buffers (no length samples), one block at a time."""
    N = mon.s.solve_every
    for s0 in range(0, len(X), N):
        mon._Ub[:] = False
        mon._Ob[:] = False
        mon._Xb[:], mon._Yb[:], mon._Tb[:] = X[s0:s0 + N], Y[s0:s0 + N], True
        mon._nb = N
        mon._flush()
        mon._solve()


def test_torque_gate_refuses_outliers_and_reopens_when_the_plant_changed(anthrob):
    sk = anthrob.skeleton
    m, nv = len(anthrob.muscles), sk.nv
    basis = ChartBasis.for_skeleton(sk, 1)
    q = 3
    rng = np.random.default_rng(4)
    B = rng.normal(size=(m, q, basis.p)) * 0.5
    settings = AdaptationSettings(memory=1.0, significant_min=0.0, torque_min=50, regate=200)
    tb = TorqueBalance(sk, m * q, DT, T_FILTER)
    mon = LengthMonitor(anthrob, _Zero(m, nv), basis, DT, settings, subspace=B, applied=True, torque=tb)
    mon.shaped[:] = True
    x1 = np.zeros(tb.nx)
    x1[-2 * nv:] = [-0.02] * nv + [-0.01] * nv                # a joint friction only
    X = rng.normal(size=(400, nv, tb.nx)) * 0.1
    _feed(mon, X[:200], X[:200] @ x1)
    np.testing.assert_allclose(mon._xt[-2 * nv:], x1[-2 * nv:], atol=1e-3)
    # single outliers are refused and change nothing
    Y = X[200:220] @ x1
    Y[::5] += 1.0
    _feed(mon, X[200:220], Y)
    assert mon.t_refused == 4 and mon.t_reopened == 0
    np.testing.assert_allclose(mon._xt[-2 * nv:], x1[-2 * nv:], atol=1e-3)
    # the friction changed for good: refused until regate samples in a row, then learned
    x2 = x1.copy()
    x2[-2 * nv:] *= 200.0
    Xn = rng.normal(size=(2000, nv, tb.nx)) * 0.1
    _feed(mon, Xn, Xn @ x2)
    assert mon.t_reopened >= 1
    np.testing.assert_allclose(mon._xt[-2 * nv:], x2[-2 * nv:], rtol=0.05)
