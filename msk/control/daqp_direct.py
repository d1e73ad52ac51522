"""daqp's C solver called from compiled code, without its Python extension's argument handling.

daqp's Python extension carries the C library and exports its functions.  msk calls the ones ``daqp.Model``
calls -- ``setup_daqp`` on the first solve, then ``daqp_update_ldp`` with the new constraint rows, bounds
and senses and ``daqp_solve`` -- from a numba kernel, at addresses it is given (:func:`functions`,
:func:`call_setup`, :func:`call_update`, :func:`call_solve`: the addresses are arguments, so numba's cache
holds none), on small structs whose pointers are written once (:class:`DirectProblem`): a force
distribution's fill, solve and finish are then one compiled call
(:func:`msk.control.force_distribution._daqp_direct_solve`), the same arithmetic as ``daqp.Model``'s.

The structs' layouts are those of daqp 0.11.0, read off its machine code (``objdump -d`` of the extension:
``setup_daqp_main`` reads ``m`` at byte 4, ``sense`` at 56, ``break_points`` at 64, ``nh`` at 72,
``problem_type`` at 76, the workspace's ``settings`` at byte 224; ``daqp_quadprog`` writes the exit flag at
byte 32 of the result and passes the setup time's address at byte 56, and keeps its workspace in a frame of
336 bytes; ``daqp_extract_result`` writes ``x`` through byte 0, ``lam`` through byte 8, the objective at
16); they agree with daqp's ``daqp.pxd``:

    DAQPProblem: int n, m, ms; double *H, *f, *A, *bupper, *blower; int *sense; int *break_points;
                 int nh, problem_type
    DAQPResult:  double *x, *lam; double fval, soft_slack; int exitflag, iter, nodes;
                 double solve_time, setup_time

The workspace itself stays opaque (zero-filled, at most 336 bytes: 1 kB allocated).  So the direct calls
are used with that version only (:data:`VERIFIED`); with any other, :func:`functions` returns None and
msk uses ``daqp.Model``.  The forces and multipliers equal ``daqp.solve``'s and ``daqp.Model``'s to the bit
(tests/control/test_daqp_direct.py).
"""

from __future__ import annotations

import ctypes
import weakref
from importlib import metadata
from typing import Any, NamedTuple

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

#: daqp versions whose struct layouts msk has checked (see the module docstring)
VERIFIED = ("0.11.0",)
#: the sizes msk allocates [int64 words]: DAQPProblem is 80 bytes, DAQPResult 64, DAQPWorkspace at most 336
#: (``daqp_quadprog`` keeps one in its 336-byte stack frame); zero-filled beyond
PROBLEM_WORDS, RESULT_WORDS, WORKSPACE_WORDS = 16, 8, 128
#: the result's exit flag as an int32 index (byte 32)
EXITFLAG = 8
#: ``daqp_update_ldp``'s mask for new constraint rows, bounds and senses (DAQP_UPDATE_M | _d | _sense), what
#: ``daqp.Model.update(A=, bupper=, blower=, sense=)`` passes
UPDATE_A_B_SENSE = 2 | 8 | 16


class Functions(NamedTuple):
    """daqp's C functions (what ``daqp.Model`` calls): the addresses of ``setup_daqp``, ``daqp_update_ldp`` and
    ``daqp_solve`` for compiled code (:func:`call_setup`, :func:`call_update`, :func:`call_solve`: numba's own
    calls of a ctypes function passed as an argument build its type at every call, about 150 us), and
    ``free_workspace(work)``, ``free_ldp(work)`` as ctypes functions of an address, for the clean-up."""

    setup_address: int
    update_address: int
    solve_address: int
    free_workspace: Any
    free_ldp: Any


def _i64(builder, value):  # type: ignore[no-untyped-def]
    return builder.sext(value, ir.IntType(64)) if value.type.width < 64 else value


@intrinsic
def call_setup(typingctx, fn, problem, work, setup_time):  # type: ignore[no-untyped-def]
    """``int setup_daqp(DAQPProblem*, DAQPWorkspace*, double*)`` at the address ``fn`` (integers)."""
    if not all(isinstance(t, types.Integer) for t in (fn, problem, work, setup_time)):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.IntType(32), [i64, i64, i64])
        f = builder.inttoptr(_i64(builder, args[0]), fnty.as_pointer())
        return builder.call(f, [_i64(builder, a) for a in args[1:]])
    return types.int32(fn, problem, work, setup_time), codegen


@intrinsic
def call_update(typingctx, fn, mask, work, problem):  # type: ignore[no-untyped-def]
    """``int daqp_update_ldp(int mask, DAQPWorkspace*, DAQPProblem*)`` at the address ``fn``."""
    if not all(isinstance(t, types.Integer) for t in (fn, mask, work, problem)):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i32, i64 = ir.IntType(32), ir.IntType(64)
        fnty = ir.FunctionType(i32, [i32, i64, i64])
        f = builder.inttoptr(_i64(builder, args[0]), fnty.as_pointer())
        return builder.call(f, [builder.trunc(_i64(builder, args[1]), i32), _i64(builder, args[2]),
                                _i64(builder, args[3])])
    return types.int32(fn, mask, work, problem), codegen


@intrinsic
def call_solve(typingctx, fn, result, work):  # type: ignore[no-untyped-def]
    """``void daqp_solve(DAQPResult*, DAQPWorkspace*)`` at the address ``fn``."""
    if not all(isinstance(t, types.Integer) for t in (fn, result, work)):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i64 = ir.IntType(64)
        fnty = ir.FunctionType(ir.VoidType(), [i64, i64])
        f = builder.inttoptr(_i64(builder, args[0]), fnty.as_pointer())
        builder.call(f, [_i64(builder, a) for a in args[1:]])
        return context.get_dummy_value()
    return types.void(fn, result, work), codegen


_FUNCTIONS: list[Functions | None] = []


def functions() -> Functions | None:
    """daqp's C functions (:class:`Functions`), or None when the installed daqp is not a :data:`VERIFIED`
    version or does not export them."""
    if not _FUNCTIONS:
        fns = None
        try:
            if metadata.version("daqp") in VERIFIED:
                import daqp

                lib = ctypes.CDLL(daqp.__file__)
                addresses = [int(ctypes.cast(getattr(lib, name), ctypes.c_void_p).value or 0)
                             for name in ("setup_daqp", "daqp_update_ldp", "daqp_solve")]
                frees = [getattr(lib, name) for name in ("free_daqp_workspace", "free_daqp_ldp")]
                for fn in frees:
                    fn.argtypes, fn.restype = [ctypes.c_uint64], None
                fns = Functions(*addresses, *frees)
        except (metadata.PackageNotFoundError, OSError, AttributeError):
            fns = None
        _FUNCTIONS.append(fns)
    return _FUNCTIONS[0]


def _release(fns: Functions, work: NDArray[np.int64], ready: NDArray[np.intc]) -> None:
    """Free what ``setup_daqp`` allocated in ``work`` (as ``daqp.Model`` does when it is deleted)."""
    if ready[0]:
        ready[0] = 0
        fns.free_workspace(work.ctypes.data)
        fns.free_ldp(work.ctypes.data)


class DirectProblem:
    """One problem shape's structs for daqp's C solver: ``min 1/2 x^T H x + f^T x`` s.t. ``bl <= x <= bu``
    for the first ``n`` rows (simple bounds) and ``bl <= A x <= bu`` for the others, ``sense`` daqp's
    constraint states; a workspace that ``setup_daqp`` fills on the first solve (``ready[0]`` then 1) and that
    later solves update (:data:`UPDATE_A_B_SENSE`), freed with this object.  The arrays are kept (the structs
    hold their addresses): their contents may change between solves, the arrays themselves must not.  The
    solution lands in ``x`` and ``lam`` (every row's multiplier), the exit flag in ``flags[EXITFLAG]``."""

    def __init__(self, fns: Functions, H: NDArray[np.float64], f: NDArray[np.float64], A: NDArray[np.float64],
                 bu: NDArray[np.float64], bl: NDArray[np.float64], sense: NDArray[np.intc]) -> None:
        n, rows = H.shape[0], bu.shape[0]
        for name, a, dt in (("H", H, np.float64), ("f", f, np.float64), ("A", A, np.float64),
                            ("bu", bu, np.float64), ("bl", bl, np.float64), ("sense", sense, np.intc)):
            if a.dtype != dt or not a.flags.c_contiguous:
                raise ValueError(f"DirectProblem: {name} must be a C-contiguous {np.dtype(dt).name} array")
        if H.shape != (n, n) or f.shape != (n,) or A.shape != (rows - n, n) or bl.shape != (rows,) \
                or sense.shape != (rows,):
            raise ValueError("DirectProblem: H (n, n), f (n,), A (rows - n, n), bu, bl, sense (rows,)")
        self.fns = fns
        self._keep = (H, f, A, bu, bl, sense)
        self.x = np.zeros(n)
        self.lam = np.zeros(rows)
        self.problem = np.zeros(PROBLEM_WORDS, dtype=np.int64)
        words = self.problem.view(np.int32)
        words[0], words[1], words[2] = n, rows, n                   # n, m, ms (the bounds come first)
        for k, a in enumerate((H, f, A, bu, bl, sense)):            # bytes 16 .. 56
            self.problem[2 + k] = a.ctypes.data
        self.result = np.zeros(RESULT_WORDS, dtype=np.int64)
        self.result[0], self.result[1] = self.x.ctypes.data, self.lam.ctypes.data
        self.flags = self.result.view(np.int32)
        self.work = np.zeros(WORKSPACE_WORDS, dtype=np.int64)      # settings NULL: setup allocates the defaults
        self.ready = np.zeros(1, dtype=np.intc)
        self.problem_address = int(self.problem.ctypes.data)
        self.result_address = int(self.result.ctypes.data)
        self.work_address = int(self.work.ctypes.data)
        weakref.finalize(self, _release, fns, self.work, self.ready)
