"""msk.control.length_watch: the compiled measured lengths against msk.control.adaptation.measured_lengths
(Eq. 4.30, linear and progressive springs, slack tendons), and the watching monitor (every run without
--adapt-model) finding the same slip, at the same time, as the learning one."""

from __future__ import annotations

import dataclasses

import numpy as np

from msk.control.adaptation import ChartBasis, LengthMonitor, _LengthSensor, measured_lengths
from msk.control.length_watch import residuals


def test_residuals_are_the_measured_lengths_less_the_model(anthrob):
    m = len(anthrob.muscles)
    # a progressive spring on half of the muscles (Eq. 4.29), so both branches are checked
    muscles = [dataclasses.replace(mu, spring=dataclasses.replace(mu.spring, hardening=0.02 * (i % 2)))
               for i, mu in enumerate(anthrob.muscles)]
    robot = dataclasses.replace(anthrob, muscles=muscles)
    sn = _LengthSensor(robot)
    assert sn.lin.any() and not sn.lin.all()
    rng = np.random.default_rng(2)
    f_min, f_max = np.full(m, 1.0), np.full(m, 40.0)
    for _ in range(50):
        theta = rng.normal(0.0, 3.0, m)
        force = rng.uniform(-2.0, 60.0, m)           # slack (negative readings), taut, above f_max
        l_model = rng.normal(0.0, 0.01, m)
        r, ok = np.zeros(m), np.zeros(m, dtype=bool)
        residuals(theta, force, l_model, sn.rs, sn.k0, sn.lin, sn.b, f_min, f_max, r, ok)
        ref = measured_lengths(robot, theta, np.maximum(force, 0.0)) - l_model
        np.testing.assert_allclose(r, ref, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(ok, (force >= f_min) & (force <= f_max))


class _Zero:
    def __init__(self, m, nv):
        self.m, self.nv = m, nv

    def lengths_and_jacobian(self, alpha):
        return np.zeros(self.m), np.zeros((self.m, self.nv))


def test_the_watching_monitor_finds_the_slip_the_learning_one_finds(anthrob):
    m, nv = len(anthrob.muscles), anthrob.skeleton.nv
    sk = anthrob.skeleton
    sn = _LengthSensor(anthrob)
    tri = anthrob.muscle_index("triceps")
    mons = [LengthMonitor(anthrob, _Zero(m, nv), ChartBasis.for_skeleton(sk, 1), 0.005, applied=a)
            for a in (False, True)]
    rng = np.random.default_rng(9)
    found = [[], []]
    a = sk.neutral()
    for k in range(1200):
        l_true = rng.normal(scale=3e-4, size=m)
        if k >= 1000:
            l_true[tri] -= 0.010                    # the tendon slipped 10 mm (Eq. 4.30: l0 grew)
        f = np.full(m, 10.0)
        theta = (sn(np.zeros(m), f) - l_true) / sn.rs
        for j, mon in enumerate(mons):
            found[j] += mon.observe(1.0 + 0.005 * k, a, theta, f)
    (w,), (lr,) = found
    assert w.muscle == lr.muscle == tri and w.t == lr.t and w.jump == lr.jump
    assert 0.0 < w.t - (1.0 + 0.005 * 1000) < 0.1

