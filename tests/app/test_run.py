"""msk.app.run's state estimate (the host loop's first part): the observer's one compiled call per tick is the
composition it replaced, to the bit."""

from __future__ import annotations

import numpy as np

from msk.app.run import StateEstimator
from msk.backend.backend import Measurement
from msk.control.observer import HighGainObserver
from msk.io.control_toml import load_control_params
from msk.model import quaternion as quat

DT = 5e-3


def _meas(sk, t: float, alpha: np.ndarray, v: np.ndarray) -> Measurement:
    m = 11
    z = np.zeros(m)
    return Measurement(t, alpha, v, np.zeros(len(sk.joints)), np.ones(len(sk.joints), bool), z, z, z + 5.0, z, z)


def test_estimate_with_the_observer_is_observer_step_composed(anthrob):
    """estimate() = normalize(observer.step(normalize(alpha), a_ref, v_meas = v with NaN where not finite).alpha)
    and its v, tick by tick, on a held 60 Hz shoulder with no velocity sensor and quaternions off unit norm."""
    sk = anthrob.skeleton
    p = load_control_params(anthrob)
    est = StateEstimator(anthrob, DT, HighGainObserver.from_params(sk, p.observer, DT))
    ref = HighGainObserver.from_params(sk, p.observer, DT)
    rng = np.random.default_rng(7)
    axis = np.array([0.6, -0.8, 0.0])
    for k in range(150):
        t = k * DT
        th = 0.5 * np.sin(np.pi * (t - t % (1 / 60)))              # the shoulder held between frames
        alpha = np.concatenate([quat.to_pinocchio(quat.from_axis_angle(axis, th)), [0.3 * np.sin(t)]])
        alpha[:4] *= rng.uniform(0.95, 1.05)
        v = np.array([np.nan, np.nan, np.inf if k % 5 == 0 else np.nan, 0.3 * np.cos(t)])
        acc = rng.normal(size=4)
        a_got, v_got = est.estimate(_meas(sk, t, alpha, v), acc)
        e = ref.step(sk.normalize(alpha), gamma0=acc, v_meas=np.where(np.isfinite(v), v, np.nan))
        np.testing.assert_array_equal(a_got, sk.normalize(e.alpha))
        np.testing.assert_array_equal(v_got, e.v)


def test_estimate_without_the_observer_differences_the_missing_velocities(anthrob):
    sk = anthrob.skeleton
    est = StateEstimator(anthrob, DT)
    a0, a1 = sk.neutral(), sk.integrate(sk.neutral(), np.array([0.1, -0.2, 0.05, 0.3]), DT)
    v = np.array([np.nan, np.nan, np.nan, 0.7])
    _, v0 = est.estimate(_meas(sk, 0.0, a0, v), np.zeros(4))
    np.testing.assert_array_equal(v0, [0.0, 0.0, 0.0, 0.7])
    a, v1 = est.estimate(_meas(sk, DT, a1, v), np.zeros(4))
    np.testing.assert_allclose(v1[:3], [0.1, -0.2, 0.05], atol=1e-12)
    assert v1[3] == 0.7
    np.testing.assert_array_equal(a, sk.normalize(a1))


def test_estimate_without_the_observer_normalises_and_fills_inf(anthrob):
    """The sensors' quaternion off unit norm and on w < 0 comes back unit on w >= 0; an infinite velocity
    counts as missing (the backward difference); the measurement's arrays are not written to."""
    sk = anthrob.skeleton
    est = StateEstimator(anthrob, DT)
    a0 = sk.neutral()
    est.estimate(_meas(sk, 0.0, a0, np.full(4, np.nan)), np.zeros(4))
    a1 = sk.integrate(a0, np.array([0.2, 0.1, -0.3, 0.0]), DT)
    raw = a1.copy()
    raw[:4] *= -1.04                                   # the same rotation, off norm, w < 0
    v = np.array([np.inf, -np.inf, np.nan, 0.25])
    raw_in, v_in = raw.copy(), v.copy()
    a, v1 = est.estimate(_meas(sk, DT, raw, v), np.zeros(4))
    np.testing.assert_allclose(a, a1, atol=1e-15)
    assert a[3] >= 0 and abs(np.linalg.norm(a[:4]) - 1.0) < 1e-15
    np.testing.assert_allclose(v1, [0.2, 0.1, -0.3, 0.25], atol=1e-12)
    np.testing.assert_array_equal(raw, raw_in)
    np.testing.assert_array_equal(v, v_in)


def test_estimate_without_the_observer_refuses_a_wrong_shape(anthrob):
    import pytest

    from msk.core.errors import InputError

    sk = anthrob.skeleton
    est = StateEstimator(anthrob, DT)
    with pytest.raises(InputError, match="nq = 5"):
        est.estimate(_meas(sk, 0.0, np.zeros(4), np.zeros(4)), np.zeros(4))
