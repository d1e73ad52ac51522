"""msk.fit.model: the numpy evaluator -- exact Jacobian (against finite differences on the manifold),
velocity-space mapping, zero columns, hemisphere invariance, coverage, no torch."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from fit_synth import random_model, random_poses

from msk.errors import InputError
from msk.fit.model import OutOfDomainWarning
from msk.model import quaternion as quat


def manifold_fd(model, skeleton, alpha, h=1e-6):
    cols = []
    for k in range(skeleton.nv):
        e = np.zeros(skeleton.nv)
        e[k] = h
        cols.append((model.lengths(skeleton.integrate(alpha, e)) - model.lengths(skeleton.integrate(alpha, -e)))
                    / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("activation,layers", [("tanh", 2), ("silu", 1), ("softplus", 3)])
def test_jacobian_is_the_exact_derivative_in_velocity_space(anthrob, activation, layers):
    rng = np.random.default_rng(0)
    mm = random_model(anthrob, rng, activation=activation, layers=layers)
    for a in random_poses(anthrob, 5, rng):
        L = mm.jacobian(a)
        assert L.shape == (len(anthrob.muscles), anthrob.skeleton.nv)
        assert np.allclose(L, manifold_fd(mm, anthrob.skeleton, a), atol=1e-7, rtol=1e-5)


def test_generic_robot_ball_and_hinge(hopper2):
    rng = np.random.default_rng(1)
    mm = random_model(hopper2, rng)
    for a in random_poses(hopper2, 4, rng):
        assert np.allclose(mm.jacobian(a), manifold_fd(mm, hopper2.skeleton, a), atol=1e-7, rtol=1e-5)


def test_unspanned_columns_are_exactly_zero(anthrob):
    mm = random_model(anthrob, np.random.default_rng(2))
    L = mm.jacobian_batch(random_poses(anthrob, 20, np.random.default_rng(3)))
    elbow = anthrob.skeleton.joint("elbow").idx_v
    for i, mu in enumerate(anthrob.muscles):
        if "elbow" not in mu.joints:
            assert np.all(L[:, i, elbow] == 0.0)
        if "shoulder" not in mu.joints:
            assert np.all(L[:, i, :3] == 0.0)
        assert np.all(np.abs(L[:, i][:, mm.span[i]]) > 0)


def test_quaternion_sign_does_not_matter(anthrob):
    mm = random_model(anthrob, np.random.default_rng(4))
    a = random_poses(anthrob, 1, np.random.default_rng(5))[0]
    b = a.copy()
    b[:4] *= -1.0
    assert np.allclose(mm.lengths(a), mm.lengths(b)) and np.allclose(mm.jacobian(a), mm.jacobian(b))
    c = a.copy()
    c[:4] *= 1.7        # not normalised: normalised before use
    assert np.allclose(mm.jacobian(a), mm.jacobian(c))


def test_batch_equals_single_calls(anthrob):
    mm = random_model(anthrob, np.random.default_rng(6))
    A = random_poses(anthrob, 7, np.random.default_rng(7))
    assert np.allclose(mm.jacobian_batch(A), np.array([mm.jacobian(a) for a in A]))
    assert np.allclose(mm.lengths_batch(A), np.array([mm.lengths(a) for a in A]))
    l, L = mm.lengths_and_jacobian(A[0])
    assert np.allclose(l, mm.lengths(A[0])) and np.allclose(L, mm.jacobian(A[0]))


def test_bad_configuration_shape(anthrob):
    mm = random_model(anthrob, np.random.default_rng(8))
    with pytest.raises(InputError, match="nq = 5"):
        mm.jacobian(np.zeros(4))
    with pytest.raises(InputError):
        mm.lengths_batch(np.zeros((3, 6)))


def test_in_domain_and_warning_once(anthrob):
    rng = np.random.default_rng(9)
    covered = random_poses(anthrob, 4000, rng, shrink=0.5)
    mm = random_model(anthrob, rng, domain_alphas=covered)
    inside = mm.in_domain(random_poses(anthrob, 50, rng, shrink=0.4))
    assert inside.mean() > 0.95
    far = anthrob.skeleton.neutral()
    far[:4] = quat.to_pinocchio(quat.from_axis_angle([1.0, 0, 0], 2.5))
    far[4] = 3.0
    assert mm.in_domain(far) is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mm.jacobian(covered[0])                       # inside: silent
    with pytest.warns(OutOfDomainWarning, match="far outside"):
        mm.jacobian(far)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mm.jacobian(far)                              # warned once only


def test_loading_and_evaluating_does_not_import_torch(anthrob, tmp_path):
    from msk.fit.artifact import save_model

    mm = random_model(anthrob, np.random.default_rng(10))
    save_model(mm, tmp_path / "m")
    code = ("import sys, numpy as np\n"
            "from msk.fit import load_muscle_model\n"
            f"mm = load_muscle_model({str(tmp_path / 'm')!r})\n"
            "a = np.array([0.1, 0.0, 0.0, 0.995, 0.5]); mm.jacobian(a); mm.lengths(a); mm.in_domain(a)\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)
