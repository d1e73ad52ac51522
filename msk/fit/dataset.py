"""Training data for the muscle model: sessions -> measured lengths, force band, blocked train/validation split.

Section 4.3.2: samples are recorded under force control; only samples whose force lies within a band
around the setpoint are kept, so that the elastic element's expansion is (nearly) constant, and the
muscle length follows from the spindle angle (Eq. 4.60).  msk also adds the expansion ``g^-1(f)`` of the
robot.toml spring (Eq. 4.48: ``l = l0 - R_S theta + f/K``), which removes the length error of the force
controller's tracking error inside the band (``spring="model"``, the default; ``"none"`` is Eq. 4.60).

Validation samples must not be neighbours of training samples: along one continuous recording two samples
20 ms apart are nearly the same pose, so a random split would validate on the training set.  The split is
by blocks of time (``block`` seconds): in every run of about ``1 / val_fraction`` consecutive blocks one
block (chosen at random) is validation, and ``guard`` seconds on both sides of every boundary between a
training and a validation block are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Slerp

from msk.core.errors import DataFileError, InputError
from msk.io.session import Session, read_session
from msk.model import quaternion as quat
from msk.model.robot import Robot

Array = NDArray[np.float64]
SPRING_MODES = ("model", "none")


@dataclass
class FitData:
    """Samples of one or more sessions, concatenated, with per-muscle masks.

    ``length[:, i]`` is the measured length of muscle i up to a constant [m] (Eq. 4.48/4.60);
    ``in_band``, ``train`` and ``val`` are (N, m) masks (train/val exclude out-of-band samples and guard
    gaps); ``session`` (N,) indexes ``paths``; ``t`` is each session's own time [s].
    """

    robot: Robot
    paths: list[Path]
    t: Array
    session: NDArray[np.int64]
    alpha: Array
    length: Array
    force: Array
    setpoints: Array          # (n_sessions,) [N]
    in_band: NDArray[np.bool_]
    train: NDArray[np.bool_]
    val: NDArray[np.bool_]
    val_rows: NDArray[np.bool_]   # (N,) rows in validation blocks (before the force band)
    guard_rows: NDArray[np.bool_]  # (N,) rows dropped next to a block boundary
    force_band: float
    spring: str

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_sessions(self) -> int:
        return len(self.paths)

    def n_train(self, i: int) -> int:
        return int(self.train[:, i].sum())

    def n_val(self, i: int) -> int:
        return int(self.val[:, i].sum())


def load_sessions(paths: list[str | Path], robot: Robot) -> list[Session]:
    """Read and validate session/1 files (DataFileError names the file and the problem)."""
    if not paths:
        raise InputError("no session files given")
    seen: dict[Path, str] = {}
    for p in paths:
        key = Path(p).resolve()
        if key in seen:
            raise InputError(f"session {p} is given twice (as {seen[key]} too): its samples would count double")
        seen[key] = str(p)
    sessions = [read_session(p, robot) for p in paths]
    digests: dict[tuple, str] = {}
    for s in sessions:  # the same recording under two names (a copy) counts double too
        key = (len(s), float(s.t[0]) if len(s) else 0.0, float(s.t[-1]) if len(s) else 0.0,
               hash(s.theta.tobytes()))
        if len(s) and key in digests:
            raise InputError(f"sessions {digests[key]} and {s.path} hold the same samples: give each recording once")
        digests[key] = str(s.path)
    return sessions


def measured_lengths(session: Session, robot: Robot, spring: str = "model") -> Array:
    """Muscle lengths up to l0 [m] (N, m): ``-R_S theta + g^-1(f)`` (Eq. 4.48) or ``-R_S theta`` (Eq. 4.60)."""
    if spring not in SPRING_MODES:
        raise InputError(f"unknown spring mode {spring!r}; valid: {', '.join(SPRING_MODES)}")
    out = np.empty_like(session.theta)
    for i, mu in enumerate(robot.muscles):
        out[:, i] = -mu.spindle_radius * session.theta[:, i]
        if spring == "model":
            out[:, i] += mu.spring.expansion(session.force[:, i])
    return out


def sensor_delays(robot: Robot) -> dict[str, float]:
    """Mean age [s] of each joint's reading as the host records it: ``latency + 1 / (2 rate)`` of the
    joint's sensor in robot.toml ``[sensors]`` (a sample taken at ``rate`` and delivered ``latency`` later,
    read at a random phase: its age is uniform in ``[latency, latency + 1/rate)``).  Joints without a
    declared sensor are left out."""
    out = {}
    for j in robot.skeleton.joints:
        sd = robot.sensors.joints.get(j.name)
        if sd is not None and sd.rate > 0:
            out[j.name] = float(sd.latency + 0.5 / sd.rate)
    return out


def shift_poses(t: Array, alpha: Array, robot: Robot, delays: dict[str, float]) -> Array:
    """The configurations ``delays[joint]`` seconds later along the recording (N, nq): the pose each sample
    was taken at, when the joint readings are that much older than the spindle and force readings.

    Interpolates between neighbouring samples of each stretch of the recording (a jump back in time or a
    gap of more than 0.5 s starts a new stretch; the last samples of a stretch keep its end pose): linearly
    for a revolute or prismatic joint, along the shortest great arc for a spherical joint (scipy's
    ``Slerp``; the quaternions keep the sign of the stretch's first sample, as the recording's would if
    they were continuous).
    """
    out = np.array(alpha, dtype=float, copy=True)
    n = len(t)
    if n < 2 or not any(d != 0.0 for d in delays.values()):
        return out
    dt = np.diff(t)
    starts = np.concatenate([[0], np.flatnonzero((dt <= 0) | (dt > 0.5)) + 1, [n]])
    for j in robot.skeleton.joints:
        d = delays.get(j.name, 0.0)
        if d == 0.0:
            continue
        cols = slice(j.idx_q, j.idx_q + j.nq)
        for a, b in zip(starts[:-1], starts[1:], strict=True):
            if b - a < 2:
                continue
            ts, x = t[a:b], out[a:b, cols].copy()
            at = np.clip(ts + d, ts[0], ts[-1])
            if j.is_spherical:
                # Pinocchio order (x, y, z, w) in alpha; the thesis order at the quaternion module's boundary
                q = quat.to_thesis(x)
                flip = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))
                flip[flip == 0] = 1.0
                q[1:] *= np.cumprod(flip)[:, None]
                y = quat.to_thesis(Slerp(ts, quat.rotations(q))(at).as_quat())
                y *= np.where(np.einsum("ij,ij->i", y, q) < 0.0, -1.0, 1.0)[:, None]
                out[a:b, cols] = quat.to_pinocchio(y)
            else:
                out[a:b, cols] = np.column_stack([np.interp(at, ts, x[:, c]) for c in range(x.shape[1])])
    return out


def session_setpoint(session: Session) -> float:
    """The force setpoint of a session [N]: its ``msk.force_setpoint`` metadata, else the median force."""
    sp = session.force_setpoint
    if np.isfinite(sp) and sp > 0:
        return float(sp)
    return float(np.median(session.force))


def blocked_split(t: Array, val_fraction: float, block: float, guard: float,
                  rng: np.random.Generator) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Blocked split of one recording: (validation rows, guard rows), both (N,) boolean.

    ``t`` [s] must be non-decreasing within the recording; a jump backwards or a gap longer than ``block``
    starts a new block.  One block per stratum of ``1/val_fraction`` blocks is validation.
    """
    n = t.shape[0]
    if n == 0 or val_fraction <= 0:
        return np.zeros(n, bool), np.zeros(n, bool)
    # block index: time since start, restarted at jumps
    blk = np.zeros(n, dtype=np.int64)
    dt = np.diff(t)
    breaks = np.flatnonzero((dt < 0) | (dt > block)) + 1
    start = 0
    offset = 0
    for b in list(breaks) + [n]:
        seg = t[start:b]
        ib = np.floor((seg - seg[0]) / block).astype(np.int64)
        blk[start:b] = ib + offset
        offset = int(blk[b - 1]) + 1
        start = b
    nb = int(blk.max()) + 1
    n_val = max(1, int(round(val_fraction * nb)))
    n_val = min(n_val, max(nb - 1, 1))
    width = nb / n_val
    chosen = np.unique(np.minimum(np.floor((np.arange(n_val) + rng.uniform(size=n_val)) * width), nb - 1))
    is_val = np.isin(blk, chosen.astype(np.int64))
    guard_rows = np.zeros(n, dtype=bool)
    if guard > 0 and n > 1:
        pos = dt[dt > 0]
        g = int(np.ceil(guard / float(np.median(pos)))) if pos.size else 0
        for e in np.flatnonzero(is_val[1:] != is_val[:-1]):
            guard_rows[max(0, e + 1 - g):e + 1 + g] = True
    return is_val & ~guard_rows, guard_rows


def build_dataset(sessions: list[Session], robot: Robot, force_band: float = 1.0, val_fraction: float = 0.2,
                  seed: int = 0, block: float = 10.0, guard: float = 1.0, spring: str = "model",
                  min_samples: int = 200) -> FitData:
    """Concatenate sessions, apply the force band (Section 4.3.2) and the blocked split.

    Raises DataFileError (naming the file(s)) when a muscle keeps fewer than ``min_samples`` training
    samples in the force band, or fewer than 20 validation samples.
    """
    if not sessions:
        raise InputError("no session files given")
    from msk.core import checks

    checks.positive(force_band, "--force-band")
    checks.in_range(val_fraction, "--val-fraction", 0.0, 0.9, lo_open=True, hi_open=True)
    checks.integer(seed, "--seed", lo=0)
    checks.positive(block, "--block")
    checks.nonneg(guard, "guard")
    rng = np.random.default_rng(seed)
    parts: dict[str, list] = {k: [] for k in ("t", "s", "alpha", "length", "force", "band", "val", "guard")}
    setpoints = []
    for k, s in enumerate(sessions):
        if len(s) == 0:
            raise DataFileError(s.path, "the session holds no samples")
        sp = session_setpoint(s)
        setpoints.append(sp)
        band = np.abs(s.force - sp) <= force_band
        val, grd = blocked_split(s.t, val_fraction, block, guard, rng)
        parts["t"].append(s.t)
        parts["s"].append(np.full(len(s), k, dtype=np.int64))
        parts["alpha"].append(s.alpha)
        parts["length"].append(measured_lengths(s, robot, spring))
        parts["force"].append(s.force)
        parts["band"].append(band)
        parts["val"].append(val)
        parts["guard"].append(grd)
        if not band.any():
            raise DataFileError(s.path, f"no sample has a force within +-{force_band:g} N of the setpoint "
                                        f"{sp:g} N (forces span {s.force.min():.3g}..{s.force.max():.3g} N); "
                                        "check the setpoint or widen --force-band")
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    band = cat["band"]
    val_rows = cat["val"]
    guard_rows = cat["guard"]
    train = band & ~val_rows[:, None] & ~guard_rows[:, None]
    val = band & val_rows[:, None]
    where = ", ".join(str(s.path) for s in sessions)
    for i, mu in enumerate(robot.muscles):
        nt, nv = int(train[:, i].sum()), int(val[:, i].sum())
        if nt < min_samples or nv < 20:
            raise DataFileError(where, f"too few samples in the force band for muscle {mu.name}: {nt} for "
                                       f"training and {nv} for validation within +-{force_band:g} N of the "
                                       f"setpoint (need {min_samples} and 20); record a longer session or "
                                       "widen --force-band")
    return FitData(robot=robot, paths=[s.path for s in sessions], t=cat["t"], session=cat["s"],
                   alpha=cat["alpha"], length=cat["length"], force=cat["force"],
                   setpoints=np.asarray(setpoints), in_band=band, train=train, val=val, val_rows=val_rows,
                   guard_rows=guard_rows, force_band=force_band, spring=spring)
