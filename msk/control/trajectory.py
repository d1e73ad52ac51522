"""Via-pose reference trajectories: target poses filtered by the second-order law of Eq. 5.37-5.39.

A trajectory file lists target poses and the times they switch on; the reference follows them through

    a_ref = P dq(alpha_ref, alpha_target) - D v_ref          (Eq. 5.37 applied to the reference itself)
    v_ref <- v_ref + dt a_ref                                  (Eq. 5.38)
    alpha_ref <- alpha_ref (+) v_ref dt                        (Eq. 5.39, on the configuration manifold)

with ``dq`` the moving-frame error of Eq. 5.23 (:meth:`msk.model.skeleton.Skeleton.error`), so a spherical
joint's reference stays a unit quaternion on the hemisphere w >= 0 and turns the short way to its target.
For a revolute joint this is the linear filter x'' + D x' + P x = P x_target.  For a spherical joint
``|dq| = sin(angle / 2)``: a small step of angle phi about a fixed axis follows
phi'' + D phi' + (P / 2) phi = (P / 2) phi_target, as in the thesis, which uses the same P.

    traj = load_trajectory("default", robot)            # robots/NAME/trajectories/default.toml
    gen = traj.generator(dt=5e-3)
    ref = gen.at(k)                                     # Reference(t, rep, alpha, v, a, target) at tick k
    samples = traj.sample(5e-3)                         # the whole run as arrays

File format (TOML)::

    name = "sphere5-step45"        # optional (default: the file name)
    duration = 10.0                # one repetition [s]
    repetitions = 2                # optional (default 1)
    P = 5.0                        # optional: overrides control.toml [trajectory] (scalar, nv list, table)
    D = 4.0
    [start]                        # optional: the reference at t = 0 (joints left out: the neutral pose)
    ball = { axis = [0.0, 0.0, 1.0], angle = 0.0 }
    [[poses]]                      # at least one; t strictly increasing, 0 <= t < duration
    t = 0.0                        # switch time within each repetition [s]
    ball = { axis = [0.866, 0.5, 0.0], angle = 0.785 }   # or { quaternion = [w, x, y, z] }
    # a revolute joint takes a number [rad]; a joint a pose leaves out keeps the previous pose's target

Repetitions continue the filter (no jump in the reference at a repetition boundary); before the first
pose's time the target is ``[start]`` in the first repetition and the last pose in later ones; after the
end of the run the last target is held.
"""

from __future__ import annotations

import bisect
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from msk.core.arrays import frozen as _ro
from msk.core.errors import DataFileError, InputError
from msk.model import quaternion as quat
from msk.model.skeleton import error_into, integrate_into, normalize_into

if TYPE_CHECKING:
    from msk.io.control_toml import ControlParams
    from msk.model.robot import Robot
    from msk.model.skeleton import Skeleton

Array = NDArray[np.float64]

_TOP_KEYS = ("name", "description", "duration", "repetitions", "P", "D", "start", "poses")
#: How far from unit norm a ``quaternion = [...]`` target may be before it is reported as a typo.
QUATERNION_NORM_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class Pose:
    """A target pose: ``alpha`` (nq,) switches on at ``t`` [s] into each repetition."""

    t: float
    alpha: Array


@dataclass(frozen=True, eq=False)
class Reference:
    """The reference at host tick ``k``: time ``t`` [s], repetition ``rep`` (from 0), configuration
    ``alpha`` (nq,), velocity ``v`` (nv,) [rad/s] and acceleration ``a`` (nv,) [rad/s^2] (moving frame for
    spherical joints), and the active ``target`` (nq,).  ``v`` is the backward difference of ``alpha``:
    ``alpha_k = alpha_{k-1} (+) v_k dt``; ``a`` the forward difference of ``v``:
    ``v_{k+1} = v_k + dt a_k``."""

    k: int
    t: float
    rep: int
    alpha: Array
    v: Array
    a: Array
    target: Array


@dataclass(frozen=True, eq=False)
class ReferenceSamples:
    """A whole run of references at period ``dt`` [s]: ``t`` (N,), ``rep`` (N,) int, ``alpha`` (N, nq),
    ``v``/``a`` (N, nv), ``target`` (N, nq); row k as :class:`Reference` at tick k."""

    dt: float
    t: Array
    rep: NDArray[np.int64]
    alpha: Array
    v: Array
    a: Array
    target: Array

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A via-pose trajectory (see the module docstring): ``start`` (nq,), ``poses``, one repetition's
    ``duration`` [s], ``repetitions``, and the filter gains ``P`` [1/s^2], ``D`` [1/s] (nv,)."""

    name: str
    skeleton: Skeleton
    start: Array
    poses: tuple[Pose, ...]
    duration: float
    repetitions: int
    P: Array
    D: Array
    path: Path | None = None
    description: str = ""

    def __post_init__(self) -> None:
        nq, nv = self.skeleton.nq, self.skeleton.nv
        if np.shape(self.start) != (nq,) or any(np.shape(p.alpha) != (nq,) for p in self.poses):
            raise InputError(f"trajectory {self.name}: start and pose configurations need {nq} entries")
        if np.shape(self.P) != (nv,) or np.shape(self.D) != (nv,):
            raise InputError(f"trajectory {self.name}: P and D need {nv} entries "
                             "(one per velocity component)")
        if not self.poses:
            raise InputError(f"trajectory {self.name}: at least one pose is needed")
        ts = [p.t for p in self.poses]
        if any(b <= a for a, b in zip(ts, ts[1:], strict=False)) or ts[0] < 0 or ts[-1] >= self.duration:
            raise InputError(f"trajectory {self.name}: pose times must increase strictly within "
                             f"[0, duration = {self.duration}) s, got {ts}")
        if self.repetitions < 1:
            raise InputError(f"trajectory {self.name}: repetitions must be at least 1")

    @property
    def total_duration(self) -> float:
        """All repetitions [s]."""
        return self.duration * self.repetitions

    def ticks_per_repetition(self, dt: float) -> int:
        """Host ticks in one repetition (``duration / dt``, rounded to the nearest tick)."""
        return max(1, round(self.duration / _check_dt(dt)))

    def n_ticks(self, dt: float) -> int:
        """Host ticks in the whole run."""
        return self.ticks_per_repetition(dt) * self.repetitions

    def generator(self, dt: float) -> ReferenceGenerator:
        """A stepper producing the reference tick by tick at period ``dt`` [s]."""
        return ReferenceGenerator(self, dt)

    def sample(self, dt: float, n: int | None = None) -> ReferenceSamples:
        """The reference at every host tick of the run (or of the first ``n`` ticks) at period ``dt`` [s]."""
        gen = self.generator(dt)
        n = self.n_ticks(dt) if n is None else int(n)
        nq, nv = self.skeleton.nq, self.skeleton.nv
        t = np.empty(n)
        rep = np.empty(n, dtype=np.int64)
        alpha, target = np.empty((n, nq)), np.empty((n, nq))
        v, a = np.empty((n, nv)), np.empty((n, nv))
        for k in range(n):
            r = gen.step()
            t[k], rep[k], alpha[k], v[k], a[k], target[k] = r.t, r.rep, r.alpha, r.v, r.a, r.target
        return ReferenceSamples(dt=gen.dt, t=_ro(t), rep=_ro(rep), alpha=_ro(alpha), v=_ro(v), a=_ro(a),
                                target=_ro(target))


def _check_dt(dt: float) -> float:
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise InputError(f"the reference period dt must be a positive number of seconds, got {dt!r}")
    return float(dt)


@njit(cache=True)
def _reference_step(jt: NDArray[np.int64], alpha: Array, v: Array, target: Array, P: Array, D: Array, dt: float,
                    a: Array, v_next: Array, alpha_next: Array) -> None:
    """One tick of the reference filter, Eq. 5.37-5.39: ``a = P dq(alpha, target) - D v`` [rad/s^2] (dq of
    Eq. 5.23, moving frame), ``v_next = v + dt a`` [rad/s], ``alpha_next = alpha (+) v_next dt`` normalised
    (the quaternions unit, on w >= 0)."""
    error_into(jt, alpha, target, 1.0, a)
    for i in range(a.shape[0]):
        a[i] = P[i] * a[i] - D[i] * v[i]
        v_next[i] = v[i] + dt * a[i]
    integrate_into(jt, alpha, v_next, dt, alpha_next)
    normalize_into(jt, alpha_next)


class ReferenceGenerator:
    """Steps Eq. 5.37-5.39 at period ``dt`` [s] from the trajectory's start (zero velocity).

    :meth:`step` returns the reference at the current tick and advances; :meth:`at` returns the reference
    at any tick ``k`` (stepping forward as needed, restarting from tick 0 for an earlier ``k``).
    """

    def __init__(self, trajectory: Trajectory, dt: float) -> None:
        self.trajectory = trajectory
        self.dt = _check_dt(dt)
        if self.dt > trajectory.duration:
            raise InputError(f"the reference period dt = {dt} s exceeds the repetition "
                             f"({trajectory.duration} s)")
        self._skel = trajectory.skeleton
        self._ticks_rep = trajectory.ticks_per_repetition(self.dt)
        self._switch = np.array([round(p.t / self.dt) for p in trajectory.poses])
        self._switch_list = self._switch.tolist()      # for bisect (the per-tick lookup of the target)
        self._P = np.asarray(trajectory.P, dtype=float)
        self._D = np.asarray(trajectory.D, dtype=float)
        nv = self._skel.nv
        self._P_v = np.ascontiguousarray(np.broadcast_to(self._P, (nv,)), dtype=float)
        self._D_v = np.ascontiguousarray(np.broadcast_to(self._D, (nv,)), dtype=float)
        self._jt = self._skel.joint_table
        self._reps = trajectory.repetitions
        self._poses_alpha = [p.alpha for p in trajectory.poses]
        self.reset()

    @property
    def n_ticks(self) -> int:
        """Host ticks in the whole run."""
        return self._ticks_rep * self.trajectory.repetitions

    @property
    def k(self) -> int:
        """The tick :meth:`step` returns next."""
        return self._k

    def reset(self) -> None:
        """Back to tick 0: the start pose at rest."""
        self._k = 0
        self._last: Reference | None = None
        # read-only from the start, as every later tick's (the Reference holds them): one compiled signature
        self._alpha = _ro(self._skel.normalize(self.trajectory.start))
        self._v = _ro(np.zeros(self._skel.nv))

    def repetition(self, k: int) -> int:
        """Repetition index (from 0) of tick ``k``; ticks after the run count to the last repetition."""
        return min(k // self._ticks_rep, self.trajectory.repetitions - 1)

    def target(self, k: int) -> Array:
        """The target pose active at tick ``k`` (nq,)."""
        traj = self.trajectory
        rep = k // self._ticks_rep
        if rep >= traj.repetitions:
            return traj.poses[-1].alpha
        i = bisect.bisect_right(self._switch_list, k - rep * self._ticks_rep) - 1   # = searchsorted(side="right")
        if i >= 0:
            return traj.poses[i].alpha
        return traj.start if rep == 0 else traj.poses[-1].alpha

    def step(self) -> Reference:
        """The reference at tick :attr:`k`, then advance one tick (Eq. 5.37-5.39)."""
        k, dt = self._k, self.dt
        rep = k // self._ticks_rep                           # = self.target(k), self.repetition(k) inline
        if rep >= self._reps:
            target, rep = self._poses_alpha[-1], self._reps - 1
        else:
            i = bisect.bisect_right(self._switch_list, k - rep * self._ticks_rep) - 1
            target = self._poses_alpha[i] if i >= 0 else (self.trajectory.start if rep == 0 else self._poses_alpha[-1])
        nv = self._v.shape[0]
        a, v_next, alpha_next = np.empty(nv), np.empty(nv), np.empty(self._alpha.shape[0])
        _reference_step(self._jt, self._alpha, self._v, target, self._P_v, self._D_v, dt, a, v_next, alpha_next)
        ref = Reference(k, k * dt, rep, self._alpha, self._v, _ro(a), target)
        self._v = _ro(v_next)               # read-only now: the next tick's Reference holds them
        self._alpha = _ro(alpha_next)
        self._k = k + 1
        self._last = ref
        return ref

    def at(self, k: int) -> Reference:
        """The reference at tick ``k`` >= 0."""
        if k < 0:
            raise InputError(f"reference tick must not be negative, got {k}")
        if self._last is not None and k == self._last.k:
            return self._last
        if k == self._k:                                     # the next tick (the host loop's case)
            return self.step()
        if k < self._k:
            self.reset()
        while self._k < k:
            self.step()
        return self.step()


# ---------------------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------------------
def resolve_trajectory_path(source: str | Path, robot: Robot) -> Path:
    """A path to a trajectory file, or a bare name in the robot's ``trajectories/`` directory."""
    p = Path(source)
    if p.is_file():
        return p
    s = str(source)
    if p.suffix == ".toml" or "/" in s or "\\" in s:
        raise InputError(f"trajectory file {s!r} not found")
    cand = robot.directory / "trajectories" / f"{s}.toml"
    if cand.is_file():
        return cand
    names = available_trajectories(robot)
    raise InputError(f"unknown trajectory {s!r} for robot {robot.name}: not a file and not one of "
                     f"{', '.join(names) or '(none)'} in {robot.directory / 'trajectories'}")


def available_trajectories(robot: Robot) -> list[str]:
    """Names of the trajectory files in the robot's ``trajectories/`` directory."""
    return sorted(p.stem for p in (robot.directory / "trajectories").glob("*.toml"))


def default_trajectory(robot: Robot, params: ControlParams | None = None) -> Trajectory:
    """The robot's ``trajectories/default.toml``."""
    return load_trajectory("default", robot, params)


def load_trajectory(source: str | Path, robot: Robot, params: ControlParams | None = None) -> Trajectory:
    """Load and validate a trajectory file (format in the module docstring).

    ``source`` is a path or a bare name in the robot's ``trajectories/`` directory (``default`` is the
    robot's default).  ``P``/``D`` come from the file if it gives them, else from ``params.trajectory``
    (``params`` defaults to the robot's control.toml).  Problems raise :class:`~msk.core.errors.InputError`
    (file not found) or :class:`~msk.core.errors.DataFileError` naming the file and the field.
    """
    from msk.core.checks import read_text_file

    path = resolve_trajectory_path(source, robot)
    text = read_text_file(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise DataFileError(path, f"not valid TOML: {e}") from e
    return _parse(raw, path, robot, params)


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, fld: str, problem: str) -> DataFileError:
        return DataFileError(self.path, f"{fld}: {problem}")

    def number(self, val: Any, fld: str) -> float:
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise self.fail(fld, f"expected a finite number, got {val!r}")
        return float(val)

    def vector(self, val: Any, n: int, fld: str) -> Array:
        if not isinstance(val, list) or len(val) != n:
            raise self.fail(fld, f"expected a list of {n} numbers, got {val!r}")
        return np.array([self.number(x, f"{fld}[{i}]") for i, x in enumerate(val)])


def _parse(raw: dict[str, Any], path: Path, robot: Robot, params: ControlParams | None) -> Trajectory:
    from msk.io.control_toml import load_control_params, per_dof_array

    r = _Reader(path)
    skel = robot.skeleton
    unknown = sorted(set(raw) - set(_TOP_KEYS))
    if unknown:
        raise r.fail(unknown[0], f"unknown field; a trajectory file takes {', '.join(_TOP_KEYS)}")
    name = raw.get("name", path.stem)
    if not isinstance(name, str):
        raise r.fail("name", f"expected a string, got {name!r}")
    description = raw.get("description", "")
    if not isinstance(description, str):
        raise r.fail("description", f"expected a string, got {description!r}")
    if "duration" not in raw:
        raise r.fail("duration", "missing required field (one repetition [s])")
    duration = r.number(raw["duration"], "duration")
    if duration <= 0:
        raise r.fail("duration", f"must be positive, got {duration}")
    reps = raw.get("repetitions", 1)
    if isinstance(reps, bool) or not isinstance(reps, int) or reps < 1:
        raise r.fail("repetitions", f"expected an integer >= 1, got {reps!r}")

    start_tab = raw.get("start", {})
    if not isinstance(start_tab, dict):
        raise r.fail("start", "expected a table of joint targets")
    start = _pose_config(r, start_tab, "start", skel.neutral(), robot, allow=())
    poses_raw = raw.get("poses")
    if not isinstance(poses_raw, list) or not poses_raw:
        raise r.fail("poses", "missing: give at least one [[poses]] table (t and joint targets)")
    poses: list[Pose] = []
    prev, prev_t = start, -math.inf
    for i, tab in enumerate(poses_raw):
        where = f"poses[{i}]"
        if not isinstance(tab, dict):
            raise r.fail(where, "expected a table")
        if "t" not in tab:
            raise r.fail(f"{where}.t", "missing required field (switch time within the repetition [s])")
        t = r.number(tab["t"], f"{where}.t")
        if t < 0 or t >= duration:
            raise r.fail(f"{where}.t", f"must lie in [0, duration = {duration}) s, got {t}")
        if t <= prev_t:
            raise r.fail(f"{where}.t", f"pose times must increase strictly, got {t} after {prev_t}")
        alpha = _pose_config(r, tab, where, prev, robot, allow=("t",))
        poses.append(Pose(t=t, alpha=_ro(alpha)))
        prev, prev_t = alpha, t

    gains = {}
    for key in ("P", "D"):
        if key in raw:
            gains[key] = per_dof_array(raw[key], robot, key, path, positive=True)
    if len(gains) < 2:
        if params is None:
            params = load_control_params(robot)
        if params.trajectory is None:
            gains_file = params.path or robot.file("control.toml")
            raise InputError(f"{path}: no filter gains: give P and D in the trajectory file or a "
                             f"[trajectory] section (P, D) in {gains_file}")
        gains.setdefault("P", params.trajectory.P)
        gains.setdefault("D", params.trajectory.D)
    return Trajectory(name=name, skeleton=skel, start=_ro(start), poses=tuple(poses), duration=duration,
                      repetitions=reps, P=_ro(np.array(gains["P"])), D=_ro(np.array(gains["D"])), path=path,
                      description=description)


def _pose_config(r: _Reader, tab: dict[str, Any], where: str, base: Array, robot: Robot,
                 allow: tuple[str, ...]) -> Array:
    skel = robot.skeleton
    names = [j.name for j in skel.joints]
    alpha = np.array(base, dtype=float)
    for key, val in tab.items():
        if key in allow:
            continue
        fld = f"{where}.{key}"
        if key not in names:
            raise r.fail(fld, f"unknown joint; the robot has {', '.join(names)}")
        j = skel.joint(key)
        if j.is_spherical:
            qp = _rotation(r, val, fld)
            rng = robot.ranges.get(j.name)
            if rng is not None and not rng.defaulted:
                from msk.model.workspace import swing_twist

                sw, psi = swing_twist(quat.to_thesis(qp), np.asarray(rng.axis))
                tilt = float(np.linalg.norm(sw))
                tol = 1e-6
                if tilt > rng.cone + tol:
                    raise r.fail(fld, f"tilts {tilt:.3f} rad, outside the joint's cone of {rng.cone} rad "
                                      f"(robot.toml [joints.{j.name}] cone)")
                if not rng.twist_lower - tol <= psi <= rng.twist_upper + tol:
                    raise r.fail(fld, f"twists {psi:.3f} rad, outside the joint's twist range "
                                      f"[{rng.twist_lower}, {rng.twist_upper}] rad (robot.toml [joints.{j.name}])")
            alpha[j.idx_q:j.idx_q + 4] = qp
        else:
            if not isinstance(val, int | float) or isinstance(val, bool):
                unit = "rad" if j.kind == "revolute" else "m"
                raise r.fail(fld, f"a {j.kind} joint takes a number [{unit}], got {val!r}")
            x = r.number(val, fld)
            rng = robot.ranges.get(j.name)
            if rng is not None and not rng.defaulted and not (rng.lower <= x <= rng.upper):
                raise r.fail(fld, f"{x} lies outside the joint's range [{rng.lower}, {rng.upper}] "
                                  f"(robot.toml [joints.{j.name}] or the skeleton's limits)")
            alpha[j.idx_q] = x
    return alpha


def _rotation(r: _Reader, val: Any, fld: str) -> Array:
    """A spherical target -> unit quaternion in Pinocchio order (x, y, z, w) on the hemisphere w >= 0."""
    if not isinstance(val, dict):
        raise r.fail(fld, "a spherical joint takes { axis = [x, y, z], angle = ... } or "
                          f"{{ quaternion = [w, x, y, z] }}, got {val!r}")
    keys = set(val)
    if keys == {"axis", "angle"}:
        axis = r.vector(val["axis"], 3, f"{fld}.axis")
        if np.linalg.norm(axis) < 1e-9:
            raise r.fail(f"{fld}.axis", "must not be the zero vector")
        angle = r.number(val["angle"], f"{fld}.angle")
        if abs(angle) > 2 * math.pi:  # beyond one turn is a unit mix-up (degrees?), not a rotation
            raise r.fail(f"{fld}.angle", f"must be in [-2 pi, 2 pi] rad, got {angle:g}")
        qt = quat.from_axis_angle(axis, angle)
    elif keys == {"quaternion"}:
        qt = r.vector(val["quaternion"], 4, f"{fld}.quaternion")
        norm = float(np.linalg.norm(qt))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            raise r.fail(f"{fld}.quaternion", f"not a unit quaternion (norm {norm:.6g}); give [w, x, y, z] "
                                              "with w the real part")
        qt = qt / norm
    else:
        got = ", ".join(sorted(keys)) or "nothing"
        raise r.fail(fld, f"expected exactly axis and angle, or quaternion; got {got}")
    return quat.to_pinocchio(quat.hemisphere(qt))

