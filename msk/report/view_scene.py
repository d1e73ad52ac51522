"""What ``msk view`` draws, computed by msk: the skeleton's bones, wrap obstacles and joint ranges of a robot, and
per pose the placement of every joint frame, every muscle path and the end of every link.

Nothing here is drawn by the browser's own geometry code: the page (:mod:`msk.report.view`) only places what
this module computed.  The muscle paths are :meth:`msk.model.path.MusclePaths.all_path_points`, the
simulator's own path model (straight segments, Eq. 4.59, and the shortest arcs around spheres and cylinders
of :mod:`msk.model.wrapping`); the joint placements are Pinocchio's forward kinematics of the skeleton.

Coordinates are the robot's root frame ("world", z up as the skeleton file has it) in metres.  Joint frames
are numbered as Pinocchio's joints: 0 the fixed root (``universe``), 1.. the skeleton's joints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from msk.core.errors import InputError
from msk.model import quaternion as quat
from msk.model.path import MusclePaths
from msk.model.robot import Robot

Array = NDArray[np.float64]

#: Intervals of a wrapped muscle's arc in the view (the simulator's length uses the exact arc).
N_ARC = 16
#: Largest number of poses the robot view precomputes for its joint sliders.
POSE_BUDGET = 4096


@dataclass(frozen=True)
class Obstacle:
    """A wrap obstacle in the frame of joint ``joint``: ``placement`` (4, 4) puts the obstacle's centre at the
    origin with a cylinder's axis along local y (meshcat's cylinder axis); ``length`` [m] of a drawn cylinder
    (the model's cylinder is infinite)."""

    muscle: str
    kind: str
    joint: int
    placement: Array
    radius: float
    length: float


@dataclass(frozen=True)
class RangeMark:
    """The workspace range of one joint as line segments (k, 2, 3) [m] in the frame of joint ``parent``."""

    joint: str
    parent: int
    segments: Array
    text: str


@dataclass
class Scene:
    """The static description of a robot for the view: bones per joint frame, obstacles, ranges, muscles."""

    robot: Robot
    joint_names: list[str]                      # Pinocchio joint names, index 0 = universe
    bones: list[list[Array]]                    # per joint frame: end points (3,) of bones from its origin
    obstacles: list[Obstacle]
    ranges: list[RangeMark]
    muscle_names: list[str]
    muscle_points: list[int]                    # polyline points per muscle (fixed for every pose)
    link_ends: list[tuple[str, int, Array]]     # (label, joint frame, point in that frame [m])
    scale: float                                # size of the robot [m] (for marker radii and the camera)
    n_arc: int = N_ARC
    paths: MusclePaths = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.paths = MusclePaths(self.robot)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


def _bones(model: pin.Model) -> list[list[Array]]:
    """Per joint frame the points a bone runs to from its origin: the child joints' origins, the frames
    fixed to it that are away from its origin, else (a leaf) twice its centre of mass."""
    out: list[list[Array]] = [[] for _ in range(model.njoints)]
    for c in range(1, model.njoints):
        out[model.parents[c]].append(np.array(model.jointPlacements[c].translation, float))
    for f in model.frames:
        if f.parentJoint < model.njoints:
            out[f.parentJoint].append(np.array(f.placement.translation, float))
    for j in range(model.njoints):
        pts: list[Array] = []
        for p in out[j]:
            if np.linalg.norm(p) > 1e-6 and all(np.linalg.norm(p - q) > 1e-6 for q in pts):
                pts.append(p)
        if not pts and j > 0:
            lever = np.array(model.inertias[j].lever, float)
            if np.linalg.norm(lever) > 1e-6:
                pts.append(2.0 * lever)
        out[j] = pts
    return out


def _frame_with_y(axis: Array) -> Array:
    """A rotation whose second column (meshcat's cylinder axis) is the unit ``axis``."""
    y = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(y)))]
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    return np.column_stack([x, y, np.cross(x, y)])


def _homogeneous(rot: Array, pos: Array) -> Array:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = pos
    return m


def _rodrigues(axis: Array, angle: float) -> Array:
    return Rotation.from_rotvec(np.asarray(axis, float) / np.linalg.norm(axis) * angle).as_matrix()


def _perpendicular(a: Array) -> tuple[Array, Array]:
    """An orthonormal pair (u, v) perpendicular to the unit vector ``a``, with u x v = a."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    t = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = t - a * (a @ t)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def build_scene(robot: Robot, n_arc: int = N_ARC) -> Scene:
    """The static scene of ``robot`` (bones, obstacles, ranges, muscles), sized at its neutral pose."""
    model = robot.model
    sk = robot.skeleton
    names = [str(n) for n in model.names]
    bones = _bones(model)
    paths = MusclePaths(robot)
    alpha0 = sk.neutral()
    data = model.createData()
    pin.forwardKinematics(model, data, alpha0)
    pts = [np.array(data.oMi[j].translation) for j in range(model.njoints)]
    pts += [data.oMi[j].act(p) for j in range(model.njoints) for p in bones[j]]
    anchors = paths.anchor_points(alpha0).reshape(-1, 3)
    cloud = np.vstack([np.array(pts), anchors])
    scale = float(max(np.ptp(cloud, axis=0).max(), 0.05))

    obstacles = []
    for m in robot.muscles:
        if not m.wrap:
            continue
        w = m.wrap[0]
        fr = model.frames[sk.frame_id(w.body)]
        jm = int(fr.parentJoint)
        body = np.array(fr.placement.homogeneous)
        center = body[:3, :3] @ np.array(w.center, float) + body[:3, 3]
        if w.kind == "cylinder":
            axis = body[:3, :3] @ np.array(w.axis, float)
            rot = _frame_with_y(axis)
            # long enough to hold the anchors' projections on the axis (the model's cylinder is infinite)
            ends = []
            for a in (m.origin, m.insertion):
                af = model.frames[sk.frame_id(a.body)]
                # anchor in world at neutral, then in joint jm's frame
                pw = data.oMi[af.parentJoint].act(af.placement.act(np.array(a.point, float)))
                ends.append(data.oMi[jm].actInv(pw))
            proj = [float((e - center) @ (axis / np.linalg.norm(axis))) for e in ends]
            length = max(4.0 * w.radius, abs(proj[0] - proj[1]) + 2.0 * w.radius)
            mid = 0.5 * (proj[0] + proj[1])
            center = center + axis / np.linalg.norm(axis) * mid
        else:
            rot, length = np.eye(3), 2.0 * w.radius
        obstacles.append(Obstacle(m.name, w.kind, jm, _homogeneous(rot, center), float(w.radius), float(length)))

    ranges = []
    for j in sk.joints:
        rng = robot.ranges.get(j.name)
        if rng is None:
            continue
        jid = j.index
        tips = [float(np.linalg.norm(p)) for p in bones[jid]]
        reach = max(tips) if tips else 0.3 * scale
        tip = bones[jid][int(np.argmax(tips))] if tips else np.array([0.0, 0.0, -reach])
        parent = int(model.parents[jid])
        place = np.array(model.jointPlacements[jid].homogeneous)
        segs: list[tuple[Array, Array]] = []
        if j.kind == "revolute":
            th = np.linspace(rng.lower, rng.upper, 33)
            arc = np.array([_rodrigues(np.array(j.axis), t) @ tip for t in th])
            segs += [(np.zeros(3), arc[0]), (np.zeros(3), arc[-1])]
            segs += list(zip(arc[:-1], arc[1:], strict=True))
            text = f"{j.name}: {rng.lower:.3g} .. {rng.upper:.3g} rad"
        elif j.kind == "prismatic":
            ax = np.array(j.axis) / np.linalg.norm(j.axis)
            segs.append((ax * rng.lower, ax * rng.upper))
            text = f"{j.name}: {rng.lower:.3g} .. {rng.upper:.3g} m"
        else:
            a = np.array(rng.axis, float) / np.linalg.norm(rng.axis)
            u, v = _perpendicular(a)
            # where the bone's tip goes when the child frame swings by the cone angle (any direction)
            ring = np.array([_rodrigues(np.cos(p) * u + np.sin(p) * v, rng.cone) @ tip
                             for p in np.linspace(0.0, 2 * np.pi, 49)])
            segs += list(zip(ring[:-1], ring[1:], strict=True))
            segs += [(np.zeros(3), ring[k]) for k in range(0, 48, 12)]
            text = (f"{j.name}: cone {rng.cone:.3g} rad about {list(rng.axis)}, twist "
                    f"{rng.twist_lower:.3g} .. {rng.twist_upper:.3g} rad")
        seg = np.array([[place[:3, :3] @ a + place[:3, 3], place[:3, :3] @ b + place[:3, 3]] for a, b in segs])
        ranges.append(RangeMark(j.name, parent, seg, text + (" (default range)" if rng.defaulted else "")))

    muscle_points = [2 if not m.wrap else n_arc + 3 for m in robot.muscles]
    ends = []
    for jid in range(1, model.njoints):
        if bones[jid]:
            far = bones[jid][int(np.argmax([np.linalg.norm(p) for p in bones[jid]]))]
            ends.append((names[jid], jid, far))
    return Scene(robot, names, bones, obstacles, ranges, robot.muscle_names, muscle_points, ends, scale,
                 n_arc)


@dataclass
class Poses:
    """The scene at N poses: joint frame placements (N, nj, 3) [m] and quaternions (N, nj, 4) (x, y, z, w) in
    the root frame, every muscle's polyline (N, P, 3) [m] (muscles one after the other, ``Scene.muscle_points``
    points each), the ends of the links (N, n_ends, 3) [m]."""

    position: Array
    quaternion: Array
    paths: Array
    ends: Array


def _resample(poly: Array, n: int) -> Array:
    """A polyline with exactly ``n`` points: a straight path (2 points) gets the points spread along it."""
    if len(poly) == n:
        return poly
    s = np.linspace(0.0, 1.0, n)[:, None]
    return poly[0] * (1 - s) + poly[-1] * s


def compute_poses(scene: Scene, alphas: Array, paths: bool = True) -> Poses:
    """Forward kinematics and (unless not ``paths``: then (N, 0, 3)) muscle paths of ``scene`` at each
    configuration of ``alphas`` (N, nq)."""
    model = scene.robot.model
    alphas = np.atleast_2d(np.asarray(alphas, float))
    if alphas.shape[1] != model.nq:
        raise InputError(f"configurations must have nq = {model.nq} entries, got {alphas.shape[1]}")
    n, nj = len(alphas), model.njoints
    data = model.createData()
    pos = np.zeros((n, nj, 3))
    rot = np.zeros((n, nj, 3, 3))
    total = sum(scene.muscle_points) if paths else 0
    polys = np.zeros((n, total, 3))
    ends = np.zeros((n, len(scene.link_ends), 3))
    for k, a in enumerate(alphas):
        a = scene.robot.skeleton.normalize(a)
        pin.forwardKinematics(model, data, a)
        for j in range(nj):
            pos[k, j] = data.oMi[j].translation
            rot[k, j] = data.oMi[j].rotation
        for e, (_, jid, p) in enumerate(scene.link_ends):
            ends[k, e] = data.oMi[jid].act(p)
        if not paths:
            continue
        off = 0
        for poly, npts in zip(scene.paths.all_path_points(a, scene.n_arc), scene.muscle_points, strict=True):
            polys[k, off:off + npts] = _resample(poly, npts)
            off += npts
    quats = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat().reshape(n, nj, 4)
    return Poses(pos, quats, polys, ends)


# ---- the sliders of the robot view -----------------------------------------------------------------------
@dataclass(frozen=True)
class Dof:
    """One slider: ``label``, the values it steps through (rad or m) and the index of the neutral value."""

    label: str
    values: tuple[float, ...]
    neutral: int


def _values(lo: float, hi: float, n: int) -> tuple[tuple[float, ...], int]:
    """``n`` values from lo to hi, plus 0 (the neutral value) if it is not among them; and 0's index."""
    vals = sorted(set(np.round(np.linspace(lo, hi, n), 12).tolist()) | {0.0})
    return tuple(vals), vals.index(0.0)


def slider_dofs(robot: Robot, budget: int = POSE_BUDGET) -> tuple[list[Dof], str]:
    """The sliders of the robot view and how their poses are laid out: ``"grid"`` (every combination of
    slider values, at most ``budget`` poses) or, for a robot with too many sliders for that, ``"lines"``
    (each slider alone, the others at neutral)."""
    specs: list[tuple[str, float, float]] = []
    for j in robot.skeleton.joints:
        rng = robot.ranges[j.name]
        if j.is_spherical:
            specs += [(f"{j.name} swing 1", -rng.cone, rng.cone), (f"{j.name} swing 2", -rng.cone, rng.cone),
                      (f"{j.name} twist", rng.twist_lower, rng.twist_upper)]
        else:
            specs.append((j.name, rng.lower, rng.upper))
    d = len(specs)
    n = int(np.floor(budget ** (1.0 / d) + 1e-9))
    mode = "grid"
    if n < 3:
        mode, n = "lines", max(3, min(41, (budget - 1) // d))
    n = min(n, 61)
    # one value may be added (0); keep the grid within the budget
    while mode == "grid" and n > 2 and np.prod([len(_values(lo, hi, n)[0]) for _, lo, hi in specs]) > budget:
        n -= 1
    dofs = []
    for label, lo, hi in specs:
        vals, k0 = _values(lo, hi, n)
        dofs.append(Dof(label, vals, k0))
    return dofs, mode


def _alpha_of(robot: Robot, values: list[float]) -> Array:
    """The configuration of slider values (revolute/prismatic: the joint value; spherical: swing vector
    components in the plane perpendicular to the range axis, then the twist about it, q = q_swing q_twist
    as :func:`msk.model.workspace.swing_twist` splits it)."""
    alpha = robot.skeleton.neutral().copy()
    k = 0
    for j in robot.skeleton.joints:
        if j.is_spherical:
            rng = robot.ranges[j.name]
            a = np.array(rng.axis, float) / np.linalg.norm(rng.axis)
            u, v = _perpendicular(a)
            s = values[k] * u + values[k + 1] * v
            ang = float(np.linalg.norm(s))
            q_swing = quat.from_axis_angle(s / ang, ang) if ang > 0 else np.array([1.0, 0.0, 0.0, 0.0])
            q = quat.product(q_swing, quat.from_axis_angle(a, values[k + 2]))
            alpha[j.idx_q:j.idx_q + 4] = quat.to_pinocchio(q)
            k += 3
        else:
            alpha[j.idx_q] = values[k]
            k += 1
    return alpha


def slider_poses(robot: Robot, dofs: list[Dof], mode: str) -> Array:
    """The configurations (N, nq) behind the sliders, in the order the page indexes them: ``grid`` row-major
    over the sliders (the last slider fastest); ``lines`` the neutral pose, then each slider's values in
    turn with the others at neutral."""
    neutral = [d.values[d.neutral] for d in dofs]
    if mode == "grid":
        import itertools

        combos = itertools.product(*[d.values for d in dofs])
        return np.array([_alpha_of(robot, list(c)) for c in combos])
    out = [_alpha_of(robot, neutral)]
    for i, d in enumerate(dofs):
        for v in d.values:
            vals = list(neutral)
            vals[i] = v
            out.append(_alpha_of(robot, vals))
    return np.array(out)
