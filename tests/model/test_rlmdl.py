"""The rlmdl loader (msk.model.rlmdl) against models of Listing B.1 built without it.

Two independent references:

* the same arm assembled by hand with Pinocchio's API, every placement and inertia derived here from the
  listing (translation then rotation R = Rz Ry Rx in degrees; inertia about the COM in the body frame;
  gravity = -g of ``<world><g>``): mass matrix and bias forces must agree to 1e-6 relative (issue 2);
* a few lines of numpy/scipy kinematics (no Pinocchio at all): the kinetic energy 1/2 v^T H v and the
  gravity torques as the derivative of the potential energy.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import random_alpha
from scipy.spatial.transform import Rotation

from msk.core.errors import RobotDescriptionError
from msk.model.rlmdl import load_rlmdl
from msk.model.skeleton import Skeleton

N_POSES = 25
G = 9.81

# Listing B.1, copied by hand (not read from robots/anthrob).
SHOULDER_POS = np.array([0.0, -0.218, 0.410])           # linkBase: frame0 -> frameTurningPoint
UPPER_TO_ELBOW = np.array([0.0, 0.0, -0.217])           # linkUpper translation, then Rx(90 deg)
FOREARM_TO_LOAD = np.array([0.0, 0.0, -0.237])          # linkForeArm
M_UPPER, C_UPPER = 0.704, np.array([-0.0003, 0.0025, -0.1257])
M_FORE, C_FORE = 0.111, np.array([0.0016, 0.0012, -0.081])


def inertia(xx, yy, zz, yz, xz, xy):  # type: ignore[no-untyped-def]
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


I_UPPER = inertia(2.53e-03, 2.50e-03, 6.45e-04, 2.56e-05, 1.23e-06, 2.45e-04)
I_FORE = inertia(4.04e-04, 4.0e-04, 1.47e-05, -2.82e-06, -1.01e-05, 2.30e-07)


def rx(deg: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rz(rad: float) -> np.ndarray:
    c, s = np.cos(rad), np.sin(rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def hand_built_anthrob() -> pin.Model:
    """Listing B.1 assembled joint by joint with Pinocchio's API."""
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, 0.0, -G]), np.zeros(3))
    shoulder = model.addJoint(0, pin.JointModelSpherical(), pin.SE3(np.eye(3), SHOULDER_POS), "shoulder")
    # upperArm is the shoulder's child frame itself: inertia given in the joint frame.
    model.appendBodyToJoint(shoulder, pin.Inertia(M_UPPER, C_UPPER, I_UPPER), pin.SE3.Identity())
    elbow = model.addJoint(shoulder, pin.JointModelRZ(), pin.SE3(rx(90.0), UPPER_TO_ELBOW), "elbow")
    # foreArm = foreArmPre * Rx(-90): its COM and inertia, re-expressed in the elbow joint frame.
    r = rx(-90.0)
    model.appendBodyToJoint(elbow, pin.Inertia(M_FORE, r @ C_FORE, r @ I_FORE @ r.T), pin.SE3.Identity())
    return model


@pytest.fixture(scope="module")
def reference() -> tuple[pin.Model, pin.Data]:
    m = hand_built_anthrob()
    return m, m.createData()


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_structure_matches_listing(anthrob):
    model = anthrob.model
    assert model.nq == 5 and model.nv == 4
    assert [anthrob.skeleton.joints[i].name for i in range(2)] == ["shoulder", "elbow"]
    assert [j.kind for j in anthrob.skeleton.joints] == ["spherical", "revolute"]
    for fid in ("frame0", "frameTurningPoint", "upperArm", "frameElbowAxis", "foreArmPre", "foreArm",
                "endeffectorLoad"):
        assert model.existFrame(fid), fid
    for body in ("upperArm", "foreArm", "endeffectorLoad"):
        assert model.frames[model.getFrameId(body)].type == pin.FrameType.BODY
    assert anthrob.skeleton.total_mass() == pytest.approx(M_UPPER + M_FORE, rel=1e-12)


def test_gravity_points_down(anthrob):
    """<world><g> = (0, 0, 9.81) is the base acceleration: gravity is -g."""
    np.testing.assert_allclose(anthrob.model.gravity.linear, [0.0, 0.0, -G])
    np.testing.assert_allclose(anthrob.model.gravity.angular, 0.0)


def test_mass_matrix_and_bias_forces_match_hand_built_model(anthrob, reference):
    """Issue 2 acceptance: H and nonLinearEffects equal an independent model to 1e-6 relative."""
    ref, ref_data = reference
    sk = anthrob.skeleton
    rng = np.random.default_rng(1)
    for _ in range(N_POSES):
        alpha = random_alpha(sk, rng)
        v = rng.normal(scale=2.0, size=sk.nv)
        h_ref = pin.crba(ref, ref_data, alpha)
        h_ref = np.triu(h_ref) + np.triu(h_ref, 1).T
        nle_ref = np.array(pin.nonLinearEffects(ref, ref_data, alpha, v))
        g_ref = np.array(pin.computeGeneralizedGravity(ref, ref_data, alpha))
        assert _rel(sk.mass_matrix(alpha), h_ref) < 1e-6
        assert _rel(sk.coriolis(alpha, v) + sk.gravity(alpha), nle_ref) < 1e-6
        assert _rel(sk.gravity(alpha), g_ref) < 1e-6
        a = rng.normal(size=sk.nv)
        tau_ref = np.array(pin.rnea(ref, ref_data, alpha, v, a))
        assert _rel(sk.inverse_dynamics(alpha, v, a), tau_ref) < 1e-6


# ---- a numpy/scipy model of the same arm, no Pinocchio --------------------------------------------------
def _bodies(alpha: np.ndarray):  # type: ignore[no-untyped-def]
    """World rotations and positions of upperArm and foreArm, and the elbow frame, from alpha."""
    r1 = Rotation.from_quat(alpha[0:4]).as_matrix()  # scipy's order is also (x, y, z, w)
    p1 = SHOULDER_POS
    r_elbow = r1 @ rx(90.0)
    p_elbow = p1 + r1 @ UPPER_TO_ELBOW
    r2 = r_elbow @ rz(alpha[4]) @ rx(-90.0)
    return r1, p1, r_elbow, p_elbow, r2


def kinetic_energy(alpha: np.ndarray, v: np.ndarray) -> float:
    """T of both bodies; v[0:3] is the shoulder's angular velocity in the upper arm frame."""
    r1, _, r_elbow, _, r2 = _bodies(alpha)
    w1 = v[0:3]
    vc1 = r1 @ np.cross(w1, C_UPPER)
    w2_world = r1 @ w1 + r_elbow @ np.array([0.0, 0.0, v[3]])
    v_elbow = r1 @ np.cross(w1, UPPER_TO_ELBOW)
    vc2 = v_elbow + np.cross(w2_world, r2 @ C_FORE)
    w2 = r2.T @ w2_world
    return float(0.5 * M_UPPER * vc1 @ vc1 + 0.5 * w1 @ I_UPPER @ w1
                 + 0.5 * M_FORE * vc2 @ vc2 + 0.5 * w2 @ I_FORE @ w2)


def potential_energy(alpha: np.ndarray) -> float:
    r1, p1, _, p_elbow, r2 = _bodies(alpha)
    return float(G * (M_UPPER * (p1 + r1 @ C_UPPER)[2] + M_FORE * (p_elbow + r2 @ C_FORE)[2]))


def _displace(alpha: np.ndarray, dv: np.ndarray) -> np.ndarray:
    """alpha moved by a tangent vector: shoulder rotated in its moving frame, elbow angle added."""
    out = alpha.copy()
    out[0:4] = (Rotation.from_quat(alpha[0:4]) * Rotation.from_rotvec(dv[0:3])).as_quat()
    out[4] += dv[3]
    return out


def test_mass_matrix_is_the_kinetic_energy_of_a_numpy_model(anthrob):
    sk = anthrob.skeleton
    rng = np.random.default_rng(2)
    eye = np.eye(sk.nv)
    for _ in range(N_POSES):
        alpha = random_alpha(sk, rng)
        h = np.empty((sk.nv, sk.nv))
        for i in range(sk.nv):
            for j in range(sk.nv):
                h[i, j] = (kinetic_energy(alpha, eye[i] + eye[j]) - kinetic_energy(alpha, eye[i])
                           - kinetic_energy(alpha, eye[j]))
        assert _rel(sk.mass_matrix(alpha), h) < 1e-6
        v = rng.normal(size=sk.nv)
        assert 0.5 * v @ sk.mass_matrix(alpha) @ v == pytest.approx(kinetic_energy(alpha, v), rel=1e-9)


def test_gravity_torques_are_the_gradient_of_a_numpy_potential(anthrob):
    """tau_G = dU/dq along moving-frame displacements (central differences): checks the sign of gravity."""
    sk = anthrob.skeleton
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(N_POSES):
        alpha = random_alpha(sk, rng)
        u = potential_energy
        grad = np.array([u(_displace(alpha, h * e)) - u(_displace(alpha, -h * e))
                         for e in np.eye(sk.nv)]) / (2 * h)
        np.testing.assert_allclose(sk.gravity(alpha), grad, rtol=1e-6, atol=1e-8 * np.abs(grad).max())


def test_frame_placements_follow_the_listing(anthrob):
    """Hand-derived positions: the arm hangs down at zero; at 90 deg elbow flexion the forearm points +x."""
    sk = anthrob.skeleton
    alpha = sk.neutral()
    elbow = SHOULDER_POS + UPPER_TO_ELBOW
    np.testing.assert_allclose(sk.frame_placement(alpha, "frameTurningPoint").translation, SHOULDER_POS,
                               atol=1e-12)
    pe = sk.frame_placement(alpha, "frameElbowAxis")
    np.testing.assert_allclose(pe.translation, elbow, atol=1e-12)
    np.testing.assert_allclose(pe.rotation, rx(90.0), atol=1e-12)
    np.testing.assert_allclose(pe.rotation[:, 2], [0.0, -1.0, 0.0], atol=1e-12)  # the elbow axis is -y
    np.testing.assert_allclose(sk.frame_placement(alpha, "endeffectorLoad").translation,
                               elbow + FOREARM_TO_LOAD, atol=1e-12)
    np.testing.assert_allclose(sk.frame_placement(alpha, "foreArm").rotation, np.eye(3), atol=1e-12)
    alpha[4] = np.pi / 2
    np.testing.assert_allclose(sk.frame_placement(alpha, "endeffectorLoad").translation,
                               elbow + [0.237, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(sk.point_in_base(alpha, "foreArm", [0.0, 0.0, -0.1]), elbow + [0.1, 0.0, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(sk.point_in_base(alpha, "base", [0.1, 0.2, 0.3]), [0.1, 0.2, 0.3])


# ---- loader semantics and errors on small files -----------------------------------------------------------
def _rlmdl(body: str) -> str:
    return f'<?xml version="1.0"?>\n<rlmdl><model><name>t</name>\n{body}\n</model></rlmdl>\n'


WORLD = "<world id='w'><g><x>0</x><y>0</y><z>9.81</z></g></world>"


def _write(tmp_path, text: str):  # type: ignore[no-untyped-def]
    p = tmp_path / "t.rlmdl.xml"
    p.write_text(text)
    return p


def test_fixed_rotation_is_translation_then_rz_ry_rx_in_degrees(tmp_path):
    text = _rlmdl(WORLD + """
        <frame id="f"/>
        <fixed id="link"><frame><a idref="w"/><b idref="f"/></frame>
          <rotation><x>30</x><y>45</y><z>60</z></rotation>
          <translation><x>0.1</x><y>-0.2</y><z>0.3</z></translation></fixed>""")
    model = load_rlmdl(_write(tmp_path, text))
    placement = model.frames[model.getFrameId("f")].placement
    expected = Rotation.from_euler("ZYX", [60.0, 45.0, 30.0], degrees=True).as_matrix()  # Rz Ry Rx
    np.testing.assert_allclose(placement.rotation, expected, atol=1e-12)
    np.testing.assert_allclose(placement.translation, [0.1, -0.2, 0.3], atol=1e-12)


def test_joint_kinds_axes_and_limits(tmp_path):
    """<revolute> turns about z with limits in degrees; <prismatic> slides along z in metres."""
    text = _rlmdl(WORLD + """
        <body id="b"><m>1</m><cm><z>0.1</z></cm><i><xx>1e-3</xx><yy>1e-3</yy><zz>1e-3</zz></i></body>
        <body id="c"><m>0.5</m><i><xx>1e-3</xx><yy>1e-3</yy><zz>1e-3</zz></i></body>
        <revolute id="hinge"><frame><a idref="w"/><b idref="b"/></frame>
          <min>-90</min><max>45</max></revolute>
        <prismatic id="slide"><frame><a idref="b"/><b idref="c"/></frame>
          <min>-0.1</min><max>0.2</max></prismatic>
        """)
    sk = Skeleton(load_rlmdl(_write(tmp_path, text)))
    hinge, slide = sk.joint("hinge"), sk.joint("slide")
    assert (hinge.kind, hinge.axis) == ("revolute", (0.0, 0.0, 1.0))
    assert (hinge.lower, hinge.upper) == pytest.approx((-np.pi / 2, np.pi / 4))
    assert (slide.kind, slide.axis) == ("prismatic", (0.0, 0.0, 1.0))
    assert (slide.lower, slide.upper) == pytest.approx((-0.1, 0.2))
    alpha = np.array([np.pi / 2, 0.05])
    # the hinge turns b about z; the slide then moves c along b's z (which stays the world z)
    np.testing.assert_allclose(sk.frame_placement(alpha, "c").translation, [0.0, 0.0, 0.05], atol=1e-12)
    np.testing.assert_allclose(sk.point_in_base(alpha, "b", [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    # a spinning hinge about a vertical axis feels no gravity; the slider carries the weight of c
    np.testing.assert_allclose(sk.gravity(alpha), [0.0, 0.5 * G], atol=1e-12)


@pytest.mark.parametrize("body, where", [
    (WORLD + "<frame id='a'/><fixed id='x'><frame><a idref='w'/><b idref='nope'/></frame></fixed>", "nope"),
    (WORLD + "<frame id='a'/><fixed id='x'><frame><a idref='w'/></frame></fixed>", "<fixed id='x'>"),
    (WORLD + "<frame id='a'/><fixed id='x'><frame><a idref='w'/><b idref='a'/></frame></fixed>"
             "<fixed id='y'><frame><a idref='w'/><b idref='a'/></frame></fixed>", "two parents"),
    (WORLD + "<frame id='a'/><frame id='b'/><fixed id='x'><frame><a idref='a'/><b idref='b'/></frame></fixed>"
             "<fixed id='y'><frame><a idref='b'/><b idref='a'/></frame></fixed>", "not connected"),
    (WORLD + "<body id='b'><m>heavy</m></body>", "<m>"),
    (WORLD + "<body id='b'><m>-1</m></body>", "negative mass"),
    (WORLD + "<body id='b'><m>1</m><i><xx>-1</xx></i></body>", "positive semi-definite"),
    (WORLD + "<frame id='w'/>", "duplicate"),
    ("<frame id='a'/>", "<world>"),
])
def test_malformed_rlmdl_names_the_file_and_the_element(tmp_path, body, where):
    path = _write(tmp_path, _rlmdl(body))
    with pytest.raises(RobotDescriptionError) as e:
        load_rlmdl(path)
    assert str(path) in str(e.value)
    assert where in str(e.value)


@pytest.mark.parametrize("text", ["<rlmdl><model><world id='w'>", "<notrlmdl/>", ""])
def test_unparsable_rlmdl(tmp_path, text):
    path = _write(tmp_path, text)
    with pytest.raises(RobotDescriptionError, match="t.rlmdl.xml"):
        load_rlmdl(path)
