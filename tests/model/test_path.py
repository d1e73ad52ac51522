"""Contracts of the exact muscle path model (msk.model.wrapping kernels, msk.model.path.MusclePaths).

Invariants, not copies of the code: gradients against finite differences, the wrapped length against a
numerically optimised polyline, L against finite differences along Pinocchio's exponential map, the
virtual-work identity tau = -L^T f (Eq. 4.52) against Pinocchio's RNEA with external forces, Eq. 4.59 for
the straight-line sphere5 muscles with plain numpy rotations.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from numba import njit
from scipy.optimize import minimize

from msk.core.errors import InputError
from msk.model import quaternion as quat
from msk.model.path import INSIDE, STRAIGHT, WRAPPED, MusclePaths, check_paths
from msk.model.robot import Anchor, load_robot
from msk.model.wrapping import (
    CYLINDER,
    NONE,
    SPHERE,
    jacobian_row,
    path_contacts,
    path_eval,
    path_length_grad,
    path_length_status,
    path_polyline,
)

R0 = 0.02  # obstacle radius of the kernel tests [m]






def _random_points(rng, n, scale=0.05):
    """Pairs of end points outside a sphere/cylinder of radius R0 (both tests use |x| > 1.05 R0 in 3-D
    and in the xy projection)."""
    out = []
    while len(out) < n:
        p, q = rng.normal(size=3) * scale, rng.normal(size=3) * scale
        if min(np.linalg.norm(p[:2]), np.linalg.norm(q[:2])) > 1.05 * R0:
            out.append((p, q))
    return out


def _fd_grad(f, x, h=1e-7):
    g = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        g[k] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def _shoulder_pose(robot, rng):
    """A random Anthrob pose in its workspace: tilt <= cone (uniform on the cap), twist and elbow uniform."""
    sh, el = robot.ranges["shoulder"], robot.ranges["elbow"]
    tilt = np.arccos(rng.uniform(np.cos(sh.cone), 1.0))
    az = rng.uniform(0.0, 2 * np.pi)
    swing = quat.from_axis_angle([np.cos(az), np.sin(az), 0.0], tilt)
    twist = quat.from_axis_angle([0.0, 0.0, 1.0], rng.uniform(sh.twist_lower, sh.twist_upper))
    return np.r_[quat.to_pinocchio(quat.product(swing, twist)), rng.uniform(el.lower, el.upper)]


def _random_config(robot, rng):
    a = np.array(pin.neutral(robot.model))
    for j in robot.skeleton.joints:
        if j.is_spherical:
            a[j.idx_q:j.idx_q + 4] = quat.to_pinocchio(quat.normalize(rng.normal(size=4)))
        else:
            a[j.idx_q] = rng.uniform(-1.5, 1.5)
    return a


# ---- kernels -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", [NONE, SPHERE, CYLINDER])
def test_kernel_gradient_matches_finite_differences(kind):
    rng = np.random.default_rng(kind)
    seen = set()
    for p, q in _random_points(rng, 300):
        l, gp, gq = path_length_grad(kind, R0, p, q)
        h = 1e-7
        # skip the few samples within h of the onset of wrapping (l is C1 but not C2 there)
        sts = {path_length_status(kind, R0, p + dp, q + dq)[1]
               for dp in (np.zeros(3), h * np.ones(3), -h * np.ones(3))
               for dq in (np.zeros(3), h * np.ones(3))}
        if len(sts) > 1:
            continue
        seen |= sts
        np.testing.assert_allclose(gp, _fd_grad(lambda x, q=q: path_length_grad(kind, R0, x, q)[0], p),
                                   atol=2e-6)
        np.testing.assert_allclose(gq, _fd_grad(lambda x, p=p: path_length_grad(kind, R0, p, x)[0], q),
                                   atol=2e-6)
        assert abs(np.linalg.norm(gp) - 1) < 1e-12 and abs(np.linalg.norm(gq) - 1) < 1e-12
    assert seen == ({STRAIGHT} if kind == NONE else {STRAIGHT, WRAPPED})


@pytest.mark.parametrize("kind", [SPHERE, CYLINDER])
def test_wrapped_length_is_the_shortest_collision_free_path(kind):
    """Compare with a polyline of free vertices kept outside the obstacle, minimised numerically."""
    rng = np.random.default_rng(10 + kind)
    cases = [(p, q) for p, q in _random_points(rng, 400)
             if path_length_status(kind, R0, p, q)[1] == WRAPPED
             and path_contacts(kind, R0, p, q)[0] == WRAPPED][:2]
    assert len(cases) == 2
    n = 40
    for p, q in cases:
        l = path_length_grad(kind, R0, p, q)[0]
        s = np.linspace(0, 1, n + 2)[1:-1, None]
        x0 = p + s * (q - p)
        rad = np.linalg.norm(x0 if kind == SPHERE else x0[:, :2], axis=1, keepdims=True)
        scale = np.maximum(1.0, 1.01 * R0 / rad)
        x0 = x0 * (scale if kind == SPHERE else np.c_[scale, scale, np.ones_like(scale)])
        mask = np.array([1.0, 1.0, 1.0 if kind == SPHERE else 0.0])

        def energy(x, p=p, q=q):
            # sum of squared segment lengths: its minimiser is the shortest path, equally subdivided
            d = np.diff(np.vstack([p, x.reshape(n, 3), q]), axis=0)
            return (d ** 2).sum(), 2 * (d[:-1] - d[1:]).ravel()

        def outside(x, mask=mask):   # vertices outside the obstacle, and its Jacobian
            return ((x.reshape(n, 3) * mask) ** 2).sum(1) - R0 ** 2

        def outside_jac(x, mask=mask):
            return np.kron(np.eye(n), np.ones((1, 3))) * (2 * x * np.tile(mask, n))

        cons = {"type": "ineq", "fun": outside, "jac": outside_jac}
        res = minimize(energy, x0.ravel(), jac=True, method="SLSQP", constraints=[cons],
                       options={"maxiter": 1000, "ftol": 1e-16})
        assert res.success, res.message
        pts = np.vstack([p, res.x.reshape(n, 3), q])
        found = np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()
        # The vertices stay outside, the short chords may cut the surface slightly: found <= l, by at most
        # the chord-arc deficit of n equal segments.
        assert found <= l * (1 + 1e-9)
        assert found >= l * (1 - 1e-4)


@pytest.mark.parametrize("kind", [SPHERE, CYLINDER])
def test_wrapped_is_never_shorter_than_the_segment_and_symmetric(kind):
    rng = np.random.default_rng(20 + kind)
    n_wrapped = 0
    for p, q in _random_points(rng, 400):
        l, gp, gq = path_length_grad(kind, R0, p, q)
        l2, gq2, gp2 = path_length_grad(kind, R0, q, p)
        st = path_length_status(kind, R0, p, q)[1]
        n_wrapped += st == WRAPPED
        assert l >= np.linalg.norm(p - q) * (1 - 1e-14)
        if st == WRAPPED:
            assert l > np.linalg.norm(p - q)
        assert l2 == pytest.approx(l, rel=1e-12)
        np.testing.assert_allclose(gp2, gp, atol=1e-9)
        np.testing.assert_allclose(gq2, gq, atol=1e-9)
    assert n_wrapped > 20


def test_length_is_invariant_under_the_obstacle_symmetries():
    rng = np.random.default_rng(30)
    for p, q in _random_points(rng, 50):
        rot = quat.rotation_matrix(quat.normalize(rng.normal(size=4)))
        assert path_length_grad(SPHERE, R0, rot @ p, rot @ q)[0] == pytest.approx(
            path_length_grad(SPHERE, R0, p, q)[0], rel=1e-12)
        rz = quat.rotation_matrix(quat.from_axis_angle([0, 0, 1], rng.uniform(-3, 3)))
        dz = np.array([0.0, 0.0, rng.normal()])
        assert path_length_grad(CYLINDER, R0, rz @ p + dz, rz @ q + dz)[0] == pytest.approx(
            path_length_grad(CYLINDER, R0, p, q)[0], rel=1e-12)


@pytest.mark.parametrize("kind", [SPHERE, CYLINDER])
def test_length_and_gradient_are_continuous_through_the_onset_of_wrapping(kind):
    p = np.array([0.06, 0.0, 0.005])
    ys = np.linspace(-0.2, 0.2, 4001)
    qs = np.array([[-0.06, y, 0.0] for y in ys])
    vals = [path_length_grad(kind, R0, p, q) for q in qs]
    sts = np.array([path_length_status(kind, R0, p, q)[1] for q in qs])
    assert np.count_nonzero(np.diff(sts)) == 2          # onset on both sides of the obstacle
    l = np.array([v[0] for v in vals])
    g = np.array([v[2] for v in vals])
    step = np.linalg.norm(qs[1] - qs[0])
    assert np.max(np.abs(np.diff(l))) <= step * (1 + 1e-9)      # |dl/dq| = 1: l is 1-Lipschitz
    # dl/dq is continuous at the onsets (not at the tie y = 0 of the cylinder, where the side flips)
    away = np.abs(ys[1:]) > 1e-3
    assert np.max(np.linalg.norm(np.diff(g, axis=0), axis=1)[away]) < 5 * step / R0


def test_degenerate_cases_follow_the_documented_conventions():
    # an end point inside (or on) the obstacle: the straight line, flagged INSIDE
    p, q = np.array([0.01, 0.0, 0.0]), np.array([-0.05, 0.001, 0.0])
    for kind in (SPHERE, CYLINDER):
        l, st = path_length_status(kind, R0, p, q)
        assert st == INSIDE and l == pytest.approx(np.linalg.norm(p - q))
        assert path_length_status(kind, R0, np.array([R0, 0.0, 0.0]), q)[1] == INSIDE
    # through the centre: either side is as short; length = two tangents + arc pi - 2 beta
    r = 0.05
    p, q = np.array([r, 0.0, 0.0]), np.array([-r, 0.0, 0.0])
    t, beta = np.sqrt(r ** 2 - R0 ** 2), np.arccos(R0 / r)
    for kind in (SPHERE, CYLINDER):
        l, gp, gq = path_length_grad(kind, R0, p, q)
        assert path_length_status(kind, R0, p, q)[1] == WRAPPED
        assert l == pytest.approx(2 * t + R0 * (np.pi - 2 * beta), rel=1e-12)
        assert np.all(np.isfinite(gp)) and np.all(np.isfinite(gq))
    # cylinder tie: counter-clockwise about +z from p to q, so the path passes at y > 0
    assert np.all(path_polyline(CYLINDER, R0, p, q)[1:-1, 1] > 0)
    # a zero-length path has zero gradients
    l, gp, gq = path_length_grad(NONE, 0.0, p, p)
    assert l == 0.0 and not gp.any() and not gq.any()
    with pytest.raises(ValueError):
        path_length_grad(7, R0, p, q)


@pytest.mark.parametrize("kind", [SPHERE, CYLINDER])
def test_polyline_runs_outside_the_obstacle_and_has_the_path_length(kind):
    rng = np.random.default_rng(40 + kind)
    for p, q in _random_points(rng, 100):
        pts = path_polyline(kind, R0, p, q, n_arc=2000)
        np.testing.assert_allclose(pts[0], p)
        np.testing.assert_allclose(pts[-1], q)
        assert np.all(np.linalg.norm(pts if kind == SPHERE else pts[:, :2], axis=1) >= R0 * (1 - 1e-12))
        l = path_length_grad(kind, R0, p, q)[0]
        assert np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() == pytest.approx(l, rel=1e-6)


def test_jacobian_row_straight_line_does_not_depend_on_the_obstacle_frame():
    rng = np.random.default_rng(50)
    p, q = rng.normal(size=3), rng.normal(size=3)
    jp, jq = rng.normal(size=(3, 5)), rng.normal(size=(3, 5))
    l0, row0, _ = jacobian_row(NONE, 0.0, np.eye(3), np.zeros(3), p, q, jp, jq)
    rot = quat.rotation_matrix(quat.normalize(rng.normal(size=4)))
    c, omega, vc = rng.normal(size=3), rng.normal(size=(3, 5)), rng.normal(size=(3, 5))

    def obstacle_point(x):   # Jacobian of a point fixed to a moving "obstacle" body, at x
        return vc - np.cross(x - c, omega.T).T

    l1, row1, _ = jacobian_row(NONE, 0.0, rot, c, p, q, jp - obstacle_point(p), jq - obstacle_point(q))
    assert l1 == pytest.approx(l0)
    np.testing.assert_allclose(row1, row0, atol=1e-12)
    np.testing.assert_allclose(row0, (p - q) @ (jp - jq) / np.linalg.norm(p - q), atol=1e-12)


def test_kernels_are_callable_from_numba_code():
    @njit
    def total(ps, qs):
        gp, gq = np.empty(3), np.empty(3)
        s = 0.0
        for i in range(ps.shape[0]):
            l, _st = path_eval(SPHERE, R0, ps[i], qs[i], gp, gq)
            s += l + path_length_grad(CYLINDER, R0, ps[i], qs[i])[0]
        return s

    rng = np.random.default_rng(60)
    pts = _random_points(rng, 5)
    ps, qs = np.array([a for a, _ in pts]), np.array([b for _, b in pts])
    expect = sum(path_length_grad(SPHERE, R0, a, b)[0] + path_length_grad(CYLINDER, R0, a, b)[0]
                 for a, b in pts)
    assert total(ps, qs) == pytest.approx(expect)


# ---- MusclePaths on the shipped robots ----------------------------------------------------------------
@pytest.mark.parametrize("name", ["anthrob", "sphere5"])
def test_jacobian_matches_finite_differences_along_the_exponential_map(name):
    robot = load_robot(name)
    paths = MusclePaths(robot)
    rng = np.random.default_rng(70)
    h = 1e-6
    checked = 0
    for _ in range(20):
        a = _random_config(robot, rng)
        v = rng.normal(size=robot.model.nv)
        lp = paths.lengths(pin.integrate(robot.model, a, v * h))
        lm = paths.lengths(pin.integrate(robot.model, a, -v * h))
        st = {tuple(paths.status(pin.integrate(robot.model, a, s * v * h))) for s in (-1, 0, 1)}
        if len(st) > 1:
            continue   # within h of a wrapping onset
        l, L = paths.lengths_and_jacobian(a)
        assert L.shape == (len(robot.muscles), robot.model.nv)
        np.testing.assert_allclose(l, paths.lengths(a))
        np.testing.assert_allclose(L @ v, (lp - lm) / (2 * h), atol=1e-7)
        checked += 1
    assert checked >= 15


def test_jacobian_is_L_alpha_times_A(anthrob):
    """Eq. 4.58: L = L_alpha A(alpha), L_alpha = dl/dalpha (Eq. 4.56) by finite differences of alpha."""
    paths = MusclePaths(anthrob)
    rng = np.random.default_rng(80)
    a = _shoulder_pose(anthrob, rng)
    h = 1e-6
    l_alpha = np.column_stack([(paths.lengths(a + h * e) - paths.lengths(a - h * e)) / (2 * h)
                               for e in np.eye(anthrob.model.nq)])
    np.testing.assert_allclose(l_alpha @ anthrob.skeleton.A(a), paths.jacobian(a), atol=1e-7)


def test_virtual_work_muscle_torques_are_minus_L_transpose_f(anthrob):
    """tau = -L^T f (Eq. 4.52) against the torques of the tendon forces applied at the anchors and at the
    contact points on the obstacle (frictionless wrap), by Pinocchio's RNEA with external forces."""
    model = pin.Model(anthrob.model)
    model.gravity = pin.Motion.Zero()
    data = model.createData()
    paths = MusclePaths(anthrob)
    frame = {name: anthrob.skeleton.frame_id(name) for name in anthrob.skeleton.frame_names()}
    rng = np.random.default_rng(90)
    wrapped = 0
    for _ in range(8):
        a = _shoulder_pose(anthrob, rng)
        f = rng.uniform(2.0, 50.0, size=len(anthrob.muscles))
        pin.forwardKinematics(model, data, a)
        fext = [pin.Force.Zero() for _ in range(model.njoints)]

        def push(body, x, force, fext=fext):
            j = model.frames[frame[body]].parentJoint
            oMi = data.oMi[j]
            fl = oMi.rotation.T @ force
            fext[j] += pin.Force(fl, np.cross(oMi.actInv(x), fl))

        status = paths.status(a)
        for i, m in enumerate(anthrob.muscles):
            pts = paths.path_points(a, i)
            p, cp, cq, q = pts[0], pts[1], pts[-2], pts[-1]
            push(m.origin.body, p, f[i] * (cp - p) / np.linalg.norm(cp - p))
            push(m.insertion.body, q, f[i] * (cq - q) / np.linalg.norm(cq - q))
            if status[i] == WRAPPED:
                wrapped += 1
                push(m.wrap[0].body, cp, f[i] * (p - cp) / np.linalg.norm(p - cp))
                push(m.wrap[0].body, cq, f[i] * (q - cq) / np.linalg.norm(q - cq))
        zero = np.zeros(model.nv)
        tau = -pin.rnea(model, data, a, zero, zero, fext)
        np.testing.assert_allclose(tau, -paths.jacobian(a).T @ f, atol=1e-9)
    assert wrapped >= 8


def test_sphere5_straight_muscles_follow_eq_4_59(sphere5):
    """l = || a_x1 - aTb(q) b_x2 || (Eq. 4.59) with a plain rotation matrix; frames a and b share the joint
    centre.  ldot = -(x2 x R^T u) . omega' for the moving-frame angular velocity omega'."""
    paths = MusclePaths(sphere5)
    rng = np.random.default_rng(100)
    x1 = np.array([m.origin.point for m in sphere5.muscles])
    x2 = np.array([m.insertion.point for m in sphere5.muscles])
    for _ in range(10):
        x, y, z, w = quat.normalize(rng.normal(size=4))
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        a = np.array([x, y, z, w])
        d = x1 - x2 @ R.T
        l = np.linalg.norm(d, axis=1)
        np.testing.assert_allclose(paths.lengths(a), l, rtol=1e-12)
        u_local = (d / l[:, None]) @ R
        np.testing.assert_allclose(paths.jacobian(a), -np.cross(x2, u_local), atol=1e-12)
        assert not paths.status(a).any()


def test_anthrob_wraps_in_part_of_the_workspace_and_is_continuous(anthrob):
    """Sweeps through wrapping onsets: lengths change by small steps only, bounded by |L v| times the step."""
    paths = MusclePaths(anthrob)
    a0 = _shoulder_pose(anthrob, np.random.default_rng(110))
    sweeps = {
        "elbow": (np.array([0.0, 0.0, 0.0, 1.0, 0.9]), anthrob.skeleton.joint("elbow").idx_v),
        "shoulder x": (a0, 0),
        "shoulder y": (a0, 1),
    }
    transitions = 0
    for base, k in sweeps.values():
        v = np.zeros(anthrob.model.nv)
        v[k] = 1.0
        steps = np.linspace(-1.0, 1.0, 401)
        configs = [pin.integrate(anthrob.model, base, s * v) for s in steps]
        l = np.array([paths.lengths(c) for c in configs])
        st = np.array([paths.status(c) for c in configs])
        bound = np.array([np.abs(paths.jacobian(c) @ v) for c in configs])
        transitions += np.count_nonzero(np.diff(st, axis=0))
        dstep = steps[1] - steps[0]
        assert np.all(np.abs(np.diff(l, axis=0)) <= dstep * np.maximum(bound[1:], bound[:-1]) * 1.05 + 1e-12)
    assert transitions >= 3


def test_anchor_points_and_lengths_agree_with_the_segment(anthrob):
    paths = MusclePaths(anthrob)
    rng = np.random.default_rng(120)
    for _ in range(20):
        a = _shoulder_pose(anthrob, rng)
        anchors = paths.anchor_points(a)
        seg = np.linalg.norm(anchors[:, 0] - anchors[:, 1], axis=1)
        l, st = paths.lengths(a), paths.status(a)
        assert np.all(l >= seg * (1 - 1e-14))
        np.testing.assert_allclose(l[st == STRAIGHT], seg[st == STRAIGHT], rtol=1e-12)
        for i in range(len(anthrob.muscles)):
            pts = paths.path_points(a, i, n_arc=400)
            np.testing.assert_allclose(pts[[0, -1]], anchors[i], atol=1e-12)
            assert np.linalg.norm(np.diff(pts, axis=0), axis=1).sum() == pytest.approx(l[i], rel=1e-5)


def test_check_paths_passes_the_shipped_robots_and_reports_an_anchor_inside(anthrob, sphere5):
    assert check_paths(anthrob) == []
    assert check_paths(sphere5) == []
    muscles = list(anthrob.muscles)
    i = anthrob.muscle_index("lateral_deltoid")
    muscles[i] = dataclasses.replace(muscles[i], insertion=Anchor("upperArm", (0.0, -0.01, -0.01)),
                                     joints=("elbow",))
    broken = dataclasses.replace(anthrob, muscles=tuple(muscles))
    problems = check_paths(broken)
    assert len(problems) == 2
    assert "lateral_deltoid" in problems[0] and "inside its sphere obstacle" in problems[0]
    assert "depends on joints [shoulder]" in problems[1]
    assert MusclePaths(broken).status(broken.skeleton.neutral())[i] == INSIDE


def test_bad_configuration_is_an_input_error(anthrob):
    paths = MusclePaths(anthrob)
    with pytest.raises(InputError, match="nq = 5"):
        paths.lengths(np.zeros(3))
    with pytest.raises(InputError, match="finite"):
        paths.jacobian(np.full(5, np.nan))


def test_compiled_paths_equal_the_pinocchio_reference(anthrob, sphere5):
    """MusclePaths' compiled evaluation (msk.model.muscle_geometry) gives the lengths, Jacobian and status of
    its Pinocchio reference (frame placements and Jacobians, muscle by muscle) on robots with straight
    muscles, sphere and cylinder obstacles on moving bodies, ball joints and hinges."""
    repo = Path(__file__).resolve().parents[2]
    robots = [anthrob, sphere5, load_robot(repo / "benchmarks" / "robots" / "leg9"),
              load_robot(repo / "docs" / "examples" / "arm2" / "robot.toml")]
    rng = np.random.default_rng(71)
    for robot in robots:
        paths = MusclePaths(robot)
        wrapped = 0
        for _ in range(40):
            a = _random_config(robot, rng)
            l, L = paths.lengths_and_jacobian(a)
            l_ref, L_ref, st_ref = paths.reference_lengths_and_jacobian(a)
            np.testing.assert_allclose(l, l_ref, rtol=0, atol=1e-13)
            np.testing.assert_allclose(L, L_ref, rtol=0, atol=1e-13)
            np.testing.assert_array_equal(paths.status(a), st_ref)
            wrapped += int(np.sum(st_ref == WRAPPED))
        assert wrapped > 0 or robot is sphere5   # the wraps are exercised (sphere5's muscles are straight)


def test_a_zero_quaternion_is_an_input_error(anthrob):
    with pytest.raises(InputError, match="zero quaternion"):
        MusclePaths(anthrob).lengths_and_jacobian(np.zeros(5))


def test_point_jacobian_equals_the_cross_product_form(anthrob):
    """The written-out r x omega of MusclePaths._point_jacobian gives np.cross's bits."""
    mp = MusclePaths(anthrob)
    rng = np.random.default_rng(60)
    a = anthrob.skeleton.normalize(pin.randomConfiguration(anthrob.skeleton.model,
                                                           -np.ones(anthrob.skeleton.nq),
                                                           np.ones(anthrob.skeleton.nq)))
    mp._kinematics(a, True)
    for frame in mp._frames:
        x = rng.normal(0, 0.2, 3)
        j = np.asarray(pin.getFrameJacobian(mp.model, mp._data, frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
        r = x - np.asarray(mp._data.oMf[frame].translation)
        np.testing.assert_array_equal(mp._point_jacobian(frame, x, {}), j[:3] - np.cross(r, j[3:].T).T)
