"""PNG plots of a fit: fitted against measured lengths along the recording, and Jacobian sweeps
(Fig. 4.7: lengths and Jacobian over a revolute joint's range; Fig. 4.8: the Jacobian of a spherical joint's
muscles for sweeps about each of its axes).  matplotlib with the Agg backend, imported only here.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from msk.fit.fitting import FitResult

Array = NDArray[np.float64]


def _plt():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def base_pose(result: FitResult) -> Array:
    """The pose the sweeps start from: each spherical joint at its reference orientation, each 1-dof joint
    at the median of its samples (Pinocchio ``alpha``)."""
    from msk.model import quaternion as quat

    mm = result.model
    a = np.median(result.data.alpha, axis=0)
    s = 0
    for j in mm.joints:
        if j.is_spherical:
            a[j.idx_q:j.idx_q + 4] = quat.to_pinocchio(mm.ref_quats[s])
            s += 1
    return a


def sweep(result: FitResult, joint: str, axis: int, angles: Array) -> Array:
    """Configurations (len(angles), nq) sweeping ``joint`` from :func:`base_pose`: a 1-dof joint to each
    angle [rad]; a spherical joint rotated by each angle about its local ``axis`` (0, 1, 2 = x, y, z)."""
    from msk.model import quaternion as quat

    mm = result.model
    a0 = base_pose(result)
    j = next(jj for jj in mm.joints if jj.name == joint)
    out = np.repeat(a0[None, :], len(angles), axis=0)
    if j.is_spherical:
        q0 = quat.to_thesis(a0[j.idx_q:j.idx_q + 4])
        e = np.eye(3)[axis]
        for k, th in enumerate(angles):
            q = quat.product(q0, quat.from_axis_angle(e, th))
            out[k, j.idx_q:j.idx_q + 4] = quat.to_pinocchio(quat.hemisphere(q))
    else:
        out[:, j.idx_q] = angles
    return out


def plot_lengths(result: FitResult, path: Path, max_points: int = 6000) -> None:
    """Fitted against measured lengths along the recording (left), and a close-up of one validation
    block (right); validation blocks shaded."""
    plt = _plt()
    d, mm = result.data, result.model
    m = mm.m
    # a running time axis over the sessions
    t = d.t.astype(float).copy()
    for k in range(1, d.n_sessions):
        prev = t[d.session == k - 1]
        t[d.session == k] += (prev.max() if prev.size else 0.0) + 1.0 - t[d.session == k].min()
    offsets = (result.session_offsets - result.session_offsets[0])[d.session]
    pred = mm.lengths_batch(d.alpha, check_domain=False) + offsets
    step = max(1, d.n // max_points)
    val_idx = np.flatnonzero(d.val_rows)
    if val_idx.size:
        v0 = val_idx[0]
        run_end = v0 + int(np.argmax(~d.val_rows[v0:])) if not d.val_rows[v0:].all() else d.n
        zoom = slice(max(0, v0 - 250), min(d.n, run_end + 250))
    else:
        zoom = slice(0, min(d.n, 1000))
    fig, axes = plt.subplots(m, 2, figsize=(14, 1.7 * m + 1), sharex="col", squeeze=False,
                             gridspec_kw={"width_ratios": [3, 1]})
    vr = d.val_rows.astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], vr, [0]])))
    spans = list(zip(edges[0::2], edges[1::2], strict=True))
    for i in range(m):
        mean = float(np.mean(d.length[d.in_band[:, i], i])) if d.in_band[:, i].any() else 0.0
        for c, sl in enumerate((slice(None, None, step), zoom)):
            ax = axes[i, c]
            tt, yy = t[sl], d.length[sl, i]
            band = d.in_band[sl, i]
            ax.plot(tt[band], (yy[band] - mean) * 1e3, ".", ms=1.2, color="0.55", label="measured")
            ax.plot(t[sl], (pred[sl, i] - mean) * 1e3, "-", lw=0.8, color="C0", label="fitted")
            lo_t, hi_t = t[sl][0], t[sl][-1]
            for a, b in spans:
                if t[b - 1] >= lo_t and t[a] <= hi_t:
                    ax.axvspan(max(t[a], lo_t), min(t[b - 1], hi_t), color="C1", alpha=0.08, lw=0)
            if c == 0:
                ax.set_ylabel(f"{mm.muscle_names[i]}\n[mm]", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(loc="upper right", fontsize=7, markerscale=6)
    axes[0, 0].set_title("muscle length - mean, along the recording (validation blocks shaded)", fontsize=9)
    axes[0, 1].set_title("close-up of a validation block", fontsize=9)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_revolute(result: FitResult, joint: str, path: Path) -> None:
    """Fig. 4.7: lengths (with the samples of single-joint muscles) and the Jacobian column of ``joint``
    over its sampled range, for every muscle spanning it."""
    plt = _plt()
    mm, d = result.model, result.data
    j = next(jj for jj in mm.joints if jj.name == joint)
    rows = [i for i in range(mm.m) if mm.span[i, j.idx_v]]
    q = d.alpha[:, j.idx_q]
    angles = np.linspace(q.min(), q.max(), 200)
    A = sweep(result, joint, 0, angles)
    L = mm.jacobian_batch(A, check_domain=False)
    lens = mm.lengths_batch(A, check_domain=False)
    inside = np.asarray(mm.in_domain(A))
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for c, i in enumerate(rows):
        col = f"C{c % 10}"
        name = mm.muscle_names[i]
        ref = float(np.mean(lens[:, i]))
        if result.model.span[i].sum() == 1:       # only this joint: the samples belong on the curve
            band = d.in_band[:, i]
            off = (result.session_offsets - result.session_offsets[0])[d.session]
            y = d.length[band, i] - off[band, i]
            stepk = max(1, band.sum() // 3000)
            ax[0].plot(q[band][::stepk], (y[::stepk] - ref) * 1e3, ".", ms=1, color=col, alpha=0.3)
        ax[0].plot(angles, (lens[:, i] - ref) * 1e3, "-", color=col, label=name)
        ax[1].plot(angles, np.where(inside, L[:, i, j.idx_v], np.nan) * 1e3, "-", color=col, label=name)
        ax[1].plot(angles, np.where(inside, np.nan, L[:, i, j.idx_v]) * 1e3, ":", color=col)
    ax[0].set_xlabel(f"{joint} [rad]")
    ax[0].set_ylabel("length - mean [mm]")
    ax[0].set_title(f"(a) muscle lengths over {joint}", fontsize=9)
    ax[1].set_xlabel(f"{joint} [rad]")
    ax[1].set_ylabel("L [mm/rad]")
    ax[1].set_title(f"(b) muscle Jacobian column {joint} (other joints at the base pose)", fontsize=9)
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_spherical(result: FitResult, joint: str, path: Path, reach: float = 1.2) -> None:
    """Fig. 4.8: for each muscle spanning the spherical ``joint``, its three Jacobian entries for sweeps
    about the joint's local x, y and z axes through the reference orientation (dotted: outside the
    sampled region)."""
    plt = _plt()
    mm = result.model
    j = next(jj for jj in mm.joints if jj.name == joint)
    rows = [i for i in range(mm.m) if mm.span[i, j.idx_v]]
    angles = np.linspace(-reach, reach, 121)
    fig, axes = plt.subplots(len(rows), 3, figsize=(12, 2.0 * len(rows) + 1), sharex=True, squeeze=False)
    for ax_k in range(3):
        A = sweep(result, joint, ax_k, angles)
        L = mm.jacobian_batch(A, check_domain=False)
        inside = np.asarray(mm.in_domain(A))
        for r, i in enumerate(rows):
            ax = axes[r, ax_k]
            for c in range(3):
                val = L[:, i, j.idx_v + c] * 1e3
                ax.plot(angles, np.where(inside, val, np.nan), "-", color=f"C{c}", label="xyz"[c])
                ax.plot(angles, np.where(inside, np.nan, val), ":", color=f"C{c}")
            ax.axhline(0, color="0.8", lw=0.5)
            ax.tick_params(labelsize=7)
            if ax_k == 0:
                ax.set_ylabel(f"{mm.muscle_names[i]}\n[mm/rad]", fontsize=8)
            if r == 0:
                ax.set_title(f"rotation about the {'xyz'[ax_k]} axis of {joint}", fontsize=9)
    axes[0, 0].legend(fontsize=7, title="L column", title_fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("angle from the reference orientation [rad]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_plots(result: FitResult, directory: Path) -> list[str]:
    """All plots into ``directory``; returns the file names."""
    files = []
    p = directory / "lengths.png"
    plot_lengths(result, p)
    files.append(p.name)
    for j in result.model.joints:
        if not result.model.span[:, j.idx_v].any():
            continue
        p = directory / f"jacobian_{j.name}.png"
        if j.is_spherical:
            plot_spherical(result, j.name, p)
        else:
            plot_revolute(result, j.name, p)
        files.append(p.name)
    return files
