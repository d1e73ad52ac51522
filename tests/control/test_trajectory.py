"""Contracts of the via-pose reference (Eq. 5.37-5.39): the second-order response, quaternion invariants,
consistency of v_ref with alpha_ref, switching and repetitions, and the file format's validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from msk.control.trajectory import available_trajectories, default_trajectory, load_trajectory
from msk.core.errors import DataFileError, InputError
from msk.io.control_toml import load_control_params
from msk.model import quaternion as quat

DT = 5e-3






def write(tmp_path: Path, text: str, name: str = "traj.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def step_response(t: np.ndarray, x0: float, xt: float, P: float, D: float) -> tuple[np.ndarray, np.ndarray]:
    """x'' + D x' + P x = P xt, x(0) = x0, x'(0) = 0 (underdamped): position and velocity."""
    zw = D / 2.0
    wd = np.sqrt(P - zw ** 2)
    e0 = x0 - xt
    env = np.exp(-zw * t)
    x = xt + e0 * env * (np.cos(wd * t) + zw / wd * np.sin(wd * t))
    v = -e0 * env * (P / wd) * np.sin(wd * t)
    return x, v


def test_shipped_defaults_load(anthrob, sphere5):
    for robot in (anthrob, sphere5):
        traj = default_trajectory(robot)
        params = load_control_params(robot)
        np.testing.assert_array_equal(traj.P, params.trajectory.P)
        np.testing.assert_array_equal(traj.D, params.trajectory.D)
        assert traj.repetitions == 2 and "default" in available_trajectories(robot)
        assert traj.n_ticks(DT) == round(traj.total_duration / DT)
    s = default_trajectory(sphere5)
    q = quat.to_thesis(s.poses[0].alpha[0:4])
    assert quat.geodesic_angle(quat.from_axis_angle([1, 0, 0], 0.0), q) == pytest.approx(np.pi / 4)
    assert load_trajectory("shoulder", anthrob).name == "anthrob-shoulder"


def test_revolute_step_follows_the_second_order_response(tmp_path, anthrob):
    P, D, x0, xt = 2.0, 2.5, 0.2, 1.2
    f = write(tmp_path, f"""
duration = 8.0
P = {P}
D = {D}
[start]
elbow = {x0}
[[poses]]
t = 0.0
elbow = {xt}
""")
    errs = []
    for dt in (DT, DT / 2):
        s = load_trajectory(f, anthrob).sample(dt)
        x, v = step_response(s.t, x0, xt, P, D)
        elbow = anthrob.skeleton.joint("elbow")
        err = np.max(np.abs(s.alpha[:, elbow.idx_q] - x))
        errs.append(err)
        assert err < 0.01 * (xt - x0)
        assert np.max(np.abs(s.v[:, elbow.idx_v] - v)) < 0.01 * (xt - x0) * np.sqrt(P)
        # the shoulder, given no target, stays at rest
        assert np.all(s.v[:, 0:3] == 0.0)
    assert errs[1] < 0.6 * errs[0]  # first-order convergence of the Euler steps towards the ODE
    assert abs(s.alpha[-1, elbow.idx_q] - xt) < 1e-3


def floats(x) -> list[float]:
    return [float(v) for v in x]


def spherical_step(tmp_path: Path, axis, angle: float, duration: float = 30.0) -> Path:
    return write(tmp_path, f"""
duration = {duration}
[start]
ball = {{ axis = [0.0, 0.0, 1.0], angle = 0.0 }}
[[poses]]
t = 0.0
ball = {{ axis = {floats(axis)}, angle = {angle} }}
""", "sph.toml")


def test_quaternion_reference_unit_hemisphere_and_converges(tmp_path, sphere5):
    axis = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])
    s = load_trajectory(spherical_step(tmp_path, axis, np.pi / 4), sphere5).sample(DT)
    q = s.alpha[:, 0:4]  # Pinocchio order (x, y, z, w)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.all(q[:, 3] >= 0.0)
    target = quat.from_axis_angle(axis, np.pi / 4)
    angles = np.array([quat.geodesic_angle(quat.to_thesis(qq), target) for qq in q])
    assert angles[0] == pytest.approx(np.pi / 4)
    assert angles[-1] < 1e-5
    assert np.all(np.diff(angles) <= 1e-12)  # the gains are (over)damped here: no overshoot
    # a single-axis step stays a rotation about that axis: eps and v parallel to the axis
    assert np.max(np.linalg.norm(np.cross(q[:, 0:3], axis), axis=1)) < 1e-12
    assert np.max(np.linalg.norm(np.cross(s.v, axis), axis=1)) < 1e-12
    # small-angle dynamics: phi'' + D phi' + (P/2) phi = (P/2) phi_target (|dq| = sin(phi/2))
    gains = load_control_params(sphere5).trajectory
    P, D = float(gains.P[0]), float(gains.D[0])
    lam = (-D + np.sqrt(D * D - 2 * P)) / 2  # slow pole of s^2 + D s + P/2
    i, j = int(10 / DT), int(15 / DT)
    assert np.log(angles[j] / angles[i]) / (5.0) == pytest.approx(lam, rel=0.02)


def test_quaternion_target_beyond_pi_turns_the_short_way(tmp_path, sphere5):
    import shutil

    from msk.model.robot import load_robot

    # a 2.68 rad tilt lies outside sphere5's 1 rad cone (refused): a copy with the widest cone, pi
    d = tmp_path / "wide"
    shutil.copytree(sphere5.directory, d)
    toml = (d / "robot.toml").read_text()
    (d / "robot.toml").write_text(toml.replace("[joints.ball]\ncone = 1.0", "[joints.ball]\ncone = 3.14159"))
    wide = load_robot(d / "robot.toml")
    assert wide.ranges["ball"].cone == 3.14159
    axis = np.array([0.0, 1.0, 0.0])
    s = load_trajectory(spherical_step(tmp_path, axis, 3.6), wide).sample(DT)  # = -2.68 rad about y
    q = s.alpha[:, 0:4]
    assert np.all(q[:, 3] >= 0.0)
    rot = 2 * np.arctan2(q[:, 1], q[:, 3])  # signed angle about y
    assert np.all(rot <= 1e-12) and rot[-1] == pytest.approx(3.6 - 2 * np.pi, abs=1e-3)


def test_quaternion_and_axis_angle_forms_agree(tmp_path, sphere5):
    axis, angle = np.array([0.0, 0.6, 0.8]), 0.5
    qt = quat.from_axis_angle(axis, angle)
    a = load_trajectory(spherical_step(tmp_path, axis, angle, 5.0), sphere5)
    f = write(tmp_path, f"duration = 5.0\n[[poses]]\nt = 0.0\nball = {{ quaternion = {floats(qt)} }}\n")
    b = load_trajectory(f, sphere5)
    np.testing.assert_allclose(a.poses[0].alpha, b.poses[0].alpha, atol=1e-12)


def test_v_ref_is_the_manifold_difference_of_alpha_ref(anthrob):
    s = default_trajectory(anthrob).sample(DT, n=1200)
    skel = anthrob.skeleton
    for k in range(1, len(s), 7):
        fd = skel.difference(s.alpha[k - 1], s.alpha[k]) / DT
        np.testing.assert_allclose(fd, s.v[k], atol=1e-9)
    np.testing.assert_allclose(np.diff(s.v, axis=0) / DT, s.a[:-1], atol=1e-8)
    # central differences agree to O(dt) as well
    k = 400
    central = skel.difference(s.alpha[k - 1], s.alpha[k + 1]) / (2 * DT)
    assert np.linalg.norm(central - s.v[k]) < DT * np.abs(s.a).max()


def test_targets_switch_at_pose_times_and_repeat(anthrob):
    traj = default_trajectory(anthrob)
    gen = traj.generator(DT)
    n_rep = traj.ticks_per_repetition(DT)
    for pose in traj.poses:
        k = round(pose.t / DT)
        np.testing.assert_array_equal(gen.target(k), pose.alpha)
        np.testing.assert_array_equal(gen.target(n_rep + k), pose.alpha)
        if k > 0:
            assert not np.array_equal(gen.target(k - 1), pose.alpha)
    s = traj.sample(DT)
    assert s.rep[0] == 0 and s.rep[n_rep - 1] == 0 and s.rep[n_rep] == 1 and s.rep[-1] == traj.repetitions - 1
    # no jump at the repetition boundary: the filter continues
    step = np.linalg.norm(anthrob.skeleton.difference(s.alpha[n_rep - 1], s.alpha[n_rep]))
    assert step <= DT * np.abs(s.v).max() * 1.01
    # random access equals the sampled rows, also going back in time
    for k in (0, 1500, 10, n_rep + 3, n_rep + 3):
        r = gen.at(k)
        np.testing.assert_array_equal(r.alpha, s.alpha[k])
        np.testing.assert_array_equal(r.v, s.v[k])
        np.testing.assert_array_equal(r.a, s.a[k])
        assert r.rep == s.rep[k] and r.t == pytest.approx(k * DT)
    # after the run the last target is held
    assert gen.at(traj.n_ticks(DT) + 10).rep == traj.repetitions - 1


def test_file_gains_override_control_toml(tmp_path, sphere5):
    f = write(tmp_path, "duration = 1.0\nP = [1.0, 2.0, 3.0]\n[[poses]]\nt = 0.0\n"
                        "ball = { axis = [1.0, 0.0, 0.0], angle = 0.1 }\n")
    traj = load_trajectory(f, sphere5)
    np.testing.assert_array_equal(traj.P, [1, 2, 3])
    np.testing.assert_array_equal(traj.D, load_control_params(sphere5).trajectory.D)  # D from control.toml
    params = load_control_params(sphere5).with_overrides(**{"trajectory.D": 7.0})
    np.testing.assert_array_equal(load_trajectory(f, sphere5, params).D, 7.0)


BALL = "duration = 1.0\n[[poses]]\nt = 0.0\nball = "


@pytest.mark.parametrize(("body", "field"), [
    ("[[poses]]\nt = 0.0\nball = { axis = [1.0, 0.0, 0.0], angle = 0.1 }\n", "duration"),
    ("duration = 1.0\n", "poses"),
    ("duration = -1.0\n[[poses]]\nt = 0.0\n", "duration"),
    ("duration = 1.0\nrepetitions = 0\n[[poses]]\nt = 0.0\n", "repetitions"),
    ("duration = 1.0\nspeed = 2\n[[poses]]\nt = 0.0\n", "speed"),
    ("duration = 1.0\n[[poses]]\nt = 0.5\n[[poses]]\nt = 0.2\n", "poses[1].t"),
    ("duration = 1.0\n[[poses]]\nt = 1.0\n", "poses[0].t"),
    ("duration = 1.0\n[[poses]]\nball = { axis = [1.0, 0.0, 0.0], angle = 0.1 }\n", "poses[0].t"),
    ("duration = 1.0\n[[poses]]\nt = 0.0\nknee = 0.3\n", "poses[0].knee"),
    ("duration = 1.0\n[[poses]]\nt = 0.0\nball = 0.3\n", "poses[0].ball"),
    (BALL + "{ axis = [0.0, 0.0, 0.0], angle = 0.1 }\n", "poses[0].ball.axis"),
    (BALL + "{ axis = [1.0, 0.0], angle = 0.1 }\n", "poses[0].ball.axis"),
    (BALL + "{ axis = [1.0, 0.0, 0.0] }\n", "poses[0].ball"),
    (BALL + "{ quaternion = [1.0, 1.0, 0.0, 0.0] }\n", "poses[0].ball.quaternion"),
    ("duration = 1.0\n[start]\nball = { axis = [1.0, 0.0, 0.0], angle = 'x' }\n[[poses]]\nt = 0.0\n",
     "start.ball.angle"),
    ("duration = 1.0\nP = [1.0, 2.0]\n[[poses]]\nt = 0.0\n", "P"),
])
def test_malformed_files_name_file_and_field(tmp_path, sphere5, body, field):
    f = write(tmp_path, body)
    with pytest.raises(DataFileError) as e:
        load_trajectory(f, sphere5)
    assert str(f) in str(e.value) and f"{field}:" in str(e.value)


def test_revolute_target_outside_the_joint_range(tmp_path, anthrob):
    f = write(tmp_path, "duration = 1.0\n[[poses]]\nt = 0.0\nelbow = 3.0\n")
    with pytest.raises(DataFileError, match="poses\\[0\\].elbow"):
        load_trajectory(f, anthrob)


def test_unknown_names_and_missing_files(sphere5, tmp_path):
    with pytest.raises(InputError, match="default"):
        load_trajectory("no-such-trajectory", sphere5)
    with pytest.raises(InputError, match="not found"):
        load_trajectory(tmp_path / "missing.toml", sphere5)
    with pytest.raises(DataFileError, match="not valid TOML"):
        load_trajectory(write(tmp_path, "duration = \n"), sphere5)


def test_revolute_filter_ticks_by_hand(tmp_path, anthrob):
    """Eq. 5.37-5.39 for three ticks, by hand: a = P (x_t - x) - D v, v += dt a, x += dt v."""
    P, D, x0, xt, dt = 3.0, 2.0, 0.2, 1.2, 0.01
    f = write(tmp_path, f"duration = 1.0\nP = {P}\nD = {D}\n[start]\nelbow = {x0}\n[[poses]]\nt = 0.0\nelbow = {xt}\n")
    gen = load_trajectory(f, anthrob).generator(dt)
    e = anthrob.skeleton.joint("elbow")
    x, v = x0, 0.0
    for k in range(3):
        a = P * (xt - x) - D * v
        ref = gen.step()
        assert ref.k == k and ref.t == pytest.approx(k * dt)
        assert ref.alpha[e.idx_q] == pytest.approx(x, rel=1e-12)
        assert ref.v[e.idx_v] == pytest.approx(v, rel=1e-12, abs=1e-15)
        assert ref.a[e.idx_v] == pytest.approx(a, rel=1e-12)
        v = v + dt * a
        x = x + dt * v
    # tick 0: a = 3 * 1.0 = 3; tick 1: v = 0.03, x = 0.2003, a = 3 * 0.9997 - 2 * 0.03 = 2.9391
    assert gen.at(1).a[e.idx_v] == pytest.approx(2.9391, rel=1e-12)


def test_spherical_filter_tick_by_hand(tmp_path, sphere5):
    """One spherical tick: a = P vec(Q~ o Q_t) - D v (moving frame), alpha = alpha (+) v dt (scipy)."""
    from scipy.spatial.transform import Rotation

    f = write(tmp_path, """
duration = 1.0
P = [5.0, 4.0, 3.0]
D = [4.0, 3.0, 2.0]
[start]
ball = { axis = [0.0, 0.0, 1.0], angle = 0.3 }
[[poses]]
t = 0.0
ball = { axis = [1.0, 0.0, 0.0], angle = 0.5 }
""")
    dt = 0.01
    gen = load_trajectory(f, sphere5).generator(dt)
    q0 = Rotation.from_rotvec([0.0, 0.0, 0.3])
    qt = Rotation.from_rotvec([0.5, 0.0, 0.0])
    d = (q0.inv() * qt).as_quat()
    a0 = np.array([5.0, 4.0, 3.0]) * d[:3] * np.sign(d[3])
    r0 = gen.step()
    np.testing.assert_allclose(r0.a, a0, rtol=1e-12)
    v1 = dt * a0
    q1 = q0 * Rotation.from_rotvec(v1 * dt)
    d = (q1.inv() * qt).as_quat()
    a1 = np.array([5.0, 4.0, 3.0]) * d[:3] * np.sign(d[3]) - np.array([4.0, 3.0, 2.0]) * v1
    r1 = gen.step()
    np.testing.assert_allclose(r1.v, v1, rtol=1e-12)
    np.testing.assert_allclose(r1.alpha * np.sign(r1.alpha[3]), q1.as_quat() * np.sign(q1.as_quat()[3]), atol=1e-14)
    np.testing.assert_allclose(r1.a, a1, rtol=1e-10)
