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


def simulated(result: FitResult) -> bool:
    """Whether every session was recorded on the simulator (``msk.source = sim``), whose muscle geometry
    is the robot's: then the exact l(q) and L(q) are known (:class:`msk.model.path.MusclePaths`)."""
    from msk.core.errors import DataFileError
    from msk.io.parquet import read_metadata

    try:
        return bool(result.data.paths) and all(read_metadata(p).get("msk.source") == "sim"
                                               for p in result.data.paths)
    except DataFileError:
        return False


def exact_geometry(result: FitResult, alphas: Array) -> tuple[Array, Array] | None:
    """The exact muscle lengths (N, m) [m] and Jacobian (N, m, nv) [m/rad] of the robot's paths at
    ``alphas`` (Eq. 4.44-4.46, :class:`msk.model.path.MusclePaths`), in the model's muscle order; ``None``
    unless the sessions are simulated (:func:`simulated`)."""
    if not simulated(result):
        return None
    from msk.model.path import MusclePaths

    paths = MusclePaths(result.data.robot)
    order = [paths.names.index(n) for n in result.model.muscle_names]
    ls, Ls = [], []
    for a in alphas:
        l, L = paths.lengths_and_jacobian(a)
        ls.append(l[order])
        Ls.append(L[order])
    return np.asarray(ls), np.asarray(Ls)


def plot_lengths(result: FitResult, path: Path, max_points: int = 6000) -> None:
    """Fitted against measured lengths along the recording (left), the residual fitted - measured [mm]
    (centre, the panel that shows a misfit), and a close-up of one validation block (right); validation
    blocks shaded."""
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
    fig, axes = plt.subplots(m, 3, figsize=(16, 1.7 * m + 1.2), sharex="col", squeeze=False,
                             gridspec_kw={"width_ratios": [3, 2, 1]})
    vr = d.val_rows.astype(int)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], vr, [0]])))
    spans = list(zip(edges[0::2], edges[1::2], strict=True))
    for i in range(m):
        mean = float(np.mean(d.length[d.in_band[:, i], i])) if d.in_band[:, i].any() else 0.0
        full = slice(None, None, step)
        for c, sl in ((0, full), (2, zoom)):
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
        ax = axes[i, 1]  # the residual: where the fit misses, and by how much
        band = d.in_band[full, i]
        res = (pred[full, i] - d.length[full, i])[band] * 1e3
        for a, b in spans:
            ax.axvspan(t[a], t[b - 1], color="C1", alpha=0.08, lw=0)
        ax.plot(t[full][band], res, ".", ms=1.2, color="C3")
        ax.axhline(0.0, color="0.3", lw=0.6)
        val = d.val[:, i]
        rv = (pred[val, i] - d.length[val, i]) * 1e3
        if rv.size:
            ax.text(0.01, 0.95, f"validation RMSE {float(np.sqrt(np.mean(rv ** 2))):.3f} mm", fontsize=7,
                    transform=ax.transAxes, va="top")
        if res.size:
            lim = float(np.percentile(np.abs(res), 99.9)) * 1.2 or 1e-3
            ax.set_ylim(-lim, lim)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(loc="upper right", fontsize=7, markerscale=6)
    axes[0, 0].set_title("muscle length - mean, along the recording (validation blocks shaded)", fontsize=9)
    axes[0, 1].set_title("residual fitted - measured [mm]", fontsize=9)
    axes[0, 2].set_title("close-up of a validation block", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_revolute(result: FitResult, joint: str, path: Path) -> None:
    """Fig. 4.7: lengths (with the samples of single-joint muscles) and the Jacobian column of ``joint``
    over its sampled range, for every muscle spanning it; dotted where the pose is outside the sampled
    region; the exact l(q), L(q) of the robot's paths dashed in black when the sessions are simulated."""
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
    exact = exact_geometry(result, A)
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.4))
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
        ax[0].plot(angles, (np.where(inside, lens[:, i], np.nan) - ref) * 1e3, "-", color=col, label=name)
        ax[0].plot(angles, (np.where(inside, np.nan, lens[:, i]) - ref) * 1e3, ":", color=col)
        ax[1].plot(angles, np.where(inside, L[:, i, j.idx_v], np.nan) * 1e3, "-", color=col, label=name)
        ax[1].plot(angles, np.where(inside, np.nan, L[:, i, j.idx_v]) * 1e3, ":", color=col)
        if exact is not None:
            le, Le = exact
            ax[0].plot(angles, (le[:, i] - np.mean(le[:, i])) * 1e3, "--", color="k", lw=0.8)
            ax[1].plot(angles, Le[:, i, j.idx_v] * 1e3, "--", color="k", lw=0.8)
    ax[0].set_xlabel(f"{joint} [rad]")
    ax[0].set_ylabel("length - mean [mm]")
    ax[0].set_title(f"(a) muscle lengths over {joint}", fontsize=9)
    ax[1].set_xlabel(f"{joint} [rad]")
    ax[1].set_ylabel("L [mm/rad]")
    ax[1].set_title(f"(b) muscle Jacobian column {joint} (other joints at the base pose)", fontsize=9)
    from matplotlib.lines import Line2D

    handles, _ = ax[1].get_legend_handles_labels()
    keys = [Line2D([], [], color="0.4", ls="-", label="fitted, in the sampled region"),
            Line2D([], [], color="0.4", ls=":", label="fitted, outside (extrapolated)")]
    if exact is not None:
        keys.append(Line2D([], [], color="k", ls="--", lw=0.8, label="exact (simulated robot's paths)"))
    ax[1].legend(handles=handles + keys, fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5),
                 frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_spherical(result: FitResult, joint: str, path: Path, reach: float = 1.2) -> None:
    """Fig. 4.8: for each muscle spanning the spherical ``joint``, its three Jacobian entries for sweeps
    about the joint's local x, y and z axes through the reference orientation (dotted: outside the
    sampled region; broad pale lines: the exact L(q) of the robot's paths when the sessions are simulated)."""
    plt = _plt()
    mm = result.model
    j = next(jj for jj in mm.joints if jj.name == joint)
    rows = [i for i in range(mm.m) if mm.span[i, j.idx_v]]
    angles = np.linspace(-reach, reach, 121)
    fig, axes = plt.subplots(len(rows), 3, figsize=(12, 2.0 * len(rows) + 1.4), sharex=True, squeeze=False,
                             layout="constrained")
    for ax_k in range(3):
        A = sweep(result, joint, ax_k, angles)
        L = mm.jacobian_batch(A, check_domain=False)
        inside = np.asarray(mm.in_domain(A))
        exact = exact_geometry(result, A)
        for r, i in enumerate(rows):
            ax = axes[r, ax_k]
            for c in range(3):
                val = L[:, i, j.idx_v + c] * 1e3
                ax.plot(angles, np.where(inside, val, np.nan), "-", color=f"C{c}", label="xyz"[c])
                ax.plot(angles, np.where(inside, np.nan, val), ":", color=f"C{c}")
                if exact is not None:
                    ax.plot(angles, exact[1][:, i, j.idx_v + c] * 1e3, "-", color=f"C{c}", lw=4.0,
                            alpha=0.22, zorder=1, solid_capstyle="butt")
            ax.axhline(0, color="0.8", lw=0.5)
            ax.tick_params(labelsize=7)
            if ax_k == 0:
                ax.set_ylabel(f"{mm.muscle_names[i]}\n[mm/rad]", fontsize=8)
            if r == 0:
                ax.set_title(f"rotation about the {'xyz'[ax_k]} axis of {joint}", fontsize=9)
    from matplotlib.lines import Line2D

    handles, _ = axes[0, 0].get_legend_handles_labels()
    keys = [Line2D([], [], color="0.4", ls="-", label="fitted, in the sampled region"),
            Line2D([], [], color="0.4", ls=":", label="fitted, outside the sampled region (extrapolated)")]
    if simulated(result):
        keys.append(Line2D([], [], color="0.4", lw=4.0, alpha=0.22,
                           label="exact L(q) of the simulated robot's paths"))
    fig.legend(handles=handles + keys, loc="outside upper center", ncol=len(handles) + len(keys), fontsize=7,
               title=f"column of L for {joint}'s x, y, z velocity", title_fontsize=7, frameon=False)
    for ax in axes[-1]:
        ax.set_xlabel("angle from the reference orientation [rad]")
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
