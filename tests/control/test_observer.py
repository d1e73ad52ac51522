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
