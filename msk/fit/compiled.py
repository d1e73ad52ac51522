"""The fitted muscle model at one pose as one compiled call: lengths l(alpha) and Jacobian L(alpha) together.

:func:`evaluate` is a numba kernel (``@njit(cache=True)``, no torch, no numpy call inside the step) that
evaluates exactly the model of :mod:`msk.fit.model` (Eq. 4.56-4.58, 4.61; the networks Eq. 2.17-2.23):

1. the inputs: every spherical joint's relative quaternion ``x = hemisphere(Qref~ o Q)`` and its rotation
   matrix R(x) (Eq. A.23), every revolute angle with its cosine and sine, in the internal order of
   :meth:`msk.fit.model.MuscleModel._prepare_single` (chart variables first, a constant 1 for the biases
   last), and their velocity derivatives ``dE/dv`` (one constant matrix times the input row: Eq. A.43 for
   the quaternions, ``dR/dv_k = R S(e_k)``, ``d(q, cos q, sin q)/dq = (1, -sin q, cos q)``);
2. the polynomials in monomials of the normalised chart ``z`` (Eq. 4.61 re-expanded, see
   :func:`msk.fit.basis.monomial_form`): their values and chart gradients;
3. every network forward, then its gradient by reverse mode (one backward pass per output: with networks
   of one output this costs one forward pass, against ``nv`` for forward mode), summed into its muscle;
4. ``L = dl/dE . dE/dv`` (m, nv) [m/rad] with ``ldot = L v`` (Eq. 4.58).

Only the summation order differs from the numpy evaluators (agreement to ~1e-15 relative, the tests ask
1e-12).  ``tanh`` is evaluated by :func:`_tanh`, a branch-free expm1 that the compiler vectorises (libm's
tanh is a scalar call, 5 times slower on 1 216 activations); it agrees with ``numpy.tanh`` to 2 ulp.

The arrays the kernel reads are packed once per model by :func:`pack` (:class:`Packed`); every call
allocates its own outputs and work rows, so evaluations do not share state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.extending import intrinsic
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: activation codes of the kernel (:data:`msk.fit.mlp_stack.ACTIVATIONS` order)
ACT_CODES = {"tanh": 0, "silu": 1, "softplus": 2}

# columns of the per-network table ``nets`` of :class:`Packed`
_N_ACT, _N_LAYERS, _N_C0, _N_OUT_OFF, _N_NOUT, _N_ROW_OFF, _N_H0 = range(7)
_N_FIXED = 7          # then, per hidden layer l: size H_{l+1}, weight offset, transposed-weight offset, bias offset


class Packed(NamedTuple):
    """Everything :func:`evaluate` reads (built by :func:`pack`).

    joints (nj, 3) int: kind (0 spherical, 1 revolute, 2 prismatic), idx_q, index into ``jG``;
    jG (n_sph, 16): the 4x4 maps of Qref~ o Q (Pinocchio order in, thesis order out), row-major;
    PtanT (ne, nv ne): d inputs / d v as a matrix acting on the input row (internal order, ``ne`` = inputs + 2),
    transposed;
    center, iscale, z_lo, z_hi (nc,): the polynomial chart's centre, 1/scale and the sampled box in z;
    pidx (nc, n_mono) gather indices into the table of powers, dmax the highest power;
    CstT (n_mono, (nc + 1) m): the polynomials' values (columns 0..m-1; offsets and the networks' output
    biases folded in) and chart gradients (columns (j + 1) m + i: d l_i / d chart_j);
    W0 (ne, sum G H0) first layers (bias row folded in), W0T its transpose; hw, hwT, hb flat hidden-layer
    weights (row-major), their per-network transposes and biases; ow flat output weights (H_last, o) per
    network; orow the muscle of every output; nets (n_nets, 7 + 4 maxL) int, the per-network table.
    """

    joints: IntArray
    jG: Array
    PtanT: Array
    center: Array
    iscale: Array
    z_lo: Array
    z_hi: Array
    pidx: IntArray
    dmax: int
    CstT: Array
    W0: Array
    W0T: Array
    hw: Array
    hwT: Array
    hb: Array
    ow: Array
    orow: IntArray
    nets: IntArray
    n_in: int
    nv: int
    hmax: int


@intrinsic
def _bits_to_float(typingctx, x):  # type: ignore[no-untyped-def]
    """Reinterpret an int64 bit pattern as a float64 (a vectorisable 2^k)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], context.get_value_type(types.float64))
    return sig, codegen


_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00


_FLAGS = {"contract"}     # fused multiply-add allowed (more exact, not less); no reassociation


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FLAGS)
def _axpy_rows(x: Array, n_rows: int, W: Array, off: int, stride: int, out: Array, n_cols: int) -> None:
    """out[:n_cols] += sum_r x[r] W[off + r stride : + n_cols] (a vector times a row-major block), four
    rows per pass so that ``out`` stays in registers.  The rows are slices, so that the inner loop indexes
    with its (non-negative) counter only and compiles to vector instructions without wrap-around tests."""
    o = out[:n_cols]
    r = 0
    while r + 4 <= n_rows:
        v0, v1, v2, v3 = x[r], x[r + 1], x[r + 2], x[r + 3]
        o0 = off + r * stride
        w0 = W[o0:o0 + n_cols]
        w1 = W[o0 + stride:o0 + stride + n_cols]
        w2 = W[o0 + 2 * stride:o0 + 2 * stride + n_cols]
        w3 = W[o0 + 3 * stride:o0 + 3 * stride + n_cols]
        for c in range(n_cols):
            o[c] += v0 * w0[c] + v1 * w1[c] + v2 * w2[c] + v3 * w3[c]
        r += 4
    while r < n_rows:
        v = x[r]
        o0 = off + r * stride
        w0 = W[o0:o0 + n_cols]
        for c in range(n_cols):
            o[c] += v * w0[c]
        r += 1


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FLAGS)
def _expm1(y: float) -> float:
    """exp(y) - 1 for |y| <= 40, branch-free: y = k ln2 + r, |r| <= ln2 / 2, expm1(r) by its Taylor series
    to r^13 (truncation below 1e-17 relative), expm1(y) = (2^k - 1) + 2^k expm1(r) (exact for k = 0)."""
    k = math.floor(y * _INV_LN2 + 0.5)
    r = (y - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    q = r + r * r * p                                   # expm1(r)
    two_k = _bits_to_float((np.int64(k) + 1023) << 52)
    return (two_k - 1.0) + two_k * q


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FLAGS)
def _tanh(x: float) -> float:
    """tanh(x) = sign(x) e / (e + 2), e = expm1(2 |x|) (|x| clipped at 20, where tanh rounds to 1)."""
    a = min(abs(x), 20.0)
    e = _expm1(2.0 * a)
    return math.copysign(e / (e + 2.0), x)


@njit(cache=True, error_model="numpy", fastmath=_FLAGS)
def _activate(code: int, a: Array, h: Array, d: Array, n: int) -> None:
    """h = act(a), d = act'(a) on the first ``n`` entries (tanh, silu, softplus; Eq. 2.18)."""
    if code == 0:
        for j in range(n):
            t = _tanh(a[j])
            h[j] = t
            d[j] = 1.0 - t * t
    elif code == 1:
        for j in range(n):
            s = 1.0 / (1.0 + math.exp(-a[j]))
            h[j] = a[j] * s
            d[j] = s * (1.0 + a[j] * (1.0 - s))
    else:
        for j in range(n):
            x = a[j]
            s = 1.0 / (1.0 + math.exp(-x))
            h[j] = max(x, 0.0) + math.log1p(math.exp(-abs(x)))
            d[j] = s


@njit(cache=True, error_model="numpy", fastmath=_FLAGS)
def evaluate(alpha: Array, joints: IntArray, jG: Array, PtanT: Array, center: Array, iscale: Array,
             z_lo: Array, z_hi: Array, pidx: IntArray, dmax: int, CstT: Array, W0: Array, W0T: Array,
             hw: Array, hwT: Array, hb: Array, ow: Array, orow: IntArray, nets: IntArray, n_in: int, nv: int,
             hmax: int, jacobian: bool) -> tuple[Array, Array, bool]:
    """Lengths (m,) [m] and Jacobian (m, nv) [m/rad] at ``alpha`` (nq,) (Eq. 4.44, 4.58, 4.61; see the module
    docstring); the flag: ``alpha`` lies outside the sampled box of the chart.  ``jacobian=False`` skips the
    derivatives (the Jacobian is then zeros)."""
    nc = center.shape[0]
    ne = n_in + 2
    m = CstT.shape[1] // (nc + 1)
    E = np.zeros(ne)
    # -- inputs, internal order: chart variables, the other inputs, 1, 0
    ic = 0
    io = nc
    for jj in range(joints.shape[0]):
        kind, iq, ig = joints[jj, 0], joints[jj, 1], joints[jj, 2]
        if kind == 0:
            qx, qy, qz, qw = alpha[iq], alpha[iq + 1], alpha[iq + 2], alpha[iq + 3]
            g = jG[ig]
            w = qx * g[0] + qy * g[4] + qz * g[8] + qw * g[12]
            x1 = qx * g[1] + qy * g[5] + qz * g[9] + qw * g[13]
            y1 = qx * g[2] + qy * g[6] + qz * g[10] + qw * g[14]
            z1 = qx * g[3] + qy * g[7] + qz * g[11] + qw * g[15]
            n = math.sqrt(w * w + x1 * x1 + y1 * y1 + z1 * z1)
            if w < 0.0:
                n = -n
            w, x1, y1, z1 = w / n, x1 / n, y1 / n, z1 / n
            E[ic], E[ic + 1], E[ic + 2] = x1, y1, z1
            ic += 3
            E[io] = w
            E[io + 1] = 1 - 2 * (y1 * y1 + z1 * z1)
            E[io + 2] = 2 * (x1 * y1 - w * z1)
            E[io + 3] = 2 * (x1 * z1 + w * y1)
            E[io + 4] = 2 * (x1 * y1 + w * z1)
            E[io + 5] = 1 - 2 * (x1 * x1 + z1 * z1)
            E[io + 6] = 2 * (y1 * z1 - w * x1)
            E[io + 7] = 2 * (x1 * z1 - w * y1)
            E[io + 8] = 2 * (y1 * z1 + w * x1)
            E[io + 9] = 1 - 2 * (x1 * x1 + y1 * y1)
            io += 10
        else:
            q = alpha[iq]
            E[ic] = q
            ic += 1
            if kind == 1:
                E[io] = math.cos(q)
                E[io + 1] = math.sin(q)
                io += 2
    E[n_in] = 1.0
    # -- the polynomials: powers of z, monomials, then values and chart gradients in one product
    outside = False
    pw = np.ones((nc, dmax + 1))
    for j in range(nc):
        z = (E[j] - center[j]) * iscale[j]
        if z < z_lo[j] or z > z_hi[j]:
            outside = True
        for e in range(1, dmax + 1):
            pw[j, e] = pw[j, e - 1] * z
    pwf = pw.ravel()
    nmono = pidx.shape[1]
    mono = np.empty(nmono)
    for t in range(nmono):
        mono[t] = pwf[pidx[0, t]]
    for j in range(1, nc):
        for t in range(nmono):
            mono[t] *= pwf[pidx[j, t]]
    ncst = CstT.shape[1] if jacobian else m        # values (first m columns), then d/dchart_j
    poly = np.zeros(ncst)
    _axpy_rows(mono, nmono, CstT.ravel(), 0, CstT.shape[1], poly, ncst)
    lengths = poly[:m].copy()
    gM = np.zeros((m, ne))                           # d lengths / d inputs
    if jacobian:
        for j in range(nc):
            for i in range(m):
                gM[i, j] = poly[(j + 1) * m + i]
    # -- the networks: forward, then reverse mode per output
    nl_max = (nets.shape[1] - _N_FIXED) // 4
    hbuf = np.empty((nl_max + 1, hmax))              # activations per layer
    dbuf = np.empty((nl_max + 1, hmax))              # act' per layer
    abuf = np.empty(hmax)
    g1 = np.empty(hmax)
    g0 = np.empty(hmax)
    W0f = W0.ravel()
    W0Tf = W0T.ravel()
    ncol0 = W0.shape[1]
    for k in range(nets.shape[0]):
        code, nl, c0 = nets[k, _N_ACT], nets[k, _N_LAYERS], nets[k, _N_C0]
        h0 = nets[k, _N_H0]
        for jx in range(h0):
            abuf[jx] = 0.0
        _axpy_rows(E, ne, W0f, c0, ncol0, abuf, h0)
        _activate(code, abuf, hbuf[0], dbuf[0], h0)
        hin = h0
        for li in range(nl):
            base = _N_FIXED + 4 * li
            hout, wo, bo = nets[k, base], nets[k, base + 1], nets[k, base + 3]
            for jx in range(hout):
                abuf[jx] = hb[bo + jx]
            _axpy_rows(hbuf[li], hin, hw, wo, hout, abuf, hout)
            _activate(code, abuf, hbuf[li + 1], dbuf[li + 1], hout)
            hin = hout
        # outputs: h_last . Wout[:, o] (the output bias is in the polynomials' constant)
        oo, no, ro = nets[k, _N_OUT_OFF], nets[k, _N_NOUT], nets[k, _N_ROW_OFF]
        hl = hbuf[nl]
        for o in range(no):
            i = orow[ro + o]
            s = 0.0
            for jx in range(hin):
                s += hl[jx] * ow[oo + jx * no + o]
            lengths[i] += s
            if not jacobian:
                continue
            # backward: g = Wout[:, o] * act'(last), then through the hidden layers, then the first layer
            dl = dbuf[nl]
            for jx in range(hin):
                g1[jx] = ow[oo + jx * no + o] * dl[jx]
            hcur = hin
            for li in range(nl - 1, -1, -1):
                base = _N_FIXED + 4 * li
                hprev_n = h0 if li == 0 else nets[k, _N_FIXED + 4 * (li - 1)]
                wto = nets[k, base + 2]                # transposed weights (hout, hin) row-major
                for ix in range(hprev_n):
                    g0[ix] = 0.0
                _axpy_rows(g1, hcur, hwT, wto, hprev_n, g0, hprev_n)
                dp = dbuf[li]
                for ix in range(hprev_n):
                    g1[ix] = g0[ix] * dp[ix]
                hcur = hprev_n
            _axpy_rows(g1, h0, W0Tf, c0 * ne, ne, gM[i], ne)
    # -- L = d lengths / d inputs . d inputs / d v
    L = np.zeros((m, nv))
    if jacobian:
        dE = np.zeros(nv * ne)                     # dE[kv ne + p] = d input_p / d v_kv
        _axpy_rows(E, ne, PtanT.ravel(), 0, nv * ne, dE, nv * ne)
        dET = np.empty((n_in, nv))
        for p in range(n_in):
            for kv in range(nv):
                dET[p, kv] = dE[kv * ne + p]
        dETf = dET.ravel()
        for i in range(m):
            _axpy_rows(gM[i], n_in, dETf, 0, nv, L[i], nv)
    return lengths, L, outside


def pack(joints: list[tuple[int, int, tuple[float, ...]]], Ptan: Array, center: list[float],
         iscale: list[float], z_lo: list[float], z_hi: list[float], pidx: IntArray, dmax: int, Cst: Array,
         stacks: list[tuple[str, Array, list[tuple[Array, Array]], Array, IntArray]], n_in: int,
         nv: int) -> Packed:
    """The kernel's arrays from the single-pose plan of :meth:`msk.fit.model.MuscleModel._prepare_single`.

    ``stacks``: per MLP stack (activation, W0 (ne, G H0) in the internal input order with the bias row,
    hidden layers [(W (G, H_i, H_i+1), b (G, H_i+1))], Wout (G, H_last, o), rows (G, o)).
    """
    jt, jG = [], []
    for kind, iq, g in joints:
        jt.append((kind, iq, len(jG) if kind == 0 else 0))
        if kind == 0:
            jG.append(np.asarray(g, dtype=float).reshape(16))
    W0s, hw, hwT, hb, ow, orow, table = [], [], [], [], [], [], []
    c0 = nhw = nhb = now = nrow = 0
    nl_max = max((len(st[2]) for st in stacks), default=0)
    hmax = 1
    for act, W0, hidden, Wout, rows in stacks:
        G, hl, no = Wout.shape
        h0 = W0.shape[1] // G
        W0s.append(W0)
        sizes = [h0] + [w.shape[2] for w, _ in hidden]
        hmax = max(hmax, *sizes)
        for g in range(G):
            row = [ACT_CODES[act], len(hidden), c0 + g * h0, now, no, nrow, h0]
            for w, b in hidden:
                wg = np.ascontiguousarray(w[g])
                row += [wg.shape[1], nhw, nhw, nhb]
                hw.append(wg.ravel())
                hwT.append(np.ascontiguousarray(wg.T).ravel())
                hb.append(np.asarray(b[g], dtype=float).ravel())
                nhw += wg.size
                nhb += wg.shape[1]
            row += [0, 0, 0, 0] * (nl_max - len(hidden))
            table.append(row)
            ow.append(np.ascontiguousarray(Wout[g]).ravel())
            orow.append(np.asarray(rows[g], dtype=np.int64).ravel())
            now += hl * no
            nrow += no
        c0 += W0.shape[1]
    ne = n_in + 2
    W0all = np.ascontiguousarray(np.concatenate(W0s, axis=1)) if W0s else np.zeros((ne, 0))

    def cat(parts: list[Array], dtype: type = np.float64) -> NDArray:
        return np.ascontiguousarray(np.concatenate(parts)).astype(dtype) if parts else np.zeros(0, dtype)
    nets = np.array(table, dtype=np.int64).reshape(len(table), _N_FIXED + 4 * nl_max)
    return Packed(
        joints=np.array(jt, dtype=np.int64).reshape(len(jt), 3),
        jG=np.array(jG, dtype=float).reshape(len(jG), 16) if jG else np.zeros((1, 16)),
        PtanT=np.ascontiguousarray(Ptan.T), center=np.array(center, dtype=float), iscale=np.array(iscale, dtype=float),
        z_lo=np.array(z_lo, dtype=float), z_hi=np.array(z_hi, dtype=float),
        pidx=np.ascontiguousarray(pidx, dtype=np.int64), dmax=int(dmax),
        CstT=np.ascontiguousarray(np.concatenate([Cst[-1:], Cst[:-1]]).reshape(-1, Cst.shape[2]).T),
        W0=W0all, W0T=np.ascontiguousarray(W0all.T), hw=cat(hw), hwT=cat(hwT), hb=cat(hb), ow=cat(ow),
        orow=cat(orow, np.int64), nets=nets, n_in=int(n_in), nv=int(nv), hmax=int(hmax))
