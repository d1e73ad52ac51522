"""Contracts of the high-gain observer (Eq. 8.1-8.2): convergence on a slow, delayed sensor, better velocity
than numerical differentiation, pass-through joints, manifold invariants."""

from __future__ import annotations

import numpy as np
import pytest

from msk import load_robot
from msk.control.observer import HighGainObserver
from msk.core.errors import FaultError, InputError
from msk.io.control_toml import load_control_params
from msk.model import quaternion as quat

DT = 5e-3          # host period [s]
RATE = 60.0        # motion-capture frame rate [Hz] (Chapter 8)
LATENCY = 0.0043   # motion-capture latency [s]
AXIS = np.array([0.6, -0.8, 0.0])
AMP, OMEGA = 0.5, 2 * np.pi * 0.5  # shoulder: 0.5 rad at 0.5 Hz about AXIS


@pytest.fixture(scope="module")
def anthrob():
    return load_robot("anthrob")


def motion(t: float):
    """A sinusoid of the shoulder about a fixed axis and of the elbow: alpha, v, a (moving frame)."""
    th, thd = AMP * np.sin(OMEGA * t), AMP * OMEGA * np.cos(OMEGA * t)
    thdd = -AMP * OMEGA ** 2 * np.sin(OMEGA * t)
    alpha = np.concatenate([quat.to_pinocchio(quat.from_axis_angle(AXIS, th)), [0.8 + 0.3 * np.sin(1.3 * t)]])
    v = np.concatenate([thd * AXIS, [0.39 * np.cos(1.3 * t)]])
    a = np.concatenate([thdd * AXIS, [-0.507 * np.sin(1.3 * t)]])
    return alpha, v, a


def run(skel, obs: HighGainObserver, T: float, noise: float = 0.0, seed: int = 0, gamma_scale: float = 1.0):
    """Feed the observer a 60 Hz, 4.3 ms-late shoulder measurement (held between frames) and a fast elbow.

    Returns per-tick true/estimated states and the finite-difference velocity of the frames."""
    rng = np.random.default_rng(seed)
    held, prev, fd, last = None, None, np.zeros(3), -1
    out = []
    for k in range(int(round(T / DT))):
        t = k * DT
        j = int(np.floor((t - LATENCY) * RATE))  # the newest frame that has arrived
        if j >= 0 and j != last:
            frame = motion(j / RATE)[0]
            if noise:
                frame = skel.integrate(frame, np.concatenate([rng.normal(0, noise, 3), [0.0]]))
            prev, held, last = held, frame, j
            if prev is not None:
                fd = skel.difference(prev, held)[0:3] * RATE
        alpha, v, a = motion(t)
        y = (held if held is not None else motion(0.0)[0]).copy()
        y[4] = alpha[4]  # the elbow potentiometer is fast
        est = obs.step(y, gamma_scale * a, v_meas=v)
        out.append((t, alpha, v, est, fd.copy(), y))
    return out


def shoulder_errors(skel, out, t_from: float):
    rows = [r for r in out if r[0] >= t_from]
    dv = np.array([np.linalg.norm(r[3].v[0:3] - r[2][0:3]) for r in rows])
    dv_fd = np.array([np.linalg.norm(r[4] - r[2][0:3]) for r in rows])
    da = np.array([skel.angle_errors(r[3].alpha, r[1])["shoulder"] for r in rows])
    da_meas = np.array([skel.angle_errors(r[5], r[1])["shoulder"] for r in rows])
    return dv, dv_fd, da, da_meas


def test_converges_on_a_slow_delayed_sensor(anthrob):
    skel = anthrob.skeleton
    obs = HighGainObserver(skel, 60.0, 60.0, DT, joints=["shoulder"], latency=LATENCY)
    out = run(skel, obs, T=10.0)
    dv, dv_fd, da, da_meas = shoulder_errors(skel, out, t_from=6.0)
    vmax = AMP * OMEGA
    assert dv.mean() < 0.01 * vmax and dv.max() < 0.05 * vmax  # converged velocity estimate
    assert dv.mean() < 0.25 * dv_fd.mean()                       # much better than differentiating frames
    assert da.mean() < 0.25 * da_meas.mean()                     # and better than the held, late frame
    # the error decays: the first second is far worse than the last four
    dv_early = shoulder_errors(skel, out, t_from=0.0)[0][: int(1.0 / DT)]
    assert dv_early.mean() > 5 * dv.mean()


def test_noise_is_filtered_where_differentiation_amplifies_it(anthrob):
    skel = anthrob.skeleton
    obs = HighGainObserver(skel, 60.0, 60.0, DT, joints=["shoulder"], latency=LATENCY)
    dv, dv_fd, _, _ = shoulder_errors(skel, run(skel, obs, T=8.0, noise=0.002), t_from=5.0)
    assert dv.mean() < 0.1 * dv_fd.mean()


def test_predict_mode_removes_the_hold_and_latency_lag(anthrob):
    skel = anthrob.skeleton
    res = {}
    for mode in ("predict", "hold"):
        obs = HighGainObserver(skel, 60.0, 60.0, DT, joints=["shoulder"], mode=mode, latency=LATENCY)
        res[mode] = shoulder_errors(skel, run(skel, obs, T=8.0), t_from=5.0)
    assert res["predict"][2].mean() < 0.5 * res["hold"][2].mean()
    assert res["hold"][2].mean() < res["hold"][3].mean() * 1.2  # hold: about as late as the measurement


def test_estimates_stay_on_the_manifold_and_pass_through(anthrob):
    skel = anthrob.skeleton
    obs = HighGainObserver(skel, 120.0, 120.0, DT, joints=["shoulder"], latency=LATENCY)
    out = run(skel, obs, T=2.0, noise=0.002)
    elbow = skel.joint("elbow")
    for _, _, v, est, _, y in out:
        assert np.linalg.norm(est.alpha[0:4]) == pytest.approx(1.0, abs=1e-12)
        assert est.alpha[3] >= 0.0  # hemisphere w >= 0
        assert est.alpha[elbow.idx_q] == y[elbow.idx_q]  # pass-through: the measurement itself
        assert est.v[elbow.idx_v] == v[elbow.idx_v]      # ... and the caller's velocity
        assert est.dq[elbow.idx_v] == 0.0


def test_pass_through_velocity_by_backward_difference(anthrob):
    skel = anthrob.skeleton
    obs = HighGainObserver(skel, 60.0, 60.0, DT, joints=["shoulder"])
    elbow = skel.joint("elbow")
    y = skel.neutral()
    for k in range(3):
        y = y.copy()
        y[elbow.idx_q] = 0.5 + 0.01 * k
        est = obs.step(y)
    assert est.v[elbow.idx_v] == pytest.approx(0.01 / DT)


def test_velocity_is_learnt_from_position_alone_when_the_model_is_right(anthrob):
    # constant velocity (gamma0 = 0 is then the exact model), fast sensor on every joint
    skel = anthrob.skeleton
    obs = HighGainObserver(skel, 60.0, 60.0, DT)
    v_true = np.array([0.2, -0.1, 0.3, 0.5])
    alpha = skel.neutral()
    alpha[4] = 0.3
    for _ in range(int(6.0 / DT)):
        alpha = skel.integrate(alpha, v_true, DT)
        est = obs.step(alpha, np.zeros(4))
    np.testing.assert_allclose(est.v, v_true, atol=2e-3)
    assert skel.angle_errors(est.alpha, alpha)["shoulder"] < 1e-3


def test_from_params_and_input_errors(anthrob):
    p = load_control_params(anthrob).observer
    obs = HighGainObserver.from_params(anthrob.skeleton, p, DT)
    assert obs.joints == ("shoulder",) and obs.mode == "predict"
    np.testing.assert_array_equal(obs.h1, 60.0)
    with pytest.raises(InputError):
        HighGainObserver(anthrob.skeleton, 60.0, 60.0, DT, joints=["knee"])
    with pytest.raises(InputError):
        HighGainObserver(anthrob.skeleton, -1.0, 60.0, DT)
    with pytest.raises(InputError):
        HighGainObserver(anthrob.skeleton, 60.0, 60.0, DT, mode="magic")
    with pytest.raises(InputError):
        obs.step(np.zeros(3))
    bad = anthrob.skeleton.neutral()
    bad[4] = np.nan
    with pytest.raises(FaultError):
        obs.step(bad)


# ---- Eq. 8.2 tick by tick, by hand (hopper2: ball hip q[0:4] v[0:3], hinge knee q[4] v[3]) ----------------
def _rotvec_between(q0, q1):
    """Moving-frame rotation vector from q0 to q1 (scipy), the tangent Pinocchio's difference returns."""
    from scipy.spatial.transform import Rotation

    return (Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).as_rotvec()


@pytest.mark.parametrize("mode", ["hold", "predict"])
def test_knee_observer_ticks_by_hand(hopper2, mode):
    from scipy.spatial.transform import Rotation

    obs = HighGainObserver(hopper2.skeleton, [1.0, 1.0, 1.0, 40.0], [1.0, 1.0, 1.0, 400.0], DT,
                           joints=("knee",), mode=mode, latency=0.01)
    hip0, hip1 = Rotation.from_rotvec([0.1, 0.0, 0.0]).as_quat(), Rotation.from_rotvec([0.1, 0.02, 0.0]).as_quat()
    e0 = obs.step(np.concatenate([hip0, [0.2]]), gamma0=[0.0, 0.0, 0.0, 3.0])
    assert e0.alpha[4] == 0.2 and e0.v[3] == 0.0 and e0.new_sample
    # tick 1, a new sample 0.25 rad: propagate (alpha 0.2, v = dt gamma0 = 0.015), its age 10 ms + dt / 2
    v_p = DT * 3.0
    meas = 0.25 + (v_p * (0.01 + 0.5 * DT) if mode == "predict" else 0.0)
    dq = meas - 0.2
    a1, v1 = 0.2 + DT * 40.0 * dq, v_p + DT * 400.0 * dq
    e1 = obs.step(np.concatenate([hip1, [0.25]]), gamma0=[0.0, 0.0, 0.0, -2.0])
    assert e1.alpha[4] == pytest.approx(a1, rel=1e-12) and e1.v[3] == pytest.approx(v1, rel=1e-12)
    assert e1.dq[3] == pytest.approx(dq, rel=1e-12) and e1.new_sample
    # the hip passes through: its measurement, and the backward difference as its velocity
    np.testing.assert_allclose(e1.alpha[:4], hip1, atol=1e-12)
    np.testing.assert_allclose(e1.v[:3], _rotvec_between(hip0, hip1) / DT, rtol=1e-9)
    assert np.all(e1.dq[:3] == 0.0)
    # tick 2, the sample held: propagate with gamma0 = -2, the age grows by dt
    a_p, v_p = a1 + DT * v1, v1 + DT * (-2.0)
    meas = 0.25 + (v_p * (0.01 + 1.5 * DT) if mode == "predict" else 0.0)
    dq = meas - a_p
    e2 = obs.step(np.concatenate([hip1, [0.25]]))
    assert not e2.new_sample
    assert e2.alpha[4] == pytest.approx(a_p + DT * 40.0 * dq, rel=1e-12)
    assert e2.v[3] == pytest.approx(v_p + DT * 400.0 * dq, rel=1e-12)
    np.testing.assert_allclose(e2.v[:3], 0.0, atol=1e-12)
    # tick 3: no gamma0 given at tick 2, so the velocity propagates unchanged
    a_p, v_p = e2.alpha[4] + DT * e2.v[3], e2.v[3]
    meas = 0.25 + (v_p * (0.01 + 2.5 * DT) if mode == "predict" else 0.0)
    e3 = obs.step(np.concatenate([hip1, [0.25]]), v_meas=[0.5, -0.5, 0.25, 9.0])
    assert e3.v[3] == pytest.approx(v_p + DT * 400.0 * (meas - a_p), rel=1e-12)
    np.testing.assert_array_equal(e3.v[:3], [0.5, -0.5, 0.25])      # the caller's velocity passes through


def test_ball_observer_tick_by_hand(hopper2):
    """Observed ball joint, hold mode: dq = vec(Q~ o Q_y) (Eq. 5.23), alpha = alpha (+) h1 dq dt (the
    exponential map, scipy), v = v + h2 dq dt."""
    from scipy.spatial.transform import Rotation

    h1, h2 = np.array([30.0, 20.0, 10.0, 1.0]), np.array([300.0, 200.0, 100.0, 1.0])
    obs = HighGainObserver(hopper2.skeleton, h1, h2, DT, joints=("hip",), mode="hold")
    q0 = Rotation.from_rotvec([0.1, -0.05, 0.2]).as_quat()
    obs.reset(np.concatenate([q0, [0.3]]), v=[0.2, -0.1, 0.3, 0.0])
    qy = Rotation.from_rotvec([0.15, -0.02, 0.18]).as_quat()
    e = obs.step(np.concatenate([qy, [0.3]]))
    # propagate: q0 (+) v dt
    rp = Rotation.from_quat(q0) * Rotation.from_rotvec(np.array([0.2, -0.1, 0.3]) * DT)
    d = (rp.inv() * Rotation.from_quat(qy)).as_quat()
    dq = d[:3] * np.sign(d[3])
    np.testing.assert_allclose(e.dq[:3], dq, rtol=1e-9)
    want = (rp * Rotation.from_rotvec(h1[:3] * dq * DT)).as_quat()
    np.testing.assert_allclose(e.alpha[:4] * np.sign(e.alpha[3]), want * np.sign(want[3]), atol=1e-12)
    np.testing.assert_allclose(e.v[:3], [0.2, -0.1, 0.3] + DT * h2[:3] * dq, rtol=1e-12)


def test_advance_is_step_composed_as_the_state_estimator_does(anthrob):
    """advance(y, g, v, n_normalize=2, out_norm=1, vm_nan=True), msk run's one call per tick, equals
    normalize(step(normalize(y), g, v_meas=v with NaN where not finite).alpha) tick by tick (the same bits),
    on a 60 Hz held shoulder with non-finite sensor velocities; a reset to a pose and an explicit first
    new_sample=False take the same paths in both."""
    skel = anthrob.skeleton
    p = load_control_params(anthrob)
    a1, a2 = (HighGainObserver.from_params(skel, p.observer, DT) for _ in range(2))
    rng = np.random.default_rng(3)
    for k in range(200):
        alpha, v, acc = motion(k * DT)
        y = alpha.copy()
        if k % 12:                                     # the shoulder held between frames
            y[:4] = motion((k - k % 12) * DT)[0][:4]
        y *= rng.uniform(0.9, 1.1)                     # quaternions off unit norm
        vs = v.copy()
        vs[:3] = [np.nan, np.inf, -np.inf] if k % 2 else np.nan
        ga, gv, _, new = a1.advance(y, acc, vs, n_normalize=2, out_norm=1, vm_nan=True)
        est = a2.step(skel.normalize(y), acc, v_meas=np.where(np.isfinite(vs), vs, np.nan))
        np.testing.assert_array_equal(ga, skel.normalize(est.alpha))
        np.testing.assert_array_equal(gv, est.v)
        assert new == est.new_sample
    for o in (a1, a2):
        o.reset(motion(0.0)[0], np.ones(4))
    e1 = a1.step(motion(0.01)[0], new_sample=False)
    e2 = a2.advance(motion(0.01)[0], None, None, new_sample=False)
    np.testing.assert_array_equal(e1.alpha, e2[0])
    np.testing.assert_array_equal(e1.v, e2[1])
