"""The fitted muscle model at one pose as one compiled call: lengths l(alpha) and Jacobian L(alpha) together.

:func:`evaluate` is a numba kernel (``@njit(cache=True)``, no torch, no numpy call inside the step) that
evaluates exactly the model of :mod:`msk.fit.model` (Eq. 4.56-4.58, 4.61; the networks Eq. 2.17-2.23):

1. the inputs: every spherical joint's relative quaternion ``x = hemisphere(Qref~ o Q)`` and its rotation
   matrix R(x) (Eq. A.23), every revolute angle with its cosine and sine, in the internal order of
   :meth:`msk.fit.model.MuscleModel._prepare_single` (chart variables first, a constant 1 for the biases
   last), computed once per pose for all networks and polynomials, and their velocity derivatives
   ``dE/dv`` (a constant sparse matrix times the input row: Eq. A.43 for the quaternions,
   ``dR/dv_k = R S(e_k)``, ``d(q, cos q, sin q)/dq = (1, -sin q, cos q)``);
2. the polynomials in monomials of the normalised chart ``z`` (Eq. 4.61 re-expanded, see
   :func:`msk.fit.basis.monomial_form`): their values and chart gradients in one vector-matrix product;
3. every network forward, then its gradient by reverse mode (one backward pass per output: with networks
   of one output this costs one forward pass, against ``nv`` for forward mode), summed into its muscle;
4. ``L = dl/dE . dE/dv`` (m, nv) [m/rad] with ``ldot = L v`` (Eq. 4.58).

Where the time goes (docs/controllers.md, "The fitted model's evaluation"; benchmarks/bench_fit_kernel.py):
the arithmetic is about 60 000 multiply-adds for the Anthrob, and the weights (250 kB) come from the L2
cache at every call.  So:

* every network's weights are one contiguous block, read once per call: the backward pass re-reads the
  forward pass's weights while they are in L1 (dot products of the weight rows with the gradient), no
  transposed copies; small networks of one structure go in batches (:data:`BATCH`: their chains side by side);
* hidden layers whose weights are float32 numbers (msk's training is float32, and the export folds nothing
  into them) are stored as float32, two to a slot of the float table, and widened exactly on loading: a
  network's weights are then 8 kB instead of 12 kB to bring from L2, and the results are the same bits;
* the inputs a network does not use (joints its muscle does not span: exactly zero weights) are left out of
  its first layer;
* the vector-matrix products are explicit LLVM vector code (:func:`_make_mv`: the output block stays in
  registers over all rows; :func:`_dots8`: 8 rows' partial sums and one transposing reduction tree), which
  numba's auto-vectoriser does not produce for arrays it cannot prove unaliased; tanh in 8-lane vectors
  (:func:`_tanh_n`).  Layer widths are padded with zero neurons to a multiple of 8 (exact: a padded
  neuron's weights out are zero);
* the model's arrays are two flat tables, ``ints`` and ``flts`` (:func:`pack`), so a call passes six
  arguments; the outputs are written into arrays the caller passes; indices in the loops are unsigned
  (``_u``), so numba omits its negative-index test.

Only the summation order differs from the numpy evaluators (agreement to ~1e-15 relative, the tests ask
1e-12).  ``tanh`` is evaluated by :func:`_tanh`, a branch-free expm1 that the compiler vectorises (libm's
tanh is a scalar call, 5 times slower on 1 216 activations); it agrees with ``numpy.tanh`` to 2 ulp.
Every call allocates its own work row (one allocation), so evaluations share no state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: activation codes of the kernel (:data:`msk.fit.mlp_stack.ACTIVATIONS` order)
ACT_CODES = {"tanh": 0, "silu": 1, "softplus": 2}

#: the SIMD block: layer widths are padded to a multiple of it
LANES = 8
#: networks evaluated side by side (consecutive networks of one structure, up to BATCH of them and
#: BATCH_BYTES of weights): the dependency chains (layer, activation, layer, ...) of small networks overlap;
#: large ones gain nothing and lose their weights from L1 before the backward pass (measured: 8-wide
#: networks best in threes, 16-wide in pairs, 32-wide and wider alone; 32-wide networks with float32 hidden
#: weights, 8 kB each, in pairs: 11.17 us for the Anthrob's 19 against 11.77 alone and 11.35 in threes,
#: the kernel alone, the batch limits varied, the median over 100 poses of the best of 20 passes, 24 Dec)
BATCH, BATCH_BYTES, BATCH_BYTES_F32 = 4, 8192, 16384

# -- the header of ``ints``: sizes, then offsets into ``ints`` (I_*) and ``flts`` (F_*)
(_NJ, _NC, _NIN, _NV, _M, _DMAX, _NMONO, _NCST, _M8, _NNETS, _NTW, _HMAX, _NLMAX,
 _I_JOINTS, _I_PIDX, _I_NETS, _NDE, _I_DE,
 _F_JG, _F_CENTER, _F_ISCALE, _F_ZLO, _F_ZHI, _F_CST, _F_DE, _NWORK, _NBATCH, _I_BATCH,
 _HEADER) = range(29)
# -- columns of a network's row in the table at I_NETS (width NTW): activation, hidden layers, first-layer
#    input rows used, offset of their indices (ints), offset of the network's weight block (flts), outputs,
#    offset of the outputs' muscles (ints), whether its hidden layers' weights are float32 (1) or float64 (0),
#    then the padded layer widths H_0 .. H_nl
_T_ACT, _T_NL, _T_NR, _T_ROWS, _T_W, _T_NO, _T_OROW, _T_F32, _T_H = range(9)


class Packed(NamedTuple):
    """What :func:`evaluate` reads (built by :func:`pack`): the two tables and the output shape.

    ``ints`` (int64): the header (sizes and offsets, names ``_NJ`` .. ``_NWORK``), the joints table
    (kind 0 spherical / 1 revolute / 2 prismatic, idx_q, index of its 4x4 map), the monomials' gather
    indices (nc, n_mono) into the table of powers, the networks' table (one row each, columns ``_T_*``), their
    first-layer input rows and output muscles, the sparse ``dE/dv`` terms (input p, direction k, source q).
    ``flts`` (float64): the 4x4 maps of ``Qref~ o Q`` (Pinocchio order in, thesis order out), the chart's
    centre, 1/scale and sampled box in z, the polynomial matrix (n_mono, ncst) (columns: values with the
    offsets and output biases folded in, padded to m8, then d l_i / d chart_j at m8 (1 + j) + i), the ``dE/dv``
    signs, then per network one block: per layer its bias (H) and weights (H_in, H) row-major (the first
    layer's rows only those of the inputs it uses; a hidden layer's weights as float32 pairs in each float64
    slot where the network's column ``_T_F32`` says so), then the output weights transposed (o, H_last).
    """

    ints: IntArray
    flts: Array
    m: int
    nv: int


# ---- explicit vector code ---------------------------------------------------------------------------
def _data(context, builder, ty, value):  # type: ignore[no-untyped-def]
    return context.make_array(ty)(context, builder, value).data


def _vptr(context, builder, ty, value, off, vty):  # type: ignore[no-untyped-def]
    """A pointer to the vector ``vty`` at element ``off`` of the array ``value``."""
    return builder.bitcast(builder.gep(_data(context, builder, ty, value), [off]), vty.as_pointer())


def _splat(builder, x, vty):  # type: ignore[no-untyped-def]
    """The scalar ``x`` in every lane of ``vty``."""
    v = builder.insert_element(ir.Constant(vty, ir.Undefined), x, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(v, ir.Constant(vty, ir.Undefined),
                                  ir.Constant(ir.VectorType(ir.IntType(32), vty.count), [0] * vty.count))


def _is_c1(ty) -> bool:  # type: ignore[no-untyped-def]
    return isinstance(ty, types.Array) and ty.ndim == 1 and ty.layout == "C" and ty.dtype == types.float64


def _weights(builder, Wp, f32: bool, vty):  # type: ignore[no-untyped-def]
    """The weight pointer and a loader ``load(offset) -> vty``: float64 entries, or (``f32``) float32
    entries stored two to a float64 slot of the same array, widened exactly to float64 (offsets then count
    float32 entries)."""
    if not f32:
        return lambda off: builder.load(builder.bitcast(builder.gep(Wp, [off]), vty.as_pointer()), align=8)
    fty = ir.VectorType(ir.FloatType(), vty.count)
    fp = builder.bitcast(Wp, ir.FloatType().as_pointer())
    return lambda off: builder.fpext(builder.load(builder.bitcast(builder.gep(fp, [off]), fty.as_pointer()),
                                                  align=4), vty)


def _make_mv(width: int, f32: bool = False):  # type: ignore[no-untyped-def]
    """An intrinsic ``out[oo:oo+w] = b[bo:bo+w] + sum_r x[xo+r] W[wo + r stride : + w]`` for ``r < n``:
    the ``w``-wide output block is one LLVM vector that stays in registers over all ``n`` rows (one fused
    multiply-add per row and lane, rows in order).  ``f32``: ``W`` holds float32 entries two to a slot
    (:func:`_weights`; ``wo`` and ``stride`` in float32 entries)."""

    @intrinsic
    def mv(typingctx, x, xo, n, W, wo, stride, b, bo, out, oo):  # type: ignore[no-untyped-def]
        if not (_is_c1(x) and _is_c1(W) and _is_c1(b) and _is_c1(out)):
            return None
        sig = types.void(x, types.intp, types.intp, W, types.intp, types.intp, b, types.intp, out, types.intp)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            xa, xo_, n_, Wa, wo_, st_, ba, bo_, oa, oo_ = args
            vty = ir.VectorType(ir.DoubleType(), width)
            xp = _data(context, builder, signature.args[0], xa)
            Wp = _data(context, builder, signature.args[3], Wa)
            bp = _data(context, builder, signature.args[6], ba)
            op = _data(context, builder, signature.args[8], oa)
            acc = cgutils.alloca_once(builder, vty)
            builder.store(builder.load(builder.bitcast(builder.gep(bp, [bo_]), vty.as_pointer()), align=8), acc)
            fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vty, [vty, vty, vty]),
                                                 f"llvm.fma.v{width}f64")
            zeros = ir.Constant(ir.VectorType(ir.IntType(32), width), [0] * width)
            load = _weights(builder, Wp, f32, vty)
            with cgutils.for_range(builder, n_) as loop:
                r = loop.index
                xs = builder.load(builder.gep(xp, [builder.add(xo_, r)]))
                xv = builder.insert_element(ir.Constant(vty, ir.Undefined), xs, ir.Constant(ir.IntType(32), 0))
                xv = builder.shuffle_vector(xv, ir.Constant(vty, ir.Undefined), zeros)
                w = load(builder.add(wo_, builder.mul(r, st_)))
                builder.store(builder.call(fma, [xv, w, builder.load(acc)]), acc)
            builder.store(builder.load(acc), builder.bitcast(builder.gep(op, [oo_]), vty.as_pointer()), align=8)
            return context.get_dummy_value()
        return sig, codegen
    return mv


_mv8, _mv16, _mv32 = _make_mv(8), _make_mv(16), _make_mv(32)
_mv8h, _mv16h, _mv32h = _make_mv(8, True), _make_mv(16, True), _make_mv(32, True)


@intrinsic
def _dot(typingctx, W, wo, g, go, n):  # type: ignore[no-untyped-def]
    """``sum_c W[wo+c] g[go+c]`` for ``c < n`` (n a multiple of 8): 8 partial sums by fused multiply-adds,
    then a fixed reduction tree (8 -> 4 -> 2 -> 1)."""
    if not (_is_c1(W) and _is_c1(g)):
        return None
    sig = types.float64(W, types.intp, g, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        Wa, wo_, ga, go_, n_ = args
        vty = ir.VectorType(ir.DoubleType(), 8)
        Wp = _data(context, builder, signature.args[0], Wa)
        gp = _data(context, builder, signature.args[2], ga)
        acc = cgutils.alloca_once(builder, vty)
        builder.store(ir.Constant(vty, [0.0] * 8), acc)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vty, [vty, vty, vty]), "llvm.fma.v8f64")
        nblk = builder.sdiv(n_, ir.Constant(n_.type, 8))
        with cgutils.for_range(builder, nblk) as loop:
            c = builder.mul(loop.index, ir.Constant(n_.type, 8))
            w = builder.load(builder.bitcast(builder.gep(Wp, [builder.add(wo_, c)]), vty.as_pointer()), align=8)
            gv = builder.load(builder.bitcast(builder.gep(gp, [builder.add(go_, c)]), vty.as_pointer()), align=8)
            builder.store(builder.call(fma, [w, gv, builder.load(acc)]), acc)
        v = builder.load(acc)
        for half in (4, 2, 1):
            i32 = ir.IntType(32)
            lo = builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(i32, half), list(range(half))))
            hi = builder.shuffle_vector(v, v, ir.Constant(ir.VectorType(i32, half), list(range(half, 2 * half))))
            v = builder.fadd(lo, hi)
        return builder.extract_element(v, ir.Constant(ir.IntType(32), 0))
    return sig, codegen


def _make_dots8(f32: bool = False):  # type: ignore[no-untyped-def]
    """An intrinsic ``out[oo + r] = sc[so + r] sum_c W[wo + r stride + c] g[go + c]`` for the rows ``r < 8``
    and ``c < n`` (n a multiple of 8; rows from ``nrows`` on repeat the last row, their lanes are still
    stored): one vector of 8 partial sums per row (independent fused multiply-add chains), then the 8 x 8
    transposing reduction tree (lanes paired, then quadruples, then halves) into one vector of the 8 row
    sums, times the scale vector.  ``f32``: ``W`` as in :func:`_make_mv`."""
    @intrinsic
    def dots8(typingctx, W, wo, stride, n, nrows, g, go, sc, so, out, oo):  # type: ignore[no-untyped-def]
        return _dots8_typed(f32, W, g, sc, out)
    return dots8


def _dots8_typed(f32, W, g, sc, out):  # type: ignore[no-untyped-def]
    if not (_is_c1(W) and _is_c1(g) and _is_c1(sc) and _is_c1(out)):
        return None
    ip = types.intp
    sig = types.void(W, ip, ip, ip, ip, g, ip, sc, ip, out, ip)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        Wa, wo_, st_, n_, nr_, ga, go_, sa, so_, oa, oo_ = args
        vty = ir.VectorType(ir.DoubleType(), 8)
        i32 = ir.IntType(32)
        i64 = n_.type
        Wp = _data(context, builder, signature.args[0], Wa)
        gp = _data(context, builder, signature.args[5], ga)
        sp = _data(context, builder, signature.args[7], sa)
        op = _data(context, builder, signature.args[9], oa)
        last = builder.sub(nr_, ir.Constant(i64, 1))
        roff = []
        for r in range(8):
            rr = builder.select(builder.icmp_signed("<", ir.Constant(i64, r), nr_), ir.Constant(i64, r), last)
            roff.append(builder.add(wo_, builder.mul(st_, rr)))
        accs = [cgutils.alloca_once(builder, vty) for _ in range(8)]
        for a in accs:
            builder.store(ir.Constant(vty, [0.0] * 8), a)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vty, [vty, vty, vty]), "llvm.fma.v8f64")
        nblk = builder.sdiv(n_, ir.Constant(i64, 8))
        load = _weights(builder, Wp, f32, vty)
        with cgutils.for_range(builder, nblk) as loop:
            c = builder.mul(loop.index, ir.Constant(i64, 8))
            gv = builder.load(builder.bitcast(builder.gep(gp, [builder.add(go_, c)]), vty.as_pointer()), align=8)
            for a, ro in zip(accs, roff, strict=True):
                builder.store(builder.call(fma, [load(builder.add(ro, c)), gv, builder.load(a)]), a)
        v = [builder.load(a) for a in accs]

        def shuf(x, y, idx):  # type: ignore[no-untyped-def]
            return builder.shuffle_vector(x, y, ir.Constant(ir.VectorType(i32, 8), idx))
        # lanes (2i, 2i+1) of two rows -> one vector: [a0(01) a1(01) a0(23) a1(23) ...]
        s = [builder.fadd(shuf(v[2 * q], v[2 * q + 1], [0, 8, 2, 10, 4, 12, 6, 14]),
                          shuf(v[2 * q], v[2 * q + 1], [1, 9, 3, 11, 5, 13, 7, 15])) for q in range(4)]
        t = [builder.fadd(shuf(s[2 * q], s[2 * q + 1], [0, 1, 8, 9, 4, 5, 12, 13]),
                          shuf(s[2 * q], s[2 * q + 1], [2, 3, 10, 11, 6, 7, 14, 15])) for q in range(2)]
        u = builder.fadd(shuf(t[0], t[1], [0, 1, 2, 3, 8, 9, 10, 11]), shuf(t[0], t[1], [4, 5, 6, 7, 12, 13, 14, 15]))
        scv = builder.load(builder.bitcast(builder.gep(sp, [so_]), vty.as_pointer()), align=8)
        builder.store(builder.fmul(u, scv), builder.bitcast(builder.gep(op, [oo_]), vty.as_pointer()), align=8)
        return context.get_dummy_value()
    return sig, codegen


_dots8, _dots8h = _make_dots8(), _make_dots8(True)


@intrinsic
def _mul8(typingctx, a, ao, b, bo, out, oo):  # type: ignore[no-untyped-def]
    """``out[oo:oo+8] = a[ao:ao+8] * b[bo:bo+8]`` as one 8-lane vector."""
    if not (_is_c1(a) and _is_c1(b) and _is_c1(out)):
        return None
    sig = types.void(a, types.intp, b, types.intp, out, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        vty = ir.VectorType(ir.DoubleType(), 8)

        def vptr(i):  # type: ignore[no-untyped-def]
            p = _data(context, builder, signature.args[i], args[i])
            return builder.bitcast(builder.gep(p, [args[i + 1]]), vty.as_pointer())
        x = builder.fmul(builder.load(vptr(0), align=8), builder.load(vptr(2), align=8))
        builder.store(x, vptr(4), align=8)
        return context.get_dummy_value()
    return sig, codegen


@intrinsic
def _axpy8(typingctx, c, x, xo, y, yo):  # type: ignore[no-untyped-def]
    """``y[yo:yo+8] += c x[xo:xo+8]`` as one 8-lane fused multiply-add."""
    if not (_is_c1(x) and _is_c1(y)):
        return None
    sig = types.void(types.float64, x, types.intp, y, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        vty = ir.VectorType(ir.DoubleType(), 8)
        xp = _vptr(context, builder, signature.args[1], args[1], args[2], vty)
        yp = _vptr(context, builder, signature.args[3], args[3], args[4], vty)
        cv = _splat(builder, args[0], vty)
        fma = cgutils.get_or_insert_function(builder.module, ir.FunctionType(vty, [vty, vty, vty]), "llvm.fma.v8f64")
        builder.store(builder.call(fma, [cv, builder.load(xp, align=8), builder.load(yp, align=8)]), yp, align=8)
        return context.get_dummy_value()
    return sig, codegen


_FLAGS = {"contract"}     # fused multiply-add allowed (more exact, not less); no reassociation
_u = np.uintp             # an index as unsigned: numba then omits the negative-index (wrap-around) test


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FLAGS)
def _matvec(x: Array, xo: int, n: int, W: Array, wo: int, stride: int, b: Array, bo: int, out: Array,
            oo: int, width: int, f32: bool = False) -> None:
    """out[oo:oo+width] = b[bo:bo+width] + x[xo:xo+n] @ W (rows of ``stride``, from ``wo``); ``width`` a
    multiple of 8, in blocks of 32, 16, 8 columns.  ``f32``: ``W`` holds float32 entries two to a slot,
    ``wo`` and ``stride`` count them (:func:`_weights`)."""
    c = 0
    if f32:
        while width - c >= 32:
            _mv32h(x, xo, n, W, wo + c, stride, b, bo + c, out, oo + c)
            c += 32
        if width - c >= 16:
            _mv16h(x, xo, n, W, wo + c, stride, b, bo + c, out, oo + c)
            c += 16
        if width - c >= 8:
            _mv8h(x, xo, n, W, wo + c, stride, b, bo + c, out, oo + c)
        return
    while width - c >= 32:
        _mv32(x, xo, n, W, wo + c, stride, b, bo + c, out, oo + c)
        c += 32
    if width - c >= 16:
        _mv16(x, xo, n, W, wo + c, stride, b, bo + c, out, oo + c)
        c += 16
    if width - c >= 8:
        _mv8(x, xo, n, W, wo + c, stride, b, bo + c, out, oo + c)


_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
#: (expm1(r) - r) / r^2 on |r| <= ln 2 / 2 (x 1.0001), degree 9, highest power first: Chebyshev interpolation
#: in 40-digit arithmetic (mpmath.chebyfit), 1.1e-16 from the function; expm1(r) = r + r^2 p(r) then lies
#: within 0.6 ulp of mpmath's expm1 over the range (the Taylor series to r^13 it replaces: 12 multiply-adds)
_EXPM1_P = (2.510038549551032e-08, 2.7620088445409746e-07, 2.7557268459997064e-06, 2.4801521295954376e-05,
            0.00019841269863053618, 0.0013888888917213717, 0.008333333333330062, 0.04166666666662413,
            0.16666666666666669, 0.5000000000000001)


@intrinsic
def _bits_to_float(typingctx, x):  # type: ignore[no-untyped-def]
    """Reinterpret an int64 bit pattern as a float64 (a vectorisable 2^k)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.bitcast(args[0], context.get_value_type(types.float64))
    return sig, codegen


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FLAGS)
def _expm1(y: float) -> float:
    """exp(y) - 1 for |y| <= 40, branch-free: y = k ln2 + r, |r| <= ln2 / 2, expm1(r) = r + r^2 p(r) with the
    degree-9 polynomial :data:`_EXPM1_P` (0.6 ulp), expm1(y) = (2^k - 1) + 2^k expm1(r) (exact for k = 0)."""
    k = math.floor(y * _INV_LN2 + 0.5)
    r = (y - k * _LN2_HI) - k * _LN2_LO
    p = _EXPM1_P[0]
    p = p * r + _EXPM1_P[1]
    p = p * r + _EXPM1_P[2]
    p = p * r + _EXPM1_P[3]
    p = p * r + _EXPM1_P[4]
    p = p * r + _EXPM1_P[5]
    p = p * r + _EXPM1_P[6]
    p = p * r + _EXPM1_P[7]
    p = p * r + _EXPM1_P[8]
    p = p * r + _EXPM1_P[9]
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


@intrinsic
def _tanh_n(typingctx, a, ao, h, ho, d, do, n):  # type: ignore[no-untyped-def]
    """``h[ho:ho+n] = tanh(a[ao:ao+n])``, ``d[do:do+n] = 1 - h^2`` in 8-lane vectors (n a multiple of 8): the
    algorithm of :func:`_tanh` (|x| clipped at 20, e = expm1(2|x|) by the ln 2 reduction and the polynomial
    :data:`_EXPM1_P`, e / (e + 2), the sign of x) in fused multiply-adds, the constants held in registers."""
    if not (_is_c1(a) and _is_c1(h) and _is_c1(d)):
        return None
    sig = types.void(a, types.intp, h, types.intp, d, types.intp, types.intp)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        aa, ao_, ha, ho_, da, do_, n_ = args
        dbl = ir.DoubleType()
        vty = ir.VectorType(dbl, 8)
        ity = ir.VectorType(ir.IntType(64), 8)
        ap, hp, dp = (_data(context, builder, signature.args[k], args[k]) for k in (0, 2, 4))

        def fn(name, k):  # type: ignore[no-untyped-def]
            return cgutils.get_or_insert_function(builder.module, ir.FunctionType(vty, [vty] * k), f"llvm.{name}.v8f64")

        def c(v):  # type: ignore[no-untyped-def]
            return ir.Constant(vty, [float(v)] * 8)
        fma = fn("fma", 3)
        with cgutils.for_range(builder, builder.sdiv(n_, ir.Constant(n_.type, 8))) as loop:
            j = builder.mul(loop.index, ir.Constant(n_.type, 8))

            def vptr(base, off):  # type: ignore[no-untyped-def]
                return builder.bitcast(builder.gep(base, [builder.add(off, j)]), vty.as_pointer())
            x = builder.load(vptr(ap, ao_), align=8)
            ax = builder.call(fn("minnum", 2), [builder.call(fn("fabs", 1), [x]), c(20.0)])
            y = builder.fmul(ax, c(2.0))
            k = builder.call(fn("floor", 1), [builder.call(fma, [y, c(_INV_LN2), c(0.5)])])
            nk = builder.fneg(k)
            r = builder.call(fma, [nk, c(_LN2_HI), y])
            r = builder.call(fma, [nk, c(_LN2_LO), r])
            p = c(_EXPM1_P[0])
            for coef in _EXPM1_P[1:]:
                p = builder.call(fma, [p, r, c(coef)])
            q = builder.call(fma, [builder.fmul(r, r), p, r])                            # expm1(r)
            # 2^k (0 <= k <= 58): k + 1.5 2^52 holds k in its low mantissa bits, (those + 1023) << 52 is the
            # exponent field (AVX2 has no vector float64 -> int64 conversion: fptosi would be 8 scalar ones)
            ki = builder.bitcast(builder.fadd(k, c(6755399441055744.0)), ity)
            bits = builder.shl(builder.add(ki, ir.Constant(ity, [1023] * 8)), ir.Constant(ity, [52] * 8))
            two_k = builder.bitcast(bits, vty)
            e = builder.call(fma, [two_k, q, builder.fsub(two_k, c(1.0))])
            t = builder.call(fn("copysign", 2), [builder.fdiv(e, builder.fadd(e, c(2.0))), x])
            builder.store(t, vptr(hp, ho_), align=8)
            builder.store(builder.call(fma, [builder.fneg(t), t, c(1.0)]), vptr(dp, do_), align=8)
        return context.get_dummy_value()
    return sig, codegen


@njit(cache=True, inline="always", error_model="numpy", fastmath=_FLAGS)
def _activate_at(code: int, w: Array, ao: int, ho: int, do: int, n: int) -> None:
    """w[ho:ho+n] = act(w[ao:ao+n]), w[do:do+n] = act'(...) (``n`` a multiple of 8): tanh by :func:`_tanh_n`,
    the others by :func:`_activate`."""
    if code == 0:
        _tanh_n(w, ao, w, ho, w, do, n)
    else:
        _activate(code, w[ao:ao + n], w[ho:ho + n], w[do:do + n], n)


@njit(cache=True, error_model="numpy", fastmath=_FLAGS)
def evaluate(alpha: Array, ints: IntArray, F: Array, lengths: Array, L: Array, jacobian: bool) -> bool:
    """Lengths ``lengths`` (m,) [m] and Jacobian ``L`` (m, nv) [m/rad], written in place, at ``alpha`` (nq,)
    (Eq. 4.44, 4.58, 4.61; see the module docstring); returns whether ``alpha`` lies outside the sampled box
    of the chart.  ``jacobian=False`` skips the derivatives (``L`` is then left untouched)."""
    I = ints                                                     # noqa: E741
    nc, n_in, nv, m = I[_NC], I[_NIN], I[_NV], I[_M]
    ne = n_in + 2
    dmax, nmono, m8 = I[_DMAX], I[_NMONO], I[_M8]
    hmax, nlmax = I[_HMAX], I[_NLMAX]
    ncst = I[_NCST] if jacobian else m8
    # the work row: inputs E | powers | monomials | polynomial row | d l / d E (m, ne) | 8 ones | per network
    # of a batch a slot (layers' activations and act', pre-activation, two gradient rows, its inputs)
    w = np.empty(I[_NWORK])
    oE = 0
    oP = oE + ne
    oMo = oP + nc * (dmax + 1)
    oPo = oMo + nmono
    oG = oPo + m8                                                # d l / d E transposed (ne, m8): its first nc
    oLT = oG + ne * m8                                           # rows are the polynomial row's gradients
    oOne = oLT + nv * m8                                         # 8 ones (the first layer's unit scale)
    oS = oOne + 8                                                # the slots of a batch's networks
    sH = 0                                                       # in a slot: activations per layer
    sD = sH + (nlmax + 1) * hmax                                 # act' per layer
    sA = sD + (nlmax + 1) * hmax                                 # pre-activation
    sGa = sA + hmax                                              # two gradient rows
    sGb = sGa + hmax
    sX = sGb + hmax                                              # the inputs the first layer uses
    sS = sX + ne
    for j in range(8):
        w[oOne + j] = 1.0
    # -- inputs, internal order: chart variables, the other inputs, 1, 0
    ic = 0
    io = nc
    jo = I[_I_JOINTS]
    for jj in range(I[_NJ]):
        kind, iq, ig = I[jo + 3 * jj], I[jo + 3 * jj + 1], I[jo + 3 * jj + 2]
        if kind == 0:
            qx, qy, qz, qw = alpha[iq], alpha[iq + 1], alpha[iq + 2], alpha[iq + 3]
            g = I[_F_JG] + 16 * ig
            wq = qx * F[g] + qy * F[g + 4] + qz * F[g + 8] + qw * F[g + 12]
            x1 = qx * F[g + 1] + qy * F[g + 5] + qz * F[g + 9] + qw * F[g + 13]
            y1 = qx * F[g + 2] + qy * F[g + 6] + qz * F[g + 10] + qw * F[g + 14]
            z1 = qx * F[g + 3] + qy * F[g + 7] + qz * F[g + 11] + qw * F[g + 15]
            nrm = math.sqrt(wq * wq + x1 * x1 + y1 * y1 + z1 * z1)
            if wq < 0.0:
                nrm = -nrm
            wq, x1, y1, z1 = wq / nrm, x1 / nrm, y1 / nrm, z1 / nrm
            w[ic], w[ic + 1], w[ic + 2] = x1, y1, z1
            ic += 3
            w[io] = wq
            w[io + 1] = 1 - 2 * (y1 * y1 + z1 * z1)
            w[io + 2] = 2 * (x1 * y1 - wq * z1)
            w[io + 3] = 2 * (x1 * z1 + wq * y1)
            w[io + 4] = 2 * (x1 * y1 + wq * z1)
            w[io + 5] = 1 - 2 * (x1 * x1 + z1 * z1)
            w[io + 6] = 2 * (y1 * z1 - wq * x1)
            w[io + 7] = 2 * (x1 * z1 - wq * y1)
            w[io + 8] = 2 * (y1 * z1 + wq * x1)
            w[io + 9] = 1 - 2 * (x1 * x1 + y1 * y1)
            io += 10
        else:
            q = alpha[iq]
            w[ic] = q
            ic += 1
            if kind == 1:
                w[io] = math.cos(q)
                w[io + 1] = math.sin(q)
                io += 2
    w[n_in] = 1.0
    w[n_in + 1] = 0.0
    # -- the polynomials: powers of z, monomials, then values and chart gradients in one product
    outside = False
    d1 = dmax + 1
    for j in range(nc):
        z = (w[_u(j)] - F[I[_F_CENTER] + j]) * F[I[_F_ISCALE] + j]
        if z < F[I[_F_ZLO] + j] or z > F[I[_F_ZHI] + j]:
            outside = True
        p0 = oP + j * d1
        w[_u(p0)] = 1.0
        for e in range(1, d1):
            w[_u(p0 + e)] = w[_u(p0 + e - 1)] * z
    po = I[_I_PIDX]
    for t in range(nmono):
        w[_u(oMo + t)] = w[_u(oP + I[_u(po + t)])]
    for j in range(1, nc):
        for t in range(nmono):
            w[_u(oMo + t)] *= w[_u(oP + I[_u(po + j * nmono + t)])]
    for c in range(ncst):
        w[_u(oPo + c)] = 0.0
    _matvec(w, oMo, nmono, F, I[_F_CST], I[_NCST], w, oPo, w, oPo, ncst)
    for i in range(m):
        lengths[_u(i)] = w[_u(oPo + i)]
    if jacobian:
        for j in range(nc * m8, ne * m8):
            w[_u(oG + j)] = 0.0
    # -- the networks, a batch of networks of one structure at a time (independent chains side by side,
    #    their weights stay in L1 for the backward pass): forward, then reverse mode per output
    to, ntw, bt = I[_I_NETS], I[_NTW], I[_I_BATCH]
    for bi in range(I[_NBATCH]):
        k0, nb = I[_u(bt + 2 * bi)], I[_u(bt + 2 * bi + 1)]
        r0 = to + k0 * ntw
        code, nl, no = I[_u(r0 + _T_ACT)], I[_u(r0 + _T_NL)], I[_u(r0 + _T_NO)]
        h0, f32 = I[_u(r0 + _T_H)], I[_u(r0 + _T_F32)] == 1
        per = 2 if f32 else 1                                    # hidden weights per float64 slot
        for b in range(nb):                                      # first layer: bias (h0), weights (nr, h0)
            row, sb = r0 + b * ntw, oS + b * sS
            nr, ro, wb = I[_u(row + _T_NR)], I[_u(row + _T_ROWS)], I[_u(row + _T_W)]
            for r in range(nr):                                  # (unsigned indices: no wrap-around test)
                w[_u(sb + sX + r)] = w[_u(I[_u(ro + r)])]
            _matvec(w, sb + sX, nr, F, wb + h0, h0, F, wb, w, sb + sA, h0)
        for b in range(nb):
            sb = oS + b * sS
            _activate_at(code, w, sb + sA, sb + sH, sb + sD, h0)
        lay = 0                                                  # offset of the layer from the hidden block
        hin = h0
        for li in range(nl):
            hout = I[_u(r0 + _T_H + 1 + li)]
            for b in range(nb):
                row, sb = r0 + b * ntw, oS + b * sS
                wl = I[_u(row + _T_W)] + h0 * (1 + I[_u(row + _T_NR)]) + lay
                _matvec(w, sb + sH + li * hmax, hin, F, (wl + hout) * per, hout, F, wl, w, sb + sA, hout, f32)
            for b in range(nb):
                sb = oS + b * sS
                _activate_at(code, w, sb + sA, sb + sH + (li + 1) * hmax, sb + sD + (li + 1) * hmax, hout)
            lay += hout + hin * hout // per
            hin = hout
        # outputs: h_last . Wout[:, o] (the output bias is in the polynomials' constant)
        for o in range(no):
            for b in range(nb):
                row, sb = r0 + b * ntw, oS + b * sS
                wo = I[_u(row + _T_W)] + h0 * (1 + I[_u(row + _T_NR)]) + lay + o * hin
                lengths[I[_u(I[_u(row + _T_OROW)] + o)]] += _dot(F, wo, w, sb + sH + nl * hmax, hin)
            if not jacobian:
                continue
            # backward: g = Wout[:, o] * act'(last), then through the hidden layers, then the first layer
            for b in range(nb):
                row, sb = r0 + b * ntw, oS + b * sS
                wo = I[_u(row + _T_W)] + h0 * (1 + I[_u(row + _T_NR)]) + lay + o * hin
                for j in range(0, hin, 8):
                    _mul8(F, wo + j, w, sb + sD + nl * hmax + j, w, sb + sGa + j)
            layt = lay
            hcur = hin
            ga, gb = sGa, sGb                                    # the gradient row, the next one
            for li in range(nl - 1, -1, -1):
                hprev = I[_u(r0 + _T_H + li)]
                layt -= hcur + hprev * hcur // per               # the layer's block: bias, then (hprev, hcur)
                for b in range(nb):
                    row, sb = r0 + b * ntw, oS + b * sS
                    wt = (I[_u(row + _T_W)] + h0 * (1 + I[_u(row + _T_NR)]) + layt + hcur) * per
                    for ix in range(0, hprev, 8):
                        if f32:
                            _dots8h(F, wt + ix * hcur, hcur, hcur, 8, w, sb + ga, w, sb + sD + li * hmax + ix, w,
                                    sb + gb + ix)
                        else:
                            _dots8(F, wt + ix * hcur, hcur, hcur, 8, w, sb + ga, w, sb + sD + li * hmax + ix, w,
                                   sb + gb + ix)
                ga, gb = gb, ga
                hcur = hprev
            for b in range(nb):
                row, sb = r0 + b * ntw, oS + b * sS
                nr, ro, w0 = I[_u(row + _T_NR)], I[_u(row + _T_ROWS)], I[_u(row + _T_W)] + h0
                gi = oG + I[_u(I[_u(row + _T_OROW)] + o)]
                for r in range(0, nr, 8):
                    _dots8(F, w0 + r * h0, h0, h0, min(8, nr - r), w, sb + ga, w, oOne, w, sb + gb)
                    for t in range(min(8, nr - r)):
                        w[_u(gi + I[_u(ro + r + t)] * m8)] += w[_u(sb + gb + t)]
    # -- L = d lengths / d inputs . d inputs / d v, dE/dv sparse: (input p, direction k, source q, sign)
    if jacobian:
        for j in range(nv * m8):
            w[_u(oLT + j)] = 0.0
        de, fs = I[_I_DE], I[_F_DE]
        for t in range(I[_NDE]):
            p, kv, src = I[_u(de + 3 * t)], I[_u(de + 3 * t + 1)], I[_u(de + 3 * t + 2)]
            c = F[_u(fs + t)] * w[_u(src)]
            for j in range(0, m8, 8):
                _axpy8(c, w, oG + p * m8 + j, w, oLT + kv * m8 + j)
        for i in range(m):
            for kv in range(nv):
                L[i, kv] = w[_u(oLT + kv * m8 + i)]
    return outside


def _pad(n: int) -> int:
    return -(-n // LANES) * LANES


def pack(joints: list[tuple[int, int, tuple[float, ...]]], Ptan: Array, center: list[float],
         iscale: list[float], z_lo: list[float], z_hi: list[float], pidx: IntArray, dmax: int, Cst: Array,
         stacks: list[tuple[str, Array, list[tuple[Array, Array]], Array, IntArray]], n_in: int,
         nv: int, f32: bool = True) -> Packed:
    """The kernel's tables from the single-pose plan of :meth:`msk.fit.model.MuscleModel._prepare_single`.

    ``Ptan`` (nv ne, ne): d inputs / d v as a matrix acting on the input row; ``Cst`` (nc + 1, m, n_mono):
    the polynomials' chart gradients, then values; ``stacks``: per MLP stack (activation, W0 (ne, G H0) in
    the internal input order with the bias row at ``n_in``, hidden layers [(W (G, H_i, H_i+1), b (G,
    H_i+1))], Wout (G, H_last, o), rows (G, o)).  Layer widths are padded with zero neurons to a multiple of
    :data:`LANES`; rows of the first layer that are exactly zero (inputs of joints the muscle does not
    span) are left out.  ``f32``: hidden layers whose weights are all float32 numbers are stored as float32
    (the results are the same bits; False stores every weight as float64).
    """
    ne = n_in + 2
    nc = len(center)
    m = Cst.shape[1]
    nmono = Cst.shape[2]
    m8 = _pad(m)
    ncst = m8 * (1 + nc)
    # polynomial matrix (n_mono, ncst): values, then d/dchart_j at m8 (1 + j) + i
    CstT = np.zeros((nmono, ncst))
    CstT[:, :m] = Cst[nc].T
    for j in range(nc):
        CstT[:, m8 * (1 + j):m8 * (1 + j) + m] = Cst[j].T
    # dE/dv, sparse: Ptan[k ne + p, q] != 0 -> (p, k, q, value)
    de_i, de_f = [], []
    P3 = np.asarray(Ptan, dtype=float).reshape(nv, ne, ne)
    for k, p, q in zip(*np.nonzero(P3), strict=True):
        if p < n_in:
            de_i += [int(p), int(k), int(q)]
            de_f.append(float(P3[k, p, q]))
    jt, jG = [], []
    for kind, iq, g in joints:
        jt += [kind, iq, len(jG) if kind == 0 else 0]
        if kind == 0:
            jG.append(np.asarray(g, dtype=float).reshape(16))
    # the networks
    nl_max = max((len(st[2]) for st in stacks), default=0)
    ntw = _T_H + nl_max + 1
    table, rows_i, orow_i, blocks = [], [], [], []
    hmax = LANES
    for act, W0, hidden, Wout, rows in stacks:
        G, _, no = Wout.shape
        h0 = W0.shape[1] // G
        sizes = [h0] + [w.shape[2] for w, _ in hidden]
        padded = [_pad(s) for s in sizes]
        hmax = max(hmax, *padded)
        # hidden layers trained in float32 (msk.fit.mlp) and exported unchanged are stored as float32:
        # half the bytes to bring from L2 at every call, widened exactly (the results are the same bits)
        half = f32 and bool(hidden) and all(np.array_equal(np.asarray(w, dtype=np.float32), w) for w, _ in hidden)
        for g in range(G):
            Wg = W0[:, g * h0:(g + 1) * h0]
            used = [r for r in range(ne) if r != n_in and np.any(Wg[r] != 0.0)]
            blk = [np.pad(Wg[n_in], (0, padded[0] - h0))]                          # the bias row
            blk += [np.pad(Wg[used], ((0, 0), (0, padded[0] - h0))).ravel()]
            for li, (w, b) in enumerate(hidden):
                hi_, ho = sizes[li], sizes[li + 1]
                blk.append(np.pad(np.asarray(b[g], dtype=float).ravel(), (0, padded[li + 1] - ho)))
                wg = np.pad(w[g], ((0, padded[li] - hi_), (0, padded[li + 1] - ho))).ravel()
                blk.append(wg.astype(np.float32).view(np.float64) if half else wg)
            blk.append(np.pad(np.asarray(Wout[g], dtype=float).T, ((0, 0), (0, padded[-1] - sizes[-1]))).ravel())
            table.append([ACT_CODES[act], len(hidden), len(used), len(rows_i), sum(b.size for b in blocks),
                          no, len(orow_i), int(half)] + padded + [0] * (nl_max + 1 - len(padded)))
            rows_i += used
            orow_i += [int(r) for r in np.asarray(rows[g]).ravel()]
            blocks += blk
    # batches: consecutive networks of one structure (activation, layers, widths, outputs), up to BATCH of
    # them and BATCH_BYTES of weights
    batches: list[list[int]] = []
    nbytes = []
    for k, t in enumerate(table):
        end = table[k + 1][_T_W] if k + 1 < len(table) else sum(b.size for b in blocks)
        nbytes.append(8 * (end - t[_T_W]))

    def key(t: list[int]) -> list[int]:
        return [t[_T_ACT], t[_T_NL], t[_T_NO], t[_T_F32]] + t[_T_H:]
    for k, t in enumerate(table):
        last = batches[-1] if batches else None
        if (last is not None and len(last) < BATCH and key(table[last[0]]) == key(t)
                and sum(nbytes[i] for i in last) + nbytes[k] <= (BATCH_BYTES_F32 if t[_T_F32] else BATCH_BYTES)):
            last.append(k)
        else:
            batches.append([k])
    # the float table
    fparts: list[Array] = []

    def fput(a: Array | list[float]) -> int:
        off = sum(x.size for x in fparts)
        fparts.append(np.asarray(a, dtype=float).ravel())
        return off
    f_jg = fput(np.array(jG).ravel() if jG else np.zeros(0))
    f_center, f_iscale, f_zlo, f_zhi = fput(center), fput(iscale), fput(z_lo), fput(z_hi)
    f_cst = fput(CstT)
    f_de = fput(de_f)
    f_w = fput(np.zeros(0))
    for b in blocks:
        fput(b)
    flts = np.ascontiguousarray(np.concatenate(fparts)) if fparts else np.zeros(0)
    # the int table
    i_joints = _HEADER
    i_pidx = i_joints + len(jt)
    i_nets = i_pidx + pidx.size
    i_rows = i_nets + len(table) * ntw
    i_orow = i_rows + len(rows_i)
    i_de = i_orow + len(orow_i)
    i_batch = i_de + len(de_i)
    for t in table:
        t[_T_ROWS] += i_rows
        t[_T_W] += f_w
        t[_T_OROW] += i_orow
    slot = 2 * (nl_max + 1) * hmax + 3 * hmax + ne
    nwork = ne + nc * (dmax + 1) + nmono + m8 * (1 + ne + nv) + 8 + max((len(b) for b in batches), default=0) * slot
    header = [0] * _HEADER
    for key, val in ((_NJ, len(joints)), (_NC, nc), (_NIN, n_in), (_NV, nv), (_M, m), (_DMAX, dmax),
                     (_NMONO, nmono), (_NCST, ncst), (_M8, m8), (_NNETS, len(table)), (_NTW, ntw),
                     (_HMAX, hmax), (_NLMAX, nl_max), (_I_JOINTS, i_joints), (_I_PIDX, i_pidx),
                     (_I_NETS, i_nets), (_NDE, len(de_f)), (_I_DE, i_de), (_F_JG, f_jg), (_F_CENTER, f_center),
                     (_F_ISCALE, f_iscale), (_F_ZLO, f_zlo), (_F_ZHI, f_zhi), (_F_CST, f_cst), (_F_DE, f_de),
                     (_NWORK, nwork), (_NBATCH, len(batches)), (_I_BATCH, i_batch)):
        header[key] = int(val)
    ints = np.array(header + jt + np.asarray(pidx, dtype=np.int64).ravel().tolist()
                    + [x for t in table for x in t] + rows_i + orow_i + de_i
                    + [x for b in batches for x in (b[0], len(b))], dtype=np.int64)
    return Packed(ints=ints, flts=flts, m=int(m), nv=int(nv))


def multiply_adds(packed: Packed, jacobian: bool = True) -> int:
    """The multiply-adds one :func:`evaluate` does on ``packed`` (padded widths; the polynomial product, the
    networks' layers and, with ``jacobian``, their backward passes and the velocity map): the arithmetic
    the benchmarks compare the kernel's time with."""
    I = packed.ints                                                    # noqa: E741
    m8 = int(I[_M8])
    total = int(I[_NMONO]) * (int(I[_NCST]) if jacobian else m8)
    for k in range(int(I[_NNETS])):
        row = int(I[_I_NETS]) + k * int(I[_NTW])
        nl, nr, no = int(I[row + _T_NL]), int(I[row + _T_NR]), int(I[row + _T_NO])
        h = [int(I[row + _T_H + li]) for li in range(nl + 1)]
        hidden = sum(a * b for a, b in zip(h[:-1], h[1:], strict=True))
        total += nr * h[0] + hidden + no * h[-1]
        if jacobian:
            total += no * (hidden + nr * h[0] + h[-1])
    if jacobian:
        total += int(I[_NDE]) * m8
    return total
