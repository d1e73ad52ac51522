"""The exact muscle path model of a robot: lengths l(alpha) and the muscle Jacobian L(alpha) (Section 4.3.1).

This is msk's ground truth of the muscle kinematics, the map f_mus of Eq. 4.44
that ``msk fit-jacobian`` learns from data and the simulator uses to turn muscle
forces into joint torques.  Each muscle of robot.toml runs from its ``origin`` to
its ``insertion`` anchor, as a straight line (Eq. 4.59) or, if it names a
``wrap`` obstacle, as the shortest path around that sphere or infinite cylinder
(:mod:`msk.model.wrapping`; docs/paths.md).

* ``l(alpha)`` [m], shape (m,), rows in robot.toml order.
* ``L(alpha)`` (m, nv) with ``ldot = L v`` (Eq. 4.45-4.46), ``v`` Pinocchio's tangent vector (a spherical
  joint's angular velocity in the moving frame).  It equals ``L_alpha(alpha) A(alpha)`` of Eq. 4.56-4.58,
  computed directly in velocity space from Pinocchio's point Jacobians, and gives the torques of muscle
  forces ``tau = -L^T f`` (Eq. 4.52).

Frames: anchor points and obstacle centres/axes are given in the frame of the body robot.toml names
(``base`` = the fixed root, Pinocchio's ``universe``); "world" below is that root frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from msk.core.errors import InputError
from msk.model.muscle_geometry import config_paths_into, muscle_arrays, paths_into
from msk.model.robot import Muscle, Robot
from msk.model.tree import tree_from_skeleton
from msk.model.wrapping import (
    INSIDE,
    KIND_CODES,
    NONE,
    STATUS_NAMES,
    STRAIGHT,
    WRAPPED,
    jacobian_row_into,
    path_length_status,
    path_polyline,
)

Array = NDArray[np.float64]

__all__ = ["INSIDE", "STRAIGHT", "WRAPPED", "MusclePaths", "check_paths", "status_name"]


def _frame_with_z(axis: ArrayLike) -> Array:
    """A rotation whose third column is the unit ``axis`` (the obstacle frame of a cylinder)."""
    z = np.asarray(axis, dtype=float)
    z = z / np.linalg.norm(z)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class _Path:
    """One muscle's path, resolved against the skeleton: frame ids, local points, obstacle geometry."""

    kind: int                 # wrapping.NONE / SPHERE / CYLINDER
    radius: float             # [m]
    origin_frame: int
    origin_point: Array       # [m] in the origin body's frame
    insertion_frame: int
    insertion_point: Array    # [m] in the insertion body's frame
    obstacle_frame: int       # 0 (the root) for a straight muscle
    obstacle_center: Array    # [m] in the obstacle body's frame
    obstacle_rotation: Array  # obstacle frame (z = cylinder axis) in the obstacle body's frame


def _resolve(robot: Robot, muscle: Muscle) -> _Path:
    sk = robot.skeleton
    if muscle.wrap:
        w = muscle.wrap[0]
        kind = KIND_CODES[w.kind]
        obs_frame, center, radius = sk.frame_id(w.body), np.array(w.center, float), float(w.radius)
        rot = _frame_with_z(w.axis) if w.kind == "cylinder" else np.eye(3)
    else:
        kind, obs_frame, center, radius, rot = NONE, 0, np.zeros(3), 0.0, np.eye(3)
    return _Path(kind, radius, sk.frame_id(muscle.origin.body), np.array(muscle.origin.point, float),
                 sk.frame_id(muscle.insertion.body), np.array(muscle.insertion.point, float),
                 obs_frame, center, rot)


class MusclePaths:
    """Exact muscle lengths and muscle Jacobian of a robot (Eq. 4.44-4.46, 4.52, 4.58).

    ``MusclePaths(robot)`` resolves every muscle's anchors and obstacle against the skeleton once; the
    methods take a configuration ``alpha`` (nq,) (spherical quaternions x, y, z, w are normalised before
    use) and return fresh arrays.  Not thread-safe (one Pinocchio ``Data`` per instance).
    """

    #: ``lengths_and_jacobian`` returns new arrays at every call (a caller may keep them, e.g. read-only)
    returns_new_arrays = True

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self._data = self.model.createData()
        self._paths = tuple(_resolve(robot, m) for m in robot.muscles)
        self._frames = sorted({f for p in self._paths
                               for f in (p.origin_frame, p.insertion_frame, p.obstacle_frame)})
        self._quat_slices = [slice(j.idx_q, j.idx_q + 4) for j in robot.skeleton.joints if j.is_spherical]
        # the compiled evaluation's arrays (msk.model.muscle_geometry): tree, paths, placements
        t = self._tree = tree_from_skeleton(robot.skeleton)
        self._geo = muscle_arrays(robot, t)
        self._tree_i = t.indices()
        self._quat_starts = np.array([s.start for s in self._quat_slices], dtype=np.int64)
        self._q = np.zeros(self.model.nq)          # the normalised configuration (scratch)
        self._rot = np.zeros((self.model.njoints, 3, 3))
        self._pos = np.zeros((self.model.njoints, 3))

    @property
    def names(self) -> list[str]:
        return self.robot.muscle_names

    @property
    def m(self) -> int:
        return len(self._paths)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    # ---- public API --------------------------------------------------------------------------------
    def lengths(self, alpha: ArrayLike) -> Array:
        """Muscle lengths l(alpha) [m], shape (m,), robot.toml order (Eq. 4.44; Eq. 4.59 if straight)."""
        return self._evaluate(alpha)[0]

    def jacobian(self, alpha: ArrayLike) -> Array:
        """Muscle Jacobian L(alpha) (m, nv) [m/rad, m/m]: ldot = L v (Eq. 4.46), tau = -L^T f (Eq. 4.52)."""
        return self._evaluate(alpha)[1]

    def lengths_and_jacobian(self, alpha: ArrayLike) -> tuple[Array, Array]:
        """``(l, L)`` of :meth:`lengths` and :meth:`jacobian` from one kinematics pass."""
        l, L, _ = self._evaluate(alpha)
        return l, L

    def status(self, alpha: ArrayLike) -> NDArray[np.int64]:
        """Per muscle: 0 straight, 1 wrapped around its obstacle, 2 an anchor inside the obstacle (undefined
        path; the straight line is used).  See :mod:`msk.model.wrapping`."""
        return self._evaluate(alpha)[2]

    def anchor_points(self, alpha: ArrayLike) -> Array:
        """World positions [m] of the anchors, shape (m, 2, 3): ``[:, 0]`` origins, ``[:, 1]`` insertions."""
        self._kinematics(alpha, jacobian=False)
        return np.array([[self._world_point(p.origin_frame, p.origin_point),
                          self._world_point(p.insertion_frame, p.insertion_point)] for p in self._paths])

    def path_points(self, alpha: ArrayLike, i: int | str, n_arc: int = 24) -> Array:
        """Polyline of muscle ``i`` (index or name) in world coordinates [m], shape (k, 3), for plots:
        origin, the wrapped arc (``n_arc`` intervals, if wrapped), insertion."""
        idx = self.robot.muscle_index(i) if isinstance(i, str) else int(i)
        if not 0 <= idx < self.m:
            raise InputError(f"muscle index {idx} out of range: {self.robot.name} has {self.m} muscles")
        self._kinematics(alpha, jacobian=False)
        path = self._paths[idx]
        rot, center = self._obstacle_pose(path)
        p = self._world_point(path.origin_frame, path.origin_point)
        q = self._world_point(path.insertion_frame, path.insertion_point)
        local = path_polyline(path.kind, path.radius, rot.T @ (p - center), rot.T @ (q - center), n_arc)
        return local @ rot.T + center

    def all_path_points(self, alpha: ArrayLike, n_arc: int = 24) -> list[Array]:
        """:meth:`path_points` of every muscle from one kinematics pass, robot.toml order: per muscle the
        polyline in world coordinates [m], (k, 3) (origin, the wrapped arc if wrapped, insertion)."""
        self._kinematics(alpha, jacobian=False)
        out = []
        for path in self._paths:
            rot, center = self._obstacle_pose(path)
            p = self._world_point(path.origin_frame, path.origin_point)
            q = self._world_point(path.insertion_frame, path.insertion_point)
            local = path_polyline(path.kind, path.radius, rot.T @ (p - center), rot.T @ (q - center), n_arc)
            out.append(local @ rot.T + center)
        return out

    # ---- internals -----------------------------------------------------------------------------------
    def _config(self, alpha: ArrayLike) -> Array:
        a = np.array(alpha, dtype=float).reshape(-1)
        if a.shape != (self.model.nq,):
            raise InputError(f"configuration alpha must have nq = {self.model.nq} entries for "
                             f"{self.robot.name}, got {np.shape(alpha)}")
        if not np.all(np.isfinite(a)):
            raise InputError(f"configuration alpha must be finite, got {a}")
        for s in self._quat_slices:
            n = np.linalg.norm(a[s])
            if n == 0.0:
                raise InputError(f"configuration alpha holds a zero quaternion at entries "
                                 f"{s.start}..{s.stop - 1}")
            a[s] /= n
        return a

    def _kinematics(self, alpha: ArrayLike, jacobian: bool) -> None:
        a = self._config(alpha)
        if jacobian:
            pin.computeJointJacobians(self.model, self._data, a)   # also runs forwardKinematics
        else:
            pin.forwardKinematics(self.model, self._data, a)
        for f in self._frames:
            pin.updateFramePlacement(self.model, self._data, f)

    def _world_point(self, frame: int, point: Array) -> Array:
        return np.asarray(self._data.oMf[frame].act(point))

    def _obstacle_pose(self, path: _Path) -> tuple[Array, Array]:
        """World rotation of the obstacle frame and world position of its centre [m]."""
        oMf = self._data.oMf[path.obstacle_frame]
        return np.asarray(oMf.rotation) @ path.obstacle_rotation, np.asarray(oMf.act(path.obstacle_center))

    def _point_jacobian(self, frame: int, x: Array, cache: dict[int, Array]) -> Array:
        """3 x nv Jacobian of the world point x rigidly attached to ``frame``: J_v - S(x - o_f) J_omega,
        from the LOCAL_WORLD_ALIGNED frame Jacobian (origin velocity and angular velocity in world axes)."""
        if frame not in cache:
            cache[frame] = np.asarray(pin.getFrameJacobian(self.model, self._data, frame,
                                                           pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
        j = cache[frame]
        r = (x - np.asarray(self._data.oMf[frame].translation)).tolist()
        w = j[3:]
        # r x omega column by column, written out (the products and differences of np.cross, without its
        # axis handling, which was most of the geometric Jacobian's time)
        c = np.empty_like(w)
        c[0] = r[1] * w[2] - r[2] * w[1]
        c[1] = r[2] * w[0] - r[0] * w[2]
        c[2] = r[0] * w[1] - r[1] * w[0]
        return j[:3] - c

    def reference_lengths_and_jacobian(self, alpha: ArrayLike) -> tuple[Array, Array, NDArray[np.int64]]:
        """``(l, L, status)`` through Pinocchio's frame placements and Jacobians, muscle by muscle in Python:
        the reference the compiled evaluation of :meth:`lengths_and_jacobian` is tested against."""
        return self._evaluate_reference(alpha, jacobian=True)

    def _evaluate(self, alpha: ArrayLike) -> tuple[Array, Array, NDArray[np.int64]]:
        """l, L and the status of every muscle in one compiled call (:func:`msk.model.muscle_geometry.
        muscle_geometry`: forward kinematics on the tree's arrays, each row summed joint by joint); the
        Jacobian costs little more than the lengths, so both are always computed."""
        a = alpha if type(alpha) is np.ndarray and alpha.dtype == np.float64 else np.asarray(alpha, dtype=float)
        nq = self.model.nq
        t, g = self._tree, self._geo
        m = len(self._paths)
        lengths = np.empty(m)
        status = np.empty(m, dtype=np.int64)
        jac = np.empty((m, t.nv))
        if a.ndim != 1 or a.shape[0] != nq or config_paths_into(
                a, self._quat_starts, self._tree_i, t.axis, t.rot0, t.pos0, g.mus_i, g.mus_pts, g.w_rot, g.w_radius,
                self._q, self._rot, self._pos, lengths, jac, status) != -1:
            q = self._config(alpha)   # raises the InputError that names the problem (or takes an (nq, 1) alpha)
            paths_into(self._tree_i, t.axis, t.rot0, t.pos0, g.mus_i, g.mus_pts, g.w_rot, g.w_radius, q, self._rot,
                       self._pos, lengths, jac, status)
        return lengths, jac, status

    def _evaluate_reference(self, alpha: ArrayLike, jacobian: bool) -> tuple[Array, Array, NDArray[np.int64]]:
        self._kinematics(alpha, jacobian)
        m, nv = self.m, self.nv
        lengths = np.empty(m)
        status = np.empty(m, dtype=np.int64)
        jac = np.zeros((m, nv))
        cache: dict[int, Array] = {}
        for i, path in enumerate(self._paths):
            p = self._world_point(path.origin_frame, path.origin_point)
            q = self._world_point(path.insertion_frame, path.insertion_point)
            rot, center = self._obstacle_pose(path)
            if not jacobian:
                lengths[i], status[i] = path_length_status(path.kind, path.radius, rot.T @ (p - center),
                                                           rot.T @ (q - center))
                continue
            jo = self._point_jacobian(path.obstacle_frame, p, cache)
            jp = self._point_jacobian(path.origin_frame, p, cache) - jo
            jo = self._point_jacobian(path.obstacle_frame, q, cache)
            jq = self._point_jacobian(path.insertion_frame, q, cache) - jo
            lengths[i], status[i] = jacobian_row_into(path.kind, path.radius, rot, center, p, q,
                                                      np.ascontiguousarray(jp), np.ascontiguousarray(jq),
                                                      jac[i])
        return lengths, jac, status


# ---- validation for `msk robot check` ---------------------------------------------------------------
def _spanned_joints(robot: Robot, path: _Path) -> set[str]:
    """Joints whose motion changes the path: those moving one of its bodies relative to another."""
    model = robot.model
    frames = [path.origin_frame, path.insertion_frame] + ([path.obstacle_frame] if path.kind != NONE else [])
    supports = [set(int(j) for j in model.supports[model.frames[f].parentJoint]) - {0} for f in frames]
    moving = set.union(*supports) - set.intersection(*supports)
    return {str(model.names[j]) for j in moving}


def check_paths(robot: Robot, alphas: ArrayLike | None = None) -> list[str]:
    """Problems that leave a muscle path undefined or inconsistent, one readable line each (empty if none).

    Checked at the neutral pose and at every configuration in ``alphas`` (k, nq), if given:

    * an anchor inside or on its wrap obstacle (no collision-free path exists; the simulator would use the
      straight line through the obstacle);
    * origin and insertion at the same point (zero length: no direction, no Jacobian);
    * a wrapped path whose end points are collinear with the obstacle centre/axis (the side of the wrap is
      a tie: the length is defined, its gradient is not).

    And once: the joints a path depends on (the joints between its bodies in the kinematic tree) against
    the muscle's ``joints`` list, which decides the length model it belongs to in ``msk fit-jacobian``.
    """
    paths = MusclePaths(robot)
    configs = [("the neutral pose", robot.skeleton.neutral())]
    if alphas is not None:
        arr = np.atleast_2d(np.asarray(alphas, dtype=float))
        configs += [(f"configuration #{k}", a) for k, a in enumerate(arr)]
    problems: list[str] = []
    for where, alpha in configs:
        paths._kinematics(alpha, jacobian=False)
        for m, path in zip(robot.muscles, paths._paths, strict=True):
            p = paths._world_point(path.origin_frame, path.origin_point)
            q = paths._world_point(path.insertion_frame, path.insertion_point)
            if np.linalg.norm(p - q) < 1e-9:
                problems.append(f"muscle {m.name}: origin and insertion coincide at {where} (zero length)")
                continue
            if path.kind == NONE:
                continue
            rot, center = paths._obstacle_pose(path)
            pl, ql = rot.T @ (p - center), rot.T @ (q - center)
            _, st = path_length_status(path.kind, path.radius, pl, ql)
            w = m.wrap[0]
            if st == INSIDE:
                for end, anchor, x in (("origin", m.origin, pl), ("insertion", m.insertion, ql)):
                    d = float(np.linalg.norm(x if path.kind != KIND_CODES["cylinder"] else x[:2]))
                    if d <= path.radius:
                        problems.append(
                            f"muscle {m.name}: {end} {list(anchor.point)} on {anchor.body} lies inside its "
                            f"{w.kind} obstacle on {w.body} at {where} ({d:.4g} m from the "
                            f"{'centre' if w.kind == 'sphere' else 'axis'}, radius {path.radius:.4g} m): the "
                            "path is undefined; move the anchor out of the obstacle or shrink the radius")
            elif st == WRAPPED:
                a, b = (pl, ql) if w.kind == "sphere" else (pl[:2], ql[:2])
                cross = np.linalg.norm(np.cross(a, b))
                if cross <= 1e-6 * np.linalg.norm(a) * np.linalg.norm(b):
                    problems.append(
                        f"muscle {m.name}: at {where} its path passes straight through the "
                        f"{'centre' if w.kind == 'sphere' else 'axis'} of its {w.kind} obstacle on {w.body}: "
                        "the side of the wrap is a tie and the Jacobian is not unique; offset an anchor")
    for m, path in zip(robot.muscles, paths._paths, strict=True):
        spanned = _spanned_joints(robot, path)
        listed = set(m.joints)
        if spanned != listed:
            problems.append(
                f"muscle {m.name}: its path depends on joints [{', '.join(sorted(spanned))}] but robot.toml "
                f"lists joints = [{', '.join(sorted(listed))}]; list the joints between its anchor and "
                "obstacle bodies")
    return problems


def status_name(code: int) -> str:
    """``straight``, ``wrapped`` or ``inside`` for a status code of :meth:`MusclePaths.status`."""
    return STATUS_NAMES[int(code)]
