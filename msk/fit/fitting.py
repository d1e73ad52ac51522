"""``fit_muscle_model``: sessions -> fitted muscle model, validation metrics, tendon controllability.

The orchestration of Section 4.3: the training data (:mod:`msk.fit.dataset`), one length model per muscle
built only from the joints it spans (``muscle.joints``), nothing robot-specific:

* a muscle on a single revolute (or prismatic) joint: a polynomial of the angle, degree chosen by
  validation (Eq. 4.61-4.62, :mod:`msk.fit.polynomial`);
* every other muscle (a spherical joint, several joints): a low-degree tensor polynomial of the chart
  coordinates as a smooth base plus an MLP on the hemisphere-normalised relative quaternion(s) and angles
  that fits what the base leaves (Section 4.3.3, :mod:`msk.fit.mlp`).  One network per muscle by default
  (``grouping="muscle"``); ``grouping="group"`` trains one network per set of spanned joints, the
  thesis' arrangement (docs/fit-jacobian.md compares the two).

The result holds the numpy-only :class:`~msk.fit.model.MuscleModel`, the validation metrics of Table 4.2,
the tendon-controllability check of Section 4.4 and the warnings a user must see.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import InputError
from msk.fit.basis import tensor_basis
from msk.fit.controllability import ControllabilityResult, tendon_controllability
from msk.fit.dataset import FitData, build_dataset, sensor_delays, shift_poses
from msk.fit.domain import DomainGrid
from msk.fit.features import FeatureMap, JointLayout
from msk.fit.metrics import LengthMetrics, length_metrics
from msk.fit.mlp import MLPSettings
from msk.fit.mlp_stack import MLPStack
from msk.fit.model import MuscleModel
from msk.fit.polynomial import fit_polynomial, fit_polynomial_by_validation, scale_to_unit
from msk.io.session import Session
from msk.model import quaternion as quat
from msk.model.robot import Robot

Array = NDArray[np.float64]
GROUPINGS = ("muscle", "group")
POSE_DELAYS = ("auto", "sensors", "none")
#: ``pose_delay="auto"`` considers declared sensor delays of at least this [s].
MIN_POSE_DELAY = 2e-3
#: A progress callback: (fraction done in [0, 1], what is being done).
Progress = Callable[[float, str], None]


@dataclass
class FitSettings:
    """Everything that decides a fit (stored in the artifact's metadata).

    Data: ``force_band`` [N] around the session's setpoint, ``val_fraction``, ``seed``, split ``block`` and
    ``guard`` [s], ``spring`` (``model``: add g^-1(f), ``none``: Eq. 4.60), ``min_samples`` per muscle,
    ``pose_delay``: compensate the age of the joint readings (``sensors``: robot.toml's sensor latency and
    half sample period, :func:`~msk.fit.dataset.sensor_delays`; ``auto``: those of at least 2 ms for the
    joints whose samples confirm them, :func:`estimate_pose_delays`; ``none``).
    Models: ``max_degree`` of the 1-D polynomials, ``base_degree`` of the polynomial base of the MLP
    muscles, ``grouping`` (``muscle`` or ``group``), ``ensemble`` networks averaged per muscle (or group),
    ``ensemble_multi_joint`` more of them for a muscle spanning several joints (its input has more
    dimensions and its networks disagree more), ``mlp`` (:class:`~msk.fit.mlp.MLPSettings`).
    Checks: a validation RMSE above ``poor_rmse`` [m] or an R^2 below ``poor_r2`` is a poor fit;
    ``controllability_poses`` covered poses are checked for tendon controllability.
    """

    force_band: float = 1.0
    val_fraction: float = 0.2
    seed: int = 0
    block: float = 10.0
    guard: float = 1.0
    spring: str = "model"
    pose_delay: str = "auto"
    min_samples: int = 200
    max_degree: int = 12
    base_degree: int = 3
    grouping: str = "muscle"
    ensemble: int = 2
    ensemble_multi_joint: int = 1
    mlp: MLPSettings = field(default_factory=MLPSettings)
    poor_rmse: float = 0.5e-3
    poor_r2: float = 0.99
    controllability_poses: int = 1000

    def validate(self) -> None:
        from msk.core import checks

        checks.positive(self.force_band, "--force-band")
        checks.in_range(self.val_fraction, "--val-fraction", 0.0, 0.9, lo_open=True, hi_open=True)
        checks.integer(self.seed, "--seed", lo=0)
        checks.positive(self.block, "--block")
        checks.nonneg(self.guard, "guard")
        checks.integer(self.ensemble, "--ensemble", lo=1)
        checks.positive(self.poor_rmse, "--max-rmse")
        if self.grouping not in GROUPINGS:
            raise InputError(f"unknown grouping {self.grouping!r}; valid: {', '.join(GROUPINGS)}")
        if self.pose_delay not in POSE_DELAYS:
            raise InputError(f"unknown pose delay mode {self.pose_delay!r}; valid: {', '.join(POSE_DELAYS)}")
        if self.max_degree < 1 or self.base_degree < 1:
            raise InputError("polynomial degrees must be at least 1")
        self.mlp.validate()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class MuscleFit:
    """Validation metrics of one muscle (Table 4.2) and what its model is."""

    name: str
    model: str                      # "polynomial" or "mlp"
    joints: list[str]
    n_train: int
    n_val: int
    rmse: float                     # [m]
    mae: float                      # [m]
    mse: float                      # [m^2]
    r2: float
    detail: str                     # e.g. "degree 3" or "2x32 tanh x2 + poly3" (layers x neurons, ensemble)
    degree: int | None = None
    train_rmse: float = float("nan")
    poor: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class FitResult:
    """What :func:`fit_muscle_model` found: the model, per-muscle metrics, controllability, warnings."""

    model: MuscleModel
    muscles: list[MuscleFit]
    settings: FitSettings
    controllability: ControllabilityResult
    data: FitData
    warnings: list[str]
    timings: dict[str, float]
    session_offsets: Array          # (n_sessions, m) [m]: measured length = model + offset of the session
    pose_delays: dict[str, float] = field(default_factory=dict)   # [s] compensated per joint

    @property
    def poor(self) -> list[str]:
        return [f.name for f in self.muscles if f.poor]

    @property
    def ok(self) -> bool:
        return not self.poor


# ---- helpers -----------------------------------------------------------------------------------------
def mean_quaternion(q: Array) -> Array:
    """Sign-invariant mean orientation of quaternions (N, 4), thesis order, w >= 0.

    scipy's ``Rotation.mean``: the principal eigenvector of ``sum q q^T`` (Markley's chordal L2 mean);
    scipy normalises the quaternions first.
    """
    return quat.from_rotations(quat.rotations(q).mean())


def joint_layout(robot: Robot) -> list[JointLayout]:
    out, f, c = [], 0, 0
    for j in robot.skeleton.joints:
        lay = JointLayout(j.name, j.kind, j.idx_q, j.idx_v, f, c)
        out.append(lay)
        f += lay.n_f
        c += lay.n_c
    return out


def _domain_grids(fmap: FeatureMap, C: Array, groups: dict[tuple[str, ...], list[int]],
                  rows: NDArray[np.bool_], min_count: int = 2) -> list[DomainGrid]:
    """One coverage grid per set of spanned joints, in that set's chart coordinates."""
    grids = []
    for joints in groups:
        vars_ = np.concatenate([np.arange(fmap.joint(j).idx_c, fmap.joint(j).idx_c + fmap.joint(j).n_c)
                                for j in sorted(joints, key=lambda n: fmap.joint(n).idx_c)])
        X = C[rows][:, vars_]
        D = len(vars_)
        bins = int(np.clip(round((len(X) / 25.0) ** (1.0 / D)), 3, 24))
        lo, hi = X.min(axis=0), X.max(axis=0)
        cell = np.maximum((hi - lo) / bins, 1e-9)
        pad = 2
        lower = lo - pad * cell
        shape = np.full(D, bins + 2 * pad, dtype=np.int64)
        idx = np.clip(np.floor((X - lower) / cell).astype(np.int64), 0, shape - 1)
        cells, counts = np.unique(idx, axis=0, return_counts=True)
        occ = cells[counts >= min_count]
        strides = np.concatenate([np.cumprod(shape[::-1])[::-1][1:], [1]]).astype(np.int64)

        def dilate(c: NDArray[np.int64], r: int, D: int = D, shape: NDArray[np.int64] = shape,
                   strides: NDArray[np.int64] = strides) -> NDArray[np.int64]:
            offs = np.array(np.meshgrid(*[np.arange(-r, r + 1)] * D, indexing="ij")).reshape(D, -1).T
            allc = (c[:, None, :] + offs[None, :, :]).reshape(-1, D)
            ok = np.all((allc >= 0) & (allc < shape), axis=1)
            return np.unique(allc[ok] @ strides)

        grids.append(DomainGrid(name="+".join(joints), vars=vars_.astype(np.int64), lower=lower, cell=cell,
                                shape=shape, inside=dilate(occ, 1), near=dilate(occ, 2)))
    return grids


def _shift_sessions(data: FitData, robot: Robot, delays: dict[str, float]) -> Array:
    out = data.alpha.copy()
    for k in range(data.n_sessions):
        rows = np.flatnonzero(data.session == k)
        out[rows] = shift_poses(data.t[rows], data.alpha[rows], robot, delays)
    return out


def _pose_delays(data: FitData, robot: Robot, mode: str) -> dict[str, float]:
    """The pose delays to compensate: robot.toml's sensor delays (``sensors``), none (``none``), or
    (``auto``) those the samples confirm (see :func:`estimate_pose_delays`)."""
    if mode == "none":
        return {}
    declared = {k: v for k, v in sensor_delays(robot).items() if v > 0.0}
    if mode == "sensors":
        return declared
    # below 2 ms a delay is negligible (0.05 mm at 1 rad/s and a 25 mm/rad lever arm) and below what
    # the samples resolve
    declared = {k: v for k, v in declared.items() if v >= MIN_POSE_DELAY}
    if not declared:
        return {}
    est = estimate_pose_delays(data, robot, list(declared))
    return {k: v for k, v in declared.items() if est.get(k, 0.0) > 0.5 * v}


def estimate_pose_delays(data: FitData, robot: Robot, joints: list[str]) -> dict[str, float]:
    """Least-squares estimate of how much older than the length samples the readings of ``joints`` are [s].

    A pose reading ``tau`` old makes the measured length ``l(q(t)) ~ l(q_meas) + tau dl/dt``: the residual
    of a quick polynomial fit of every muscle (degree 3 in the chart of the joints it spans, on the training
    samples) is regressed on each joint's share of ``dl/dt`` (the polynomial's gradient times the chart
    velocities, finite differences along the recording), pooled over the muscles.
    """
    layout = joint_layout(robot)
    sk = robot.skeleton
    refs = [mean_quaternion(quat.to_thesis(data.alpha[:, j.idx_q:j.idx_q + 4]))
            for j in layout if j.is_spherical]
    fmap = FeatureMap(layout, sk.nq, sk.nv, np.array(refs).reshape(-1, 4))
    C = fmap.chart(data.alpha)
    lo, hi = C.min(axis=0), C.max(axis=0)
    center, scale = scale_to_unit(C, lo - 0.02 * (hi - lo), hi + 0.02 * (hi - lo))
    Z = (C - center) / scale
    Zdot = np.zeros_like(Z)
    for k in range(data.n_sessions):
        rows = np.flatnonzero(data.session == k)
        if len(rows) > 2:
            Zdot[rows] = np.gradient(Z[rows], data.t[rows], axis=0)
    ok = np.all(np.isfinite(Zdot), axis=1)
    cols = {j.name: np.arange(j.idx_c, j.idx_c + j.n_c) for j in layout}
    X_parts, r_parts = [], []
    for i, mu in enumerate(robot.muscles):
        vars_ = np.concatenate([cols[jn] for jn in mu.joints])
        tr = data.train[:, i] & ok & (np.arange(data.n) % 3 == 0)         # every third sample is plenty
        if tr.sum() < 50:
            continue
        pf = fit_polynomial(Z[:, vars_], data.length[:, i], tr, data.session, data.n_sessions, 3)
        _, dB = tensor_basis(Z[tr][:, vars_], pf.exponents, derivative=True)
        assert dB is not None
        grad = np.einsum("ntj,t->nj", dB, pf.coef)                    # dp/dz (n, n_vars)
        X = np.zeros((int(tr.sum()), len(joints)))
        for k, jn in enumerate(joints):
            sel = np.flatnonzero(np.isin(vars_, cols[jn]))
            if sel.size:
                X[:, k] = (grad[:, sel] * Zdot[tr][:, vars_[sel]]).sum(axis=1)
        X_parts.append(X)
        r_parts.append(data.length[tr, i] - pf.predict(Z[tr][:, vars_], data.session[tr]))
    if not X_parts:
        return {}
    X, r = np.vstack(X_parts), np.concatenate(r_parts)
    used = np.flatnonzero(np.abs(X).sum(axis=0) > 0)
    tau = np.zeros(len(joints))
    tau[used] = np.linalg.lstsq(X[:, used], r, rcond=None)[0]
    return {jn: float(v) for jn, v in zip(joints, tau, strict=True)}


#: Below this share of the workspace's cells covered by in-band samples, a poor fit is blamed on coverage.
MIN_COVERAGE = 0.15
#: Below this share of samples with every force in the band, a poor fit is blamed on the force band.
MIN_IN_BAND_SHARE = 0.10


def poor_fit_reason(data: FitData) -> str:
    """One line saying why the sessions give a poor model: the workspace coverage of their in-band samples
    (:class:`msk.model.workspace.Workspace` cells), their robot time, and the share of samples in the force
    band, with what to change."""
    from msk.model.workspace import Workspace

    ws = Workspace(data.robot)
    rows = np.flatnonzero(data.in_band.all(axis=1))
    cells = {ws.cell(data.alpha[k]) for k in rows}
    coverage = len(cells) / max(ws.n_cells, 1)
    duration = float(sum(np.ptp(data.t[data.session == k]) for k in range(data.n_sessions) if
                         np.any(data.session == k)))
    share = rows.size / max(data.n, 1)
    facts = (f"the sessions' in-band samples cover {100 * coverage:.1f}% of the {ws.n_cells} workspace cells in "
             f"{duration:.0f} s of robot time, {100 * share:.1f}% of the samples in the +-{data.force_band:g} N band")
    if coverage < MIN_COVERAGE:
        return (f"why: {facts}; record longer (msk collect --duration, e.g. {max(300, 2 * duration):.0f} s) or "
                "move the limb through more of the workspace")
    if share < MIN_IN_BAND_SHARE:
        return (f"why: {facts}; hold the forces better (a faster [collect] force_omega, a slower hand) or widen "
                "--force-band")
    return f"why: {facts}; coverage and band look sufficient: check the sensors' noise and the robot's routing"


# ---- the fit -----------------------------------------------------------------------------------------
def fit_muscle_model(sessions: list[Session], robot: Robot, settings: FitSettings | None = None,
                     progress: Progress | None = None) -> FitResult:
    """Fit lengths l(alpha) and the muscle Jacobian of ``robot`` from sampling ``sessions`` (Section 4.3).

    ``sessions`` as returned by :func:`msk.io.session.read_session`; ``progress(fraction, text)`` is
    called as the fit advances.  Raises :class:`~msk.core.errors.DataFileError` for data that cannot be fitted
    (too few samples in the force band).  A poor fit is not an error: see :attr:`FitResult.poor`.
    """
    settings = settings or FitSettings()
    settings.validate()
    report = progress or (lambda f, s: None)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    report(0.0, "preparing samples")
    t0 = time.perf_counter()
    data = build_dataset(sessions, robot, settings.force_band, settings.val_fraction, settings.seed,
                         settings.block, settings.guard, settings.spring, settings.min_samples)
    timings["samples"] = time.perf_counter() - t0
    warn: list[str] = []
    t0 = time.perf_counter()
    delays = _pose_delays(data, robot, settings.pose_delay)
    if delays:
        data = replace(data, alpha=_shift_sessions(data, robot, delays))
    timings["pose_delay"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    layout = joint_layout(robot)
    sk = robot.skeleton
    any_train = data.train.any(axis=1)
    refs = [mean_quaternion(quat.to_thesis(data.alpha[any_train, j.idx_q:j.idx_q + 4]))
            for j in layout if j.is_spherical]
    fmap = FeatureMap(layout, sk.nq, sk.nv, np.array(refs).reshape(-1, 4))
    F = fmap.features(data.alpha)
    C = F[:, fmap.chart_from_f]
    for j in layout:
        if j.is_spherical:
            wmin = float(F[any_train, j.idx_f].min())
            if wmin < 0.3:
                warn.append(f"joint {j.name}: the samples reach rotations of {2 * np.degrees(np.arccos(wmin)):.0f}"
                            " degrees from their mean orientation; near 180 degrees the hemisphere-normalised "
                            "quaternion input is discontinuous and the model is unreliable there")
    lo = C[any_train].min(axis=0)
    hi = C[any_train].max(axis=0)
    span = hi - lo
    center, scale = scale_to_unit(C, lo - 0.02 * span, hi + 0.02 * span)
    Z = (C - center) / scale
    timings["features"] = time.perf_counter() - t0

    m = len(robot.muscles)
    groups: dict[tuple[str, ...], list[int]] = {}
    for i, mu in enumerate(robot.muscles):
        key = tuple(sorted(mu.joints, key=lambda n: fmap.joint(n).idx_f))
        groups.setdefault(key, []).append(i)

    def vars_of(joints: tuple[str, ...]) -> NDArray[np.int64]:
        return np.concatenate([np.arange(fmap.joint(j).idx_c, fmap.joint(j).idx_c + fmap.joint(j).n_c)
                               for j in joints])

    kinds: list[str] = [""] * m
    poly_terms: dict[int, tuple[NDArray[np.int64], NDArray[np.int64], Array]] = {}  # i -> (vars, E, coef)
    offsets = np.zeros((data.n_sessions, m))
    degrees: dict[int, int] = {}
    residual = np.zeros_like(data.length)
    report(0.05, "polynomials")
    t0 = time.perf_counter()
    for joints, members in groups.items():
        vars_ = vars_of(joints)
        single_dof = len(joints) == 1 and not fmap.joint(joints[0]).is_spherical
        for i in members:
            y = data.length[:, i]
            if single_dof:
                pf = fit_polynomial_by_validation(Z[:, vars_], y, data.train[:, i], data.val[:, i],
                                                  data.session, data.n_sessions, settings.max_degree)
                kinds[i] = "polynomial"
            else:
                pf = fit_polynomial(Z[:, vars_], y, data.train[:, i], data.session, data.n_sessions,
                                    settings.base_degree)
                kinds[i] = "mlp"
            degrees[i] = pf.degree
            poly_terms[i] = (vars_, pf.exponents, pf.coef)
            offsets[:, i] = pf.session_offsets
            residual[:, i] = y - pf.predict(Z[:, vars_], data.session)
    timings["polynomials"] = time.perf_counter() - t0

    # ---- MLPs on what the polynomial base leaves ----
    mlp_muscles = [i for i in range(m) if kinds[i] == "mlp"]
    stacks: list[MLPStack] = []
    t0 = time.perf_counter()
    if mlp_muscles:
        from msk.fit.mlp import train_mlp_stack

        ens = max(1, int(settings.ensemble))
        extra = max(0, int(settings.ensemble_multi_joint))

        def members_of(i: int) -> int:          # ensemble size of a muscle: more for several joints
            return ens + (extra if len(robot.muscles[i].joints) > 1 else 0)
        if settings.grouping == "muscle":
            nets = [[i] for i in mlp_muscles for _ in range(members_of(i))]
        else:
            nets = [net for members in groups.values()
                    for net in [[i for i in members if kinds[i] == "mlp"]] if net
                    for _ in range(members_of(net[0]))]
        E_in, _ = fmap.inputs(F)
        G, o = len(nets), max(len(n) for n in nets)
        N = data.n
        targets = np.zeros((N, G, o))
        tr = np.zeros((N, G, o), dtype=bool)
        va = np.zeros((N, G, o), dtype=bool)
        fmask = np.zeros((G, fmap.n_inputs), dtype=bool)
        tscale = np.ones((G, o))
        for g, net in enumerate(nets):
            for jn in robot.muscles[net[0]].joints:
                fmask[g, fmap.input_columns(jn)] = True
            for k, i in enumerate(net):
                targets[:, g, k] = residual[:, i]
                tr[:, g, k] = data.train[:, i]
                va[:, g, k] = data.val[:, i]
                r = residual[data.train[:, i], i]
                tscale[g, k] = max(float(r.std()), 0.25e-3)
        res = train_mlp_stack(E_in, targets, tr, va, fmask, settings.mlp, tscale,
                              progress=lambda f: report(0.1 + 0.75 * f, "training MLPs"))
        # an ensemble's members each add 1/(its size) of their output
        size = np.array([members_of(net[0]) for net in nets], dtype=float)
        res.weights[-1] /= size[:, None, None]
        res.biases[-1] /= size[:, None]
        rows = np.array([net + [net[0]] * (o - len(net)) for net in nets], dtype=np.int64)
        if settings.grouping == "muscle":
            stacks = [MLPStack(res.weights, res.biases, rows, settings.mlp.activation)]
        else:
            for g, net in enumerate(nets):
                k = len(net)
                W = [res.weights[0][:, g:g + 1, :]] + [w[g:g + 1] for w in res.weights[1:-1]] \
                    + [res.weights[-1][g:g + 1, :, :k]]
                b = [res.biases[0][g:g + 1]] + [x[g:g + 1] for x in res.biases[1:-1]] \
                    + [res.biases[-1][g:g + 1, :k]]
                stacks.append(MLPStack(W, b, rows[g:g + 1, :k], settings.mlp.activation))
        timings["mlp"] = res.seconds
    timings["mlp_wall"] = time.perf_counter() - t0

    # ---- assemble the model ----
    report(0.86, "assembling the model")
    n_chart = fmap.n_chart
    table: dict[tuple[int, ...], int] = {}
    entries: list[tuple[int, int, float]] = []
    for i, (vars_, E, coef) in poly_terms.items():
        for e, c in zip(E, coef, strict=True):
            full = np.zeros(n_chart, dtype=np.int64)
            full[vars_] = e
            key = tuple(int(x) for x in full)
            if key not in table:
                table[key] = len(table)
            entries.append((i, table[key], float(c)))
    exps = np.array(sorted(table, key=lambda k: table[k]), dtype=np.int64).reshape(len(table), n_chart)
    coef = np.zeros((m, len(table)))
    for i, t, c in entries:
        coef[i, t] += c
    span_mask = np.zeros((m, sk.nv), dtype=bool)
    for i, mu in enumerate(robot.muscles):
        for jn in mu.joints:
            j = fmap.joint(jn)
            span_mask[i, j.idx_v:j.idx_v + j.n_v] = True
    domains = _domain_grids(fmap, C, groups, any_train)
    model = MuscleModel(robot_name=robot.name, muscle_names=robot.muscle_names, muscle_kinds=kinds,
                        joints=layout, nq=sk.nq, nv=sk.nv, ref_quats=fmap.ref_quats, offset=offsets[0].copy(),
                        poly_center=center, poly_scale=scale, poly_exponents=exps, poly_coef=coef, mlps=stacks,
                        span=span_mask, domains=domains)

    # ---- metrics (Table 4.2) ----
    report(0.88, "validation metrics")
    t0 = time.perf_counter()
    pred = model.lengths_batch(data.alpha, check_domain=False) + (offsets - offsets[0])[data.session]
    fits: list[MuscleFit] = []
    for i, mu in enumerate(robot.muscles):
        mv = data.val[:, i]
        lm: LengthMetrics = length_metrics(data.length[mv, i], pred[mv, i])
        mt = data.train[:, i]
        tr_rmse = float(np.sqrt(np.mean((data.length[mt, i] - pred[mt, i]) ** 2)))
        if kinds[i] == "polynomial":
            detail = f"degree {degrees[i]}"
        else:
            mset = settings.mlp
            k_ens = max(1, settings.ensemble) + (max(0, settings.ensemble_multi_joint)
                                                 if len(mu.joints) > 1 else 0)
            ens = f" x{k_ens}" if k_ens > 1 else ""
            detail = f"{mset.layers}x{mset.hidden} {mset.activation}{ens} + poly{degrees[i]}"
        poor = bool(lm.rmse > settings.poor_rmse or lm.r2 < settings.poor_r2)
        fits.append(MuscleFit(mu.name, kinds[i], list(mu.joints), int(mt.sum()), int(mv.sum()), lm.rmse,
                              lm.mae, lm.mse, lm.r2, detail, degrees[i], tr_rmse, poor))
        if poor:
            warn.append(f"muscle {mu.name}: POOR FIT, validation RMSE {lm.rmse * 1e3:.3f} mm, R^2 {lm.r2:.5f} "
                        f"(limits {settings.poor_rmse * 1e3:.3g} mm, {settings.poor_r2})")
    if any(f.poor for f in fits):
        warn.append(poor_fit_reason(data))
    timings["metrics"] = time.perf_counter() - t0

    # ---- tendon controllability (Section 4.4) over covered poses ----
    report(0.92, "tendon controllability")
    t0 = time.perf_counter()
    rows = np.flatnonzero(any_train)
    k = min(settings.controllability_poses, len(rows))
    pick = rows[np.linspace(0, len(rows) - 1, k).astype(int)] if k else rows
    ctrl = tendon_controllability(model.jacobian_batch(data.alpha[pick], check_domain=False), data.alpha[pick])
    timings["controllability"] = time.perf_counter() - t0
    if ctrl.share_uncontrollable > 0:
        warn.append(f"tendon controllability: {ctrl.share_uncontrollable:.1%} of {ctrl.n_poses} covered poses "
                    "are not tendon controllable (Section 4.4)")
    timings["total"] = time.perf_counter() - t_start
    report(1.0, "done")
    model.metadata = {"settings": settings.to_dict()}
    return FitResult(model=model, muscles=fits, settings=settings, controllability=ctrl, data=data,
                     warnings=warn, timings=timings, session_offsets=offsets, pose_delays=delays)
