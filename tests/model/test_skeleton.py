"""Skeleton dynamics and configuration-space invariants (msk.model.skeleton, Eq. 4.12-4.17, 5.19-5.23).

Run on both shipped robots (rlmdl and MJCF skeletons) and on the test robot hopper2 (MJCF, ball + hinge).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_alpha

from msk.model import quaternion as quat

N = 20
ROBOTS = ["anthrob", "sphere5", "hopper2"]


@pytest.fixture(params=ROBOTS)
def sk(request):  # type: ignore[no-untyped-def]
    return request.getfixturevalue(request.param).skeleton


def _states(sk, seed: int, n: int = N):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield random_alpha(sk, rng), rng.normal(scale=2.0, size=sk.nv), rng.normal(scale=3.0, size=sk.nv)


def test_rnea_is_canonical_form(sk):
    """Eq. 4.12/4.14: RNEA(alpha, v, a) = H a + C(alpha, v) v + tau_G, and C v = C(alpha, v) @ v."""
    for alpha, v, a in _states(sk, 0):
        h = sk.mass_matrix(alpha)
        cv = sk.coriolis(alpha, v)
        g = sk.gravity(alpha)
        tau = sk.inverse_dynamics(alpha, v, a)
        np.testing.assert_allclose(tau, h @ a + cv + g, rtol=1e-10, atol=1e-12 * np.abs(tau).max())
        np.testing.assert_allclose(sk.coriolis_matrix(alpha, v) @ v, cv, rtol=1e-9, atol=1e-12)
        zero = np.zeros(sk.nv)
        np.testing.assert_allclose(sk.inverse_dynamics(alpha, zero, zero), g, atol=1e-12)


def test_mass_matrix_symmetric_positive_definite(sk):
    for alpha, _, _ in _states(sk, 1):
        h = sk.mass_matrix(alpha)
        np.testing.assert_array_equal(h, h.T)
        assert np.linalg.eigvalsh(h).min() > 0.0


def test_returned_arrays_are_copies(sk):
    """Results must not alias Pinocchio's Data buffers (a second call would overwrite the first)."""
    alpha0, v0, a0 = next(_states(sk, 2, 1))
    alpha1, v1, a1 = next(_states(sk, 3, 1))
    for f, args0, args1 in ((sk.mass_matrix, (alpha0,), (alpha1,)), (sk.gravity, (alpha0,), (alpha1,)),
                            (sk.coriolis, (alpha0, v0), (alpha1, v1)),
                            (sk.coriolis_matrix, (alpha0, v0), (alpha1, v1)),
                            (sk.inverse_dynamics, (alpha0, v0, a0), (alpha1, v1, a1)),
                            (sk.forward_dynamics, (alpha0, v0, a0), (alpha1, v1, a1))):
        first = f(*args0)
        kept = first.copy()
        f(*args1)
        np.testing.assert_array_equal(first, kept, err_msg=f.__name__)


def test_forward_dynamics_inverts_inverse_dynamics(sk):
    for alpha, v, a in _states(sk, 4):
        tau = sk.inverse_dynamics(alpha, v, a)
        np.testing.assert_allclose(sk.forward_dynamics(alpha, v, tau), a, rtol=1e-8, atol=1e-9)
        # and it is H^-1 (tau - C v - tau_G)
        h = sk.mass_matrix(alpha)
        np.testing.assert_allclose(sk.forward_dynamics(alpha, v, tau),
                                   np.linalg.solve(h, tau - sk.coriolis(alpha, v) - sk.gravity(alpha)),
                                   rtol=1e-8, atol=1e-9)


def test_dH_dt_minus_2C_is_skew_symmetric(sk):
    """Eq. 4.13: z^T (dH/dt - 2C) z = 0, dH/dt by central differences along alpha(t) = alpha (+) v t."""
    rng = np.random.default_rng(5)
    h = 1e-6
    for alpha, v, _ in _states(sk, 6):
        plus, minus = sk.integrate(alpha, v, h), sk.integrate(alpha, v, -h)
        hdot = (sk.mass_matrix(plus) - sk.mass_matrix(minus)) / (2 * h)
        c = sk.coriolis_matrix(alpha, v)
        n = hdot - 2 * c
        scale = np.abs(hdot).max() + np.abs(c).max()
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-6 * scale)
        for z in rng.normal(size=(5, sk.nv)):
            assert abs(z @ n @ z) <= 1e-6 * scale * (z @ z)


def test_A_is_consistent_with_integrate(sk):
    """Eq. 4.16: d(alpha)/dt = A(alpha) v, with alpha(t) = integrate(alpha, v t); error O(h^2)."""
    for alpha, v, _ in _states(sk, 7):
        a_mat = sk.A(alpha)
        assert a_mat.shape == (sk.nq, sk.nv)
        errors = []
        for h in (1e-3, 5e-4):
            step = sk.integrate(alpha, v, h) - alpha
            errors.append(np.abs(step - a_mat @ v * h).max())
        assert errors[0] < 10 * (1e-3 * np.abs(v).max()) ** 2
        assert errors[1] < 0.3 * errors[0] + 1e-15  # second order: halving h quarters the error
        h = 1e-6
        central = (sk.integrate(alpha, v, h) - sk.integrate(alpha, v, -h)) / (2 * h)
        np.testing.assert_allclose(central, a_mat @ v, atol=1e-8)


def test_A_has_orthogonal_columns(sk):
    """Eq. 4.17 inverts A(alpha) by its transpose because U(Q) U(Q)^T = I.  With A = 1/2 U^T (Eq. 4.15)
    the columns of a spherical block have norm 1/2, so the left inverse is 4 A^T there (v = 2 U(Q) dQ/dt,
    Eq. A.42): the thesis' "A^-1 = A^T" holds up to that factor."""
    for alpha, v, _ in _states(sk, 8):
        a_mat = sk.A(alpha)
        scale = np.ones(sk.nv)
        for j in sk.joints:
            if j.is_spherical:
                scale[j.idx_v:j.idx_v + 3] = 0.25
        np.testing.assert_allclose(a_mat.T @ a_mat, np.diag(scale), atol=1e-14)
        np.testing.assert_allclose((a_mat.T @ (a_mat @ v)) / scale, v, atol=1e-13)


def test_integrate_and_difference(sk):
    for alpha, v, _ in _states(sk, 9):
        b = sk.integrate(alpha, v, 0.1)
        for j in sk.joints:
            if j.is_spherical:
                assert np.linalg.norm(b[j.idx_q:j.idx_q + 4]) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(sk.difference(alpha, b), 0.1 * v, atol=1e-10)


def test_normalize_puts_quaternions_on_the_unit_hemisphere(sk):
    rng = np.random.default_rng(10)
    for alpha, _, _ in _states(sk, 11):
        raw = alpha.copy()
        for j in sk.joints:
            if j.is_spherical:
                q = raw[j.idx_q:j.idx_q + 4]
                q *= -np.sign(q[3]) * rng.uniform(0.5, 2.0)  # the same rotation, w < 0, not unit
        n = sk.normalize(raw)
        for j in sk.joints:
            q = n[j.idx_q:j.idx_q + j.nq]
            if j.is_spherical:
                assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
                assert q[3] >= 0.0
            else:
                assert q == pytest.approx(raw[j.idx_q:j.idx_q + j.nq])
        np.testing.assert_allclose(sk.difference(alpha, n), 0.0, atol=1e-12)  # the same configuration
        np.testing.assert_allclose(sk.normalize(n), n)                           # idempotent
        assert raw is not n


def test_error_is_zero_at_the_reference(sk):
    for alpha, _, _ in _states(sk, 12):
        np.testing.assert_allclose(sk.error(alpha, alpha), 0.0, atol=1e-15)
        np.testing.assert_allclose(sk.error_fixed(alpha, alpha), 0.0, atol=1e-15)
        flipped = alpha.copy()
        for j in sk.joints:
            if j.is_spherical:
                flipped[j.idx_q:j.idx_q + 4] *= -1.0  # the same rotation
        np.testing.assert_allclose(sk.error(alpha, flipped), 0.0, atol=1e-15)
        np.testing.assert_allclose(sk.error(flipped, alpha), 0.0, atol=1e-15)


def test_error_is_half_the_moving_frame_difference_for_small_rotations(sk):
    """Eq. 5.23: dq = q_ref - q for revolute joints, ~ difference/2 for spherical ones (moving frame)."""
    rng = np.random.default_rng(13)
    for alpha, _, _ in _states(sk, 14):
        d = rng.normal(size=sk.nv) * 1e-4
        ref = sk.integrate(alpha, d)
        expected = d.copy()
        for j in sk.joints:
            if j.is_spherical:
                expected[j.idx_v:j.idx_v + 3] /= 2.0
        np.testing.assert_allclose(sk.error(alpha, ref), expected, atol=1e-11)
        e = sk.error(alpha, ref)
        assert e @ d > 0  # the error points towards the reference


def test_error_fixed_has_the_norm_of_error(sk):
    """The literal Eq. 5.19 (fixed frame) and the moving form differ by R(Q): equal norms per joint."""
    for alpha, _, _ in _states(sk, 15):
        ref = random_alpha(sk, np.random.default_rng(int(1e6 * abs(alpha[0]))))
        e, ef = sk.error(alpha, ref), sk.error_fixed(alpha, ref)
        for j in sk.joints:
            s = slice(j.idx_v, j.idx_v + j.nv)
            assert np.linalg.norm(e[s]) == pytest.approx(np.linalg.norm(ef[s]), rel=1e-12)
            if j.is_spherical:
                q = quat.hemisphere(quat.to_thesis(alpha[j.idx_q:j.idx_q + 4]))
                np.testing.assert_allclose(ef[s], quat.rotation_matrix(q) @ e[s], atol=1e-14)
                angle = sk.angle_errors(alpha, ref)[j.name]
                assert np.linalg.norm(e[s]) == pytest.approx(np.sin(angle / 2), rel=1e-9)
            else:
                np.testing.assert_array_equal(e[s], ef[s])


def test_sphere5_gravity_is_that_of_an_inverted_pendulum(sphere5):
    """The link (1 kg, COM 0.1 m up) tilted by theta about x: tau_G = dU/dtheta = -m g l sin(theta)."""
    sk = sphere5.skeleton
    np.testing.assert_allclose(sk.gravity(sk.neutral()), 0.0, atol=1e-14)  # upright equilibrium
    for theta in (0.1, 0.5, 1.0):
        alpha = quat.to_pinocchio(quat.from_axis_angle([1.0, 0.0, 0.0], theta))
        np.testing.assert_allclose(sk.gravity(alpha), [-1.0 * 9.81 * 0.1 * np.sin(theta), 0.0, 0.0],
                                   atol=1e-12)
    # and the link's tip stands at 0.2 m
    np.testing.assert_allclose(sk.point_in_base(sk.neutral(), "link", [0.0, 0.0, 0.2]), [0.0, 0.0, 0.2])
    # Table B.3 inertias about the COM, shifted to the joint centre (parallel axes: + m (l/2)^2)
    np.testing.assert_allclose(np.diag(sk.mass_matrix(sk.neutral())),
                               [3.37e-3 + 0.01, 3.37e-3 + 0.01, 6.67e-5])


def test_joint_bookkeeping(anthrob, sphere5, hopper2):
    a = anthrob.skeleton
    assert [(j.name, j.kind, j.idx_q, j.nq, j.idx_v, j.nv) for j in a.joints] == [
        ("shoulder", "spherical", 0, 4, 0, 3), ("elbow", "revolute", 4, 1, 3, 1)]
    assert [j.kind for j in sphere5.skeleton.joints] == ["spherical"]
    knee = hopper2.skeleton.joint("knee")
    assert (knee.kind, knee.axis, knee.lower, knee.upper) == ("revolute", (0.0, 1.0, 0.0), -2.0, 0.05)
    with pytest.raises(KeyError, match="shoulder"):
        a.joint("wrist")
    assert a.has_frame("base") and a.frame_id("base") == 0
    assert not a.has_frame("nope")
    np.testing.assert_array_equal(a.neutral(), [0.0, 0.0, 0.0, 1.0, 0.0])


def test_error_and_mass_matrix_equal_their_reference_formulas(anthrob):
    """The per-step forms of Skeleton.error / error_fixed / mass_matrix give the same bits as the formulas
    they replaced (quaternion.error_moving / error_fixed per joint; triu(H) + triu(H, 1)^T)."""
    import pinocchio as pin

    sk = anthrob.skeleton
    rng = np.random.default_rng(50)
    for _ in range(20):
        a, r = random_alpha(sk, rng), random_alpha(sk, rng)
        r[:4] *= rng.choice([-1.0, 1.0])
        for got, qerr in ((sk.error(a, r), quat.error_moving), (sk.error_fixed(a, r), quat.error_fixed)):
            s, sr = (1.0 if a[3] >= 0 else -1.0), (1.0 if r[3] >= 0 else -1.0)
            ref = qerr((s * a[3], s * a[0], s * a[1], s * a[2]), (sr * r[3], sr * r[0], sr * r[1], sr * r[2]))
            np.testing.assert_array_equal(got[:3], ref)
            assert got[3] == r[4] - a[4]
        h = pin.crba(sk.model, sk.data, a)
        np.testing.assert_array_equal(sk.mass_matrix(a), np.triu(h) + np.triu(h, 1).T)


@pytest.mark.parametrize("option, g", [(' <option gravity="0 0 9.81"/>', [0, 0, 9.81]),
                                       (' <option gravity="1.5 0 -3"/>', [1.5, 0, -3]), ("", [0, 0, -9.81])])
def test_mjcf_gravity_is_the_files(tmp_path, option, g):
    """An MJCF file's <option gravity> reaches the dynamics (Pinocchio's parser alone drops it); without one,
    MuJoCo's default: tau_G of a point mass at 1 m on a hinge about y is m * (g x r)_y."""
    from msk.model.skeleton import Skeleton, load_skeleton_model

    xml = tmp_path / "pend.xml"
    xml.write_text(f"""<mujoco model="pend">{option}
  <worldbody><body name="arm"><joint name="hinge" type="hinge" axis="0 1 0"/>
    <inertial pos="1 0 0" mass="2" diaginertia="0.01 0.01 0.01"/></body></worldbody></mujoco>""")
    sk = Skeleton(load_skeleton_model(xml), xml)
    assert np.allclose(sk.model.gravity.linear, g)
    # the torque gravity applies about +y at the neutral pose: (r x m g)_y with r = (1, 0, 0); tau_G opposes it
    r = np.array([1.0, 0, 0])
    applied = np.cross(r, 2.0 * np.asarray(g, dtype=float))[1]
    assert np.isclose(sk.gravity(sk.neutral())[0], -applied, atol=1e-9)


def test_compiled_forms_equal_pinocchio_and_the_python_forms(sk):
    """The host loop's compiled forms (normalize_into, integrate_into, difference_into, error_into on the joint
    table) equal Skeleton.normalize / integrate (Pinocchio) / difference (Pinocchio) / error / error_fixed to
    rounding, for large steps, steps in exp3's Taylor branch (|v dt|^2 < eps^(1/4)) and near-zero ones."""
    from msk.model.skeleton import difference_into, error_into, integrate_into, normalize_into

    jt = sk.joint_table
    assert jt.shape == (len(sk.joints), 3)
    rng = np.random.default_rng(51)
    for i in range(60):
        a, b = random_alpha(sk, rng), random_alpha(sk, rng)
        v = rng.normal(size=sk.nv) * 10.0 ** [-14, -6, -2.5, 0.3][i % 4]
        if i % 3 == 0:
            b = sk.integrate(a, v)                               # a small difference (log3's Taylor branch)
        out = np.empty(sk.nq)
        integrate_into(jt, a, v, 0.005, out)
        np.testing.assert_allclose(out, sk.integrate(a, v, 0.005), rtol=0, atol=1e-15)
        d = np.empty(sk.nv)
        difference_into(jt, a, b, d)
        np.testing.assert_allclose(d, sk.difference(a, b), rtol=0, atol=5e-15)
        for cross, ref in ((1.0, sk.error(a, b)), (-1.0, sk.error_fixed(a, b))):
            error_into(jt, a, b, cross, d)
            np.testing.assert_array_equal(d, ref)                # the same operations: the same bits
        x = a * rng.uniform(0.5, 2.0)
        x[:4] *= rng.choice([-1.0, 1.0])
        y = x.copy()
        normalize_into(jt, y)
        np.testing.assert_array_equal(y, sk.normalize(x))        # the same operations: the same bits
