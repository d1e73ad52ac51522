"""The length monitor's per-period arithmetic, compiled (msk.control.adaptation.LengthMonitor): the measured
lengths of Eq. 4.30 with their residual against the model, and the slip windows.  One numba call each per
host period instead of some twenty small numpy calls (docs/controllers.md: the monitor runs in every
``msk run``)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def residuals(theta, force, l_model, rs, k0, lin, b, f_min, f_max, r_out, ok_out):  # pragma: no cover - numba
    """Per muscle: the measured length ``l = g^-1(f) - R_S theta`` [m] (Eq. 4.30 solved for l, Eq. 4.29's
    spring: linear ``f / k0`` or progressive ``log(1 + b f / k0) / b``; f clipped at 0, a slack tendon has no
    expansion; a NaN stays NaN, as with ``np.maximum(f, 0)``), its residual ``l - l_model`` into ``r_out``
    [m], and whether the tendon is taut (``f_min <= f <= f_max``) into ``ok_out``."""
    for i in range(theta.shape[0]):
        f = force[i]
        fc = f if f > 0.0 or f != f else 0.0
        dx = fc / k0[i] if lin[i] else math.log1p(b[i] * fc / k0[i]) / b[i]
        r_out[i] = dx - rs[i] * theta[i] - l_model[i]
        ok_out[i] = (f >= f_min[i]) and (f <= f_max[i])


@njit(cache=True, nogil=True)
def slip_windows(e, ok, buf, en, last_slip, t, scan, before_n, recent_n, threshold, refractory,
                 hit_out, jump_out):  # pragma: no cover - numba
    """The slip detector's windows (module docstring of msk.control.adaptation): the valid residuals ``e`` [m]
    of this period pushed into each muscle's window ``buf`` (newest last; ``en`` counts them); when ``scan``,
    a muscle whose window is full and which is out of its refractory time is hit when the median of its
    newest ``recent_n`` samples, less the median of the oldest ``before_n``, is at least ``threshold`` [m]
    and every recent sample is past half of it, on the same side.  Returns whether any muscle was hit."""
    m, w = buf.shape
    for i in range(m):
        if ok[i]:
            for j in range(w - 1):
                buf[i, j] = buf[i, j + 1]
            buf[i, w - 1] = e[i]
            en[i] += 1
        hit_out[i] = False
    if not scan:
        return False
    any_hit = False
    for i in range(m):
        if en[i] < w or t - last_slip[i] < refractory:
            continue
        before = np.median(buf[i, :before_n])
        recent = buf[i, w - recent_n:] - before
        jump = np.median(recent)
        sign = 1.0 if jump >= 0.0 else -1.0
        if abs(jump) < threshold:
            continue
        hit = True
        for j in range(recent_n):
            if not recent[j] * sign > 0.5 * threshold:
                hit = False
                break
        if hit:
            hit_out[i] = True
            jump_out[i] = jump
            any_hit = True
    return any_hit


__all__ = ["residuals", "slip_windows"]
