"""The joint-sensor model of the simulator (msk.sim.sensors): sampling at the sensor's rate, latency, the
hold, the noise on a revolute angle and on a ball joint (a rotation q o exp(rotvec / 2) checked with
scipy's Rotation)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from msk.model.robot import JointSensor
from msk.sim.sensors import JointSensors, _perturb_quaternion

TICK = 1e-3


def truth(t):
    """hopper2's configuration at time t: hip rotating about z at 1 rad/s, knee angle = t."""
    hip = Rotation.from_rotvec([0.0, 0.0, t]).as_quat()
    return np.concatenate([hip, [t]]), np.array([0.0, 0.0, 1.0, 1.0])


def recorded(hopper2, specs, seed=0, until=0.5):
    s = JointSensors(hopper2, TICK, np.random.default_rng(seed))
    s.specs = specs
    t = np.arange(1, int(round(until / TICK)) + 1) * TICK
    q, v = zip(*(truth(x) for x in t), strict=True)
    s.record(t, np.array(q), np.array(v))
    return s


def test_rate_latency_and_hold(hopper2):
    hip = JointSensor(rate=60.0, latency=0.0043, velocity=False)
    knee = JointSensor(rate=250.0, latency=0.002, velocity=True)
    s = recorded(hopper2, [hip, knee])
    r = s.read(0.4)
    # hip: k = floor((0.4 - 0.0043) 60) = 23, sample time 23 / 60 = 0.38333 s, nearest tick 0.383 s
    assert r.sample_time[0] == pytest.approx(23 / 60)
    np.testing.assert_allclose(r.alpha[:4], truth(0.383)[0][:4], atol=1e-12)
    # knee: k = floor(0.398 * 250) = 99, sample 0.396 s
    assert r.sample_time[1] == pytest.approx(0.396)
    assert r.alpha[4] == pytest.approx(0.396)
    assert np.all(np.isnan(r.v[:3])) and r.v[3] == pytest.approx(1.0)
    assert r.fresh.tolist() == [True, True]
    # 2 ms later: the hip's sample is held (next at 24 / 60 + 4.3 ms = 0.4043 s), the knee's is new
    r = s.read(0.402)
    assert r.fresh.tolist() == [False, True]
    assert r.sample_time[0] == pytest.approx(23 / 60) and r.alpha[4] == pytest.approx(0.4)
    r = s.read(0.4044)
    assert r.fresh[0] and r.sample_time[0] == pytest.approx(24 / 60)


def test_perturbation_is_a_right_multiplied_rotation():
    q = Rotation.from_rotvec([0.3, -0.5, 0.2]).as_quat()
    for rv in ([0.01, -0.02, 0.03], [0.4, 0.1, -0.3]):
        want = (Rotation.from_quat(q) * Rotation.from_rotvec(rv)).as_quat()
        got = _perturb_quaternion(q, np.array(rv))
        np.testing.assert_allclose(got * np.sign(got[3]), want * np.sign(want[3]), atol=1e-12)
    np.testing.assert_array_equal(_perturb_quaternion(q, np.zeros(3)), q)


def test_noise_levels(hopper2):
    """Noise std 0.01 rad on the knee and on the hip's rotation-vector components, 0.05 rad/s on the knee
    velocity: measured over 400 fresh samples, within 15 %."""
    specs = [JointSensor(rate=1000.0, noise=0.01), JointSensor(rate=1000.0, noise=0.01, velocity=True,
                                                              velocity_noise=0.05)]
    s = recorded(hopper2, specs, seed=1)
    hip_err, knee_err, vel_err = [], [], []
    for k in range(50, 450):
        t = (k + 1) * TICK
        r = s.read(t)
        q_true, v_true = truth(round(t / TICK) * TICK)
        hip_err.append((Rotation.from_quat(q_true[:4]).inv() * Rotation.from_quat(r.alpha[:4])).as_rotvec())
        knee_err.append(r.alpha[4] - q_true[4])
        vel_err.append(r.v[3] - v_true[3])
    assert np.std(hip_err, axis=0) == pytest.approx([0.01] * 3, rel=0.15)
    assert np.std(knee_err) == pytest.approx(0.01, rel=0.15)
    assert np.std(vel_err) == pytest.approx(0.05, rel=0.15)
    assert abs(np.mean(knee_err)) < 0.003


def test_ideal_sensors_see_the_truth(hopper2):
    s = JointSensors(hopper2, TICK, np.random.default_rng(0), ideal=True)
    t = np.arange(1, 101) * TICK
    q, v = zip(*(truth(x) for x in t), strict=True)
    s.record(t, np.array(q), np.array(v))
    r = s.read(0.1)
    np.testing.assert_allclose(r.alpha, truth(0.1)[0], atol=1e-12)
    np.testing.assert_allclose(r.v, truth(0.1)[1])


def test_a_sample_due_exactly_now_is_seen(hopper2):
    """(0.3 - 0.1) * 10 = 1.9999999999999998 in floating point: the sample of 0.2 s, due at 0.3 s with 0.1 s
    latency, is read at 0.3 s all the same."""
    s = recorded(hopper2, [JointSensor(rate=10.0, latency=0.1), JointSensor(rate=10.0, latency=0.1)])
    r = s.read(0.3)
    assert r.sample_time[1] == pytest.approx(0.2) and r.alpha[4] == pytest.approx(0.2)


def test_recording_in_several_calls_keeps_every_tick(hopper2):
    s = JointSensors(hopper2, TICK, np.random.default_rng(0), ideal=True)
    for start in (1, 4, 7):                       # ticks 1-3, 4-6, 7-9, one call each
        t = np.arange(start, start + 3) * TICK
        q, v = zip(*(truth(x) for x in t), strict=True)
        s.record(t, np.array(q), np.array(v))
    for k in range(1, 10):
        assert s.read(k * TICK).alpha[4] == pytest.approx(k * TICK)


def test_changing_specs_or_offset_replans_the_reading(hopper2):
    """read() works from a per-joint plan; setting specs or the offset after construction re-plans it."""
    rng = np.random.default_rng(0)
    s = JointSensors(hopper2, 1e-3, rng)
    t = np.arange(1, 301) * 1e-3
    alpha = np.tile(hopper2.skeleton.neutral(), (300, 1))
    s.record(t, alpha, np.zeros((300, hopper2.skeleton.nv)))
    s.specs = [JointSensor(rate=1000.0), JointSensor(rate=100.0, latency=0.02)]
    r = s.read(0.3)
    assert r.sample_time[0] == pytest.approx(0.3) and r.sample_time[1] == pytest.approx(0.28)
    s.offset = np.array([0.0, 0.0, 0.0, 0.05])
    s2 = JointSensors(hopper2, 1e-3, np.random.default_rng(0), offset=np.array([0.0, 0.0, 0.0, 0.05]))
    s2.record(t, alpha, np.zeros((300, hopper2.skeleton.nv)))
    s2.specs = [JointSensor(rate=1000.0), JointSensor(rate=100.0, latency=0.02)]
    knee = hopper2.skeleton.joints[1].idx_q
    assert s2.read(0.3).alpha[knee] == pytest.approx(0.05)
    s._held = [None, None]
    assert s.read(0.3).alpha[knee] == pytest.approx(0.05)
