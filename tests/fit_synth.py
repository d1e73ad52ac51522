"""Synthetic sampling sessions for the msk.fit tests and benchmarks (not a test module).

A smooth random trajectory through a robot's workspace (``robot.ranges``), the muscle lengths along it from
the exact path model (:class:`msk.model.path.MusclePaths` when it is available, else the reference geometry
below: straight lines wrapping around the robot.toml spheres and cylinders), and a session/1 file with
``theta = (l0 - l + g^-1(f)) / R_S`` (Eq. 4.48) and forces near the setpoint with noise.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from msk.model import quaternion as quat
from msk.model.robot import Robot


# ---- reference geometry (used until msk.model.path exists) ------------------------------------------
def _wrap2d(p: np.ndarray, q: np.ndarray, r: float) -> np.ndarray:
    """Length of the shortest path p -> q (N, k) around a ball of radius r at the origin (k = 2 or 3)."""
    np_, nq_ = np.linalg.norm(p, axis=1), np.linalg.norm(q, axis=1)
    straight = np.linalg.norm(p - q, axis=1)
    cosg = np.clip(np.sum(p * q, axis=1) / (np_ * nq_), -1.0, 1.0)
    gamma = np.arccos(cosg)
    ap = np.arccos(np.clip(r / np.maximum(np_, r), -1.0, 1.0))
    aq = np.arccos(np.clip(r / np.maximum(nq_, r), -1.0, 1.0))
    arc = gamma - ap - aq
    wrapped = np.sqrt(np.maximum(np_ ** 2 - r ** 2, 0)) + np.sqrt(np.maximum(nq_ ** 2 - r ** 2, 0)) + r * arc
    ok = (arc > 0) & (np_ > r) & (nq_ > r)
    return np.where(ok, wrapped, straight)


class ReferencePaths:
    """Straight-line muscles with at most one sphere or cylinder obstacle (shortest path), for tests."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.skel = robot.skeleton
        self.model = robot.model
        self.data = self.model.createData()

    def _placements(self, alphas: np.ndarray) -> dict[str, list]:
        frames = set()
        for m in self.robot.muscles:
            frames |= {m.origin.body, m.insertion.body} | {w.body for w in m.wrap}
        fids = {f: self.skel.frame_id(f) for f in frames}
        out: dict[str, list] = {f: [] for f in frames}
        for a in alphas:
            pin.forwardKinematics(self.model, self.data, a)
            pin.updateFramePlacements(self.model, self.data)
            for f, i in fids.items():
                M = self.data.oMf[i]
                out[f].append((M.rotation.copy(), M.translation.copy()))
        return out

    def lengths_batch(self, alphas: np.ndarray) -> np.ndarray:
        alphas = np.atleast_2d(alphas)
        pl = self._placements(alphas)

        def to_base(body: str, point) -> np.ndarray:
            return np.array([R @ np.asarray(point) + t for R, t in pl[body]])

        out = np.empty((len(alphas), len(self.robot.muscles)))
        for k, m in enumerate(self.robot.muscles):
            P = to_base(m.origin.body, m.origin.point)
            Q = to_base(m.insertion.body, m.insertion.point)
            if not m.wrap:
                out[:, k] = np.linalg.norm(P - Q, axis=1)
                continue
            w = m.wrap[0]
            C = to_base(w.body, w.center)
            if w.kind == "sphere":
                out[:, k] = _wrap2d(P - C, Q - C, w.radius)
            else:
                ax = np.array([R @ np.asarray(w.axis) for R, _ in pl[w.body]])
                p, q = P - C, Q - C
                pa, qa = np.sum(p * ax, 1), np.sum(q * ax, 1)
                pp, qp = p - pa[:, None] * ax, q - qa[:, None] * ax
                s = _wrap2d(pp, qp, w.radius)
                out[:, k] = np.sqrt(s ** 2 + (pa - qa) ** 2)
        return out

    def lengths(self, alpha: np.ndarray) -> np.ndarray:
        return self.lengths_batch(np.asarray(alpha)[None])[0]

    def jacobian(self, alpha: np.ndarray, h: float = 1e-6) -> np.ndarray:
        """Central differences on the manifold (ground truth for tests only)."""
        nv = self.skel.nv
        pts = []
        for k in range(nv):
            e = np.zeros(nv)
            e[k] = h
            pts += [self.skel.integrate(alpha, e), self.skel.integrate(alpha, -e)]
        ls = self.lengths_batch(np.array(pts))
        return ((ls[0::2] - ls[1::2]) / (2 * h)).T


def exact_paths(robot: Robot):  # type: ignore[no-untyped-def]
    """The exact path model: msk.model.path.MusclePaths when it exists, else :class:`ReferencePaths`."""
    try:
        from msk.model.path import MusclePaths  # type: ignore[import-not-found]
    except ImportError:
        return ReferencePaths(robot)
    return MusclePaths(robot)


def lengths_along(paths, alphas: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    if hasattr(paths, "lengths_batch"):
        return paths.lengths_batch(alphas)
    return np.array([paths.lengths(a) for a in alphas])


# ---- trajectories -------------------------------------------------------------------------------------
def random_poses(robot: Robot, n: int, rng: np.random.Generator, shrink: float = 1.0) -> np.ndarray:
    """n poses drawn uniformly from the workspace (spherical: tilt disk x twist; revolute: range)."""
    coords = _sample_coords(robot, n, rng, shrink)
    return np.array([_coords_to_alpha(robot, c) for c in coords])


def _sample_coords(robot: Robot, n: int, rng: np.random.Generator, shrink: float = 1.0) -> np.ndarray:
    cols = []
    for j in robot.skeleton.joints:
        r = robot.ranges[j.name]
        if j.is_spherical:
            rad = r.cone * shrink * np.sqrt(rng.uniform(size=n))
            phi = rng.uniform(0, 2 * np.pi, size=n)
            mid, half = (r.twist_lower + r.twist_upper) / 2, (r.twist_upper - r.twist_lower) / 2 * shrink
            cols += [rad * np.cos(phi), rad * np.sin(phi), mid + half * rng.uniform(-1, 1, size=n)]
        else:
            mid, half = (r.lower + r.upper) / 2, (r.upper - r.lower) / 2 * shrink
            cols.append(mid + half * rng.uniform(-1, 1, size=n))
    return np.column_stack(cols)


def _coords_to_alpha(robot: Robot, c: np.ndarray) -> np.ndarray:
    a = robot.skeleton.neutral()
    k = 0
    for j in robot.skeleton.joints:
        if j.is_spherical:
            axis = np.asarray(robot.ranges[j.name].axis)
            sx, sy, tw = c[k:k + 3]
            k += 3
            # tilt: rotation about a direction perpendicular to the joint axis
            e1 = np.cross(axis, [1.0, 0, 0])
            if np.linalg.norm(e1) < 1e-6:
                e1 = np.cross(axis, [0, 1.0, 0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(axis, e1)
            rv = sx * e1 + sy * e2
            ang = np.linalg.norm(rv)
            qs = quat.from_axis_angle(rv, ang) if ang > 1e-12 else np.array([1.0, 0, 0, 0])
            qt = quat.from_axis_angle(axis, tw)
            a[j.idx_q:j.idx_q + 4] = quat.to_pinocchio(quat.hemisphere(quat.product(qs, qt)))
        else:
            a[j.idx_q] = c[k]
            k += 1
    return a


def trajectory(robot: Robot, duration: float, rate: float, rng: np.random.Generator,
               segment: tuple[float, float] = (1.5, 3.0)) -> np.ndarray:
    """A smooth random trajectory (N, nq): minimum-jerk moves between random workspace waypoints."""
    n = int(round(duration * rate))
    t = np.arange(n) / rate
    knots_t = [0.0]
    while knots_t[-1] < duration:
        knots_t.append(knots_t[-1] + rng.uniform(*segment))
    knots = _sample_coords(robot, len(knots_t), rng)
    kt = np.asarray(knots_t)
    idx = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    s = (t - kt[idx]) / (kt[idx + 1] - kt[idx])
    s = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    coords = knots[idx] + s[:, None] * (knots[idx + 1] - knots[idx])
    return np.array([_coords_to_alpha(robot, c) for c in coords])


def write_synthetic_session(path: str | Path, robot: Robot, duration: float = 120.0, rate: float = 50.0,
                            seed: int = 0, setpoint: float = 2.0, force_noise: float = 0.45,
                            joint_noise: bool = True, paths=None,
                            l0: float = 0.35) -> dict:  # type: ignore[no-untyped-def]
    """Write a session/1 file; returns the ground truth (t, alpha_true, lengths, force) as a dict."""
    from msk.io.session import SessionWriter

    rng = np.random.default_rng(seed)
    alpha = trajectory(robot, duration, rate, rng)
    paths = paths if paths is not None else exact_paths(robot)
    lengths = lengths_along(paths, alpha)
    n, m = lengths.shape
    # force-control error: a low-passed noise around the setpoint, with short excursions out of the band
    e = rng.normal(size=(n, m))
    f = np.empty_like(e)
    acc = np.zeros(m)
    a_lp = 0.8
    for i in range(n):
        acc = a_lp * acc + np.sqrt(1 - a_lp ** 2) * e[i]
        f[i] = acc
    f = setpoint + force_noise * f
    bursts = rng.uniform(size=(n, m)) < 0.002
    f += np.convolve(bursts.ravel(), np.ones(10), "same").reshape(n, m) * rng.uniform(1.5, 4.0, size=(n, m))
    f = np.maximum(f, 0.05)
    theta = np.empty_like(lengths)
    for k, mu in enumerate(robot.muscles):
        theta[:, k] = (l0 - lengths[:, k] + mu.spring.expansion(f[:, k])) / mu.spindle_radius
    meas = alpha.copy()
    if joint_noise:
        for j in robot.skeleton.joints:
            sd = robot.sensors.joints.get(j.name)
            if sd is None or sd.noise == 0:
                continue
            for i in range(n):
                dv = np.zeros(robot.skeleton.nv)
                dv[j.idx_v:j.idx_v + j.nv] = rng.normal(scale=sd.noise, size=j.nv)
                meas[i] = robot.skeleton.integrate(meas[i], dv)
        meas = np.array([robot.skeleton.normalize(a) for a in meas])
    fmeas = f + rng.normal(scale=robot.sensors.force_noise, size=f.shape)

    # synthetic data needs no crash safety: one journal flush per row group, not one per 0.5 s
    w = SessionWriter(path, robot, rate, setpoint, "sim", with_current=False, rows_per_group=5000,
                      flush_every=float("inf"))
    try:
        for i in range(n):
            w.write(i / rate, meas[i], theta[i], fmeas[i])
    finally:
        w.close()
    return {"t": np.arange(n) / rate, "alpha": alpha, "lengths": lengths, "force": f}


# ---- a random fitted-model stand-in ---------------------------------------------------------------------
def random_polynomial_base(robot, rng, layout, degree, decay=False):  # type: ignore[no-untyped-def]
    """A random chart (reference quaternions), the total-degree monomials of ``degree`` and random
    coefficients, every muscle's restricted to the joints it spans (``decay``: damped by 1 + degree);
    returns (fmap, exponents, coef, input mask (m x n_inputs), span (m x nv))."""
    from msk.fit.basis import total_degree_exponents
    from msk.fit.features import FeatureMap

    sk = robot.skeleton
    refs = [quat.normalize(np.array([1.0, *rng.normal(scale=0.2, size=3)])) for j in layout if j.is_spherical]
    fmap = FeatureMap(layout, sk.nq, sk.nv, np.array(refs).reshape(-1, 4))
    m = len(robot.muscles)
    E = total_degree_exponents(fmap.n_chart, degree)
    coef = np.zeros((m, len(E)))
    fmask = np.zeros((m, fmap.n_inputs), bool)
    span = np.zeros((m, sk.nv), bool)
    for i, mu in enumerate(robot.muscles):
        cvars = np.zeros(fmap.n_chart, bool)
        for jn in mu.joints:
            j = fmap.joint(jn)
            cvars[j.idx_c:j.idx_c + j.n_c] = True
            fmask[i, fmap.input_columns(jn)] = True
            span[i, j.idx_v:j.idx_v + j.n_v] = True
        ok = np.all((E == 0) | cvars[None, :], axis=1)
        c = rng.normal(scale=0.01, size=ok.sum())
        coef[i, ok] = c / (1.0 + E[ok].sum(axis=1)) if decay else c
    return fmap, E, coef, fmask, span


def random_model(robot, rng, hidden=8, layers=2, activation="tanh", domain_alphas=None,  # type: ignore[no-untyped-def]
                 float32_hidden=False):
    """A model with random polynomial and MLP parts that respects every muscle's joints (``float32_hidden``:
    the hidden layers' weights float32 numbers, as msk's training exports them)."""
    from msk.fit.fitting import _domain_grids, joint_layout
    from msk.fit.mlp_stack import MLPStack
    from msk.fit.model import MuscleModel
    sk = robot.skeleton
    layout = joint_layout(robot)
    fmap, E, coef, fmask, span = random_polynomial_base(robot, rng, layout, 3)
    m = len(robot.muscles)
    W = [rng.normal(size=(fmap.n_inputs, m, hidden)) * fmask.T[:, :, None]]
    b = [rng.normal(size=(m, hidden))]
    for _ in range(layers - 1):
        Wh = rng.normal(size=(m, hidden, hidden)) / np.sqrt(hidden)
        W.append(Wh.astype(np.float32).astype(np.float64) if float32_hidden else Wh)
        b.append(rng.normal(size=(m, hidden)))
    W.append(rng.normal(scale=0.003, size=(m, hidden, 1)))
    b.append(rng.normal(size=(m, 1)))
    stack = MLPStack(W, b, np.arange(m)[:, None], activation)
    domains = []
    if domain_alphas is not None:
        C = fmap.chart(domain_alphas)
        groups = {tuple(mu.joints): [] for mu in robot.muscles}
        domains = _domain_grids(fmap, C, groups, np.ones(len(C), bool))
    return MuscleModel(robot.name, robot.muscle_names, ["mlp"] * m, layout, sk.nq, sk.nv, fmap.ref_quats,
                       rng.normal(size=m), np.zeros(fmap.n_chart), np.full(fmap.n_chart, 0.8), E, coef, [stack],
                       span, domains)


def manifold_fd(model, skeleton, alpha, h=1e-6):  # type: ignore[no-untyped-def]
    """Central differences of ``model.lengths`` along the skeleton's velocity directions (m, nv)."""
    cols = []
    for k in range(skeleton.nv):
        e = np.zeros(skeleton.nv)
        e[k] = h
        cols.append((model.lengths(skeleton.integrate(alpha, e)) - model.lengths(skeleton.integrate(alpha, -e)))
                    / (2 * h))
    return np.array(cols).T
