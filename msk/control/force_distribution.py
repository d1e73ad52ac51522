"""Muscle force distribution: the quadratic program of Eq. 5.28-5.29, built, then solved.

Find the muscle forces f [N] (m,) that produce the joint torques tau [Nm] (nv,) with the least
(weighted) force:

    min_f ||W f||^2   subject to   -L^T(alpha) f = tau   (Eq. 4.52),   f_min <= f <= f_max

``W = diag(weights)`` (Section 8.2 notes that the objective shapes the distribution; the thesis uses
``W = I``, i.e. G = diag(2) in Eq. 5.29).  As a qpsolvers problem ``min 1/2 f^T P f + q^T f`` this is
``P = 2 W^2``, ``q = 0``, ``A = -L^T``, ``b = tau``, ``lb = f_min``, ``ub = f_max``.

    problem = build_force_problem(L, tau, f_min, f_max)      # inspectable: P, q, A, b, lb, ub
    solution = solve_force_distribution(problem)            # ForceSolution(f, feasible, fallback_used, ...)

    distributor = ForceDistributor.from_robot(robot)        # the 200 Hz form: prebuilt, counts fallbacks
    solution = distributor.solve(L, tau)

Solvers (``solver``, control.toml ``[force_distribution] solver``): ``quadprog`` (the Goldfarb-Idnani dual
method the thesis uses) and ``proxsuite`` (ProxQP) through qpsolvers, ``daqp`` (a dual active-set method
that takes the bounds natively) called directly in the 200 Hz form :class:`ForceDistributor`, on buffers
built once (qpsolvers' own daqp interface, which :func:`solve_force_distribution` uses, re-stacks the
constraints every call: 16 us against 6.6 us on the Anthrob): its C functions from the solve kernel where
the installed daqp's structs are known (:mod:`msk.control.daqp_direct`), else a kept ``daqp.Model``.
``warm_start``: daqp starts from the previous solve's active set, proxsuite from its forces; quadprog has no
warm start.  When the pose
makes the program infeasible (the torque cannot be produced within the force bounds) or the solver fails,
the result is the **fallback**: the bounded least-squares force closest to the requested torque,

    min_f ||-L^T f - tau||^2 + (lambda ||W f||)^2   subject to   f_min <= f <= f_max

(``lambda`` tiny, so among the closest forces the small ones win), solved by daqp as the bounded QP of its
normal equations (``scipy.optimize.lsq_linear``, BVLS, where daqp finds no finite optimum; the solution's
``solver`` is ``lsq_linear`` for the fallback either way) and flagged ``fallback_used`` with its residual
torque.  Never a silent zero.
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import daqp
import numpy as np
import qpsolvers
from numba import njit
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import lsq_linear

from msk.control.daqp_direct import (
    EXITFLAG,
    UPDATE_A_B_SENSE,
    DirectProblem,
    call_setup,
    call_solve,
    call_update,
    functions,
)
from msk.core.arrays import frozen as _ro
from msk.core.errors import FaultError, InputError

if TYPE_CHECKING:
    from msk.model.robot import Robot

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
log = logging.getLogger(__name__)

#: A QP solution counts as meeting the torque constraint if ||-L^T f - tau|| <= TORQUE_TOL (1 + ||tau||).
TORQUE_TOL = 1e-6
#: A force within BOUND_TOL [N] of a bound counts as at that bound (``active_lower``/``active_upper``).
BOUND_TOL = 1e-6
#: lambda of the fallback's regulariser, relative to the largest singular value of L.
FALLBACK_REGULARIZATION = 1e-4


@dataclass(frozen=True, eq=False)
class ForceProblem:
    """The QP of Eq. 5.28 in qpsolvers' form: min 1/2 f^T P f + q^T f s.t. A f = b, lb <= f <= ub.

    ``P`` (m, m) = 2 diag(weights)^2, ``q`` (m,) = 0, ``A`` (nv, m) = -L^T [m], ``b`` (nv,) = tau [Nm],
    ``lb``/``ub`` (m,) = f_min/f_max [N], ``weights`` (m,) the diagonal of W.  Arrays are read-only.
    """

    P: Array
    q: Array
    A: Array
    b: Array
    lb: Array
    ub: Array
    weights: Array

    @property
    def m(self) -> int:
        """Number of muscles."""
        return int(self.P.shape[0])

    @property
    def nv(self) -> int:
        """Number of joint velocity components (torque constraints)."""
        return int(self.A.shape[0])

    def to_qpsolvers(self) -> qpsolvers.Problem:
        """The same problem as a :class:`qpsolvers.Problem` (with writable copies: quadprog's Cython
        interface rejects read-only buffers)."""
        return qpsolvers.Problem(self.P.copy(), self.q.copy(), A=self.A.copy(), b=self.b.copy(),
                                 lb=self.lb.copy(), ub=self.ub.copy())

    def residual(self, f: ArrayLike) -> float:
        """||-L^T f - tau|| = ||A f - b|| [Nm]."""
        return float(np.linalg.norm(self.A @ np.asarray(f, dtype=float) - self.b))


@dataclass(frozen=True, eq=False)
class ForceSolution:
    """Result of :func:`solve_force_distribution`.

    ``f`` (m,) [N] always within ``[lb, ub]``; ``feasible`` the QP found forces meeting the torque
    exactly (to :data:`TORQUE_TOL`); ``fallback_used`` the bounded least-squares fallback produced ``f``
    (then ``message`` says why); ``residual`` ||-L^T f - tau|| [Nm]; ``active_lower``/``active_upper``
    (m,) bool, the muscles at their bounds; ``solver`` the method that produced ``f`` (``quadprog`` ...
    or ``lsq_linear``); ``solve_time`` [s] wall time of the whole solve, fallback included.
    """

    f: Array
    feasible: bool
    fallback_used: bool
    residual: float
    active_lower: BoolArray
    active_upper: BoolArray
    solver: str
    solve_time: float
    message: str = ""

    @classmethod
    def _of(cls, f: Array, feasible: bool, fallback_used: bool, residual: float, active_lower: BoolArray,
            active_upper: BoolArray, solver: str, solve_time: float) -> ForceSolution:
        """The solution from fields already checked (the 200 Hz path): the instance's dictionary filled at once
        (the frozen dataclass's generated ``__init__`` sets each field through ``object.__setattr__``:
        1.59 against 0.81 us per solve, measured hot, best of 7 x 200 000 calls)."""
        sol = object.__new__(cls)
        sol.__dict__.update(f=f, feasible=feasible, fallback_used=fallback_used, residual=residual,
                            active_lower=active_lower, active_upper=active_upper, solver=solver,
                            solve_time=solve_time, message="")
        return sol

    @property
    def active_bounds(self) -> tuple[int, ...]:
        """Indices of the muscles at a bound (lower or upper)."""
        return tuple(int(i) for i in np.flatnonzero(self.active_lower | self.active_upper))


#: control.toml's solver names -> qpsolvers' (proxsuite's QP solver is ProxQP)
_QPSOLVERS_NAME = {"proxsuite": "proxqp"}


@njit(cache=True)
def _daqp_fill(L: Array, tau: Array, A: Array, bu: Array, bl: Array, sense: NDArray[np.intc], cold: bool) -> bool:
    """daqp's per-solve data of Eq. 5.28: ``A = -L^T`` [m], the equality rows' bounds ``tau`` [Nm] (after the m
    simple bounds), with ``cold`` no active bound in ``sense``.  False (nothing used) when L or tau is not
    finite."""
    m, nv = L.shape
    s = 0.0
    for i in range(m):
        for j in range(nv):
            s += L[i, j]
    for j in range(nv):
        s += tau[j]
    if not math.isfinite(s):
        return False
    for j in range(nv):
        for i in range(m):
            A[j, i] = -L[i, j]
        bu[m + j] = tau[j]
        bl[m + j] = tau[j]
    if cold:
        for i in range(m):
            sense[i] = 0
    return True


@njit(cache=True)
def _daqp_finish(f: Array, lb: Array, ub: Array, A: Array, tau: Array, lb_tol: Array, ub_tol: Array,
                 act: NDArray[np.bool_], tol: float, lam: Array, sense: NDArray[np.intc],
                 warm: bool) -> tuple[float, bool]:
    """The forces of Eq. 5.28 clipped to [lb, ub] in place [N], the muscles at a bound (``act`` (2, m): at the
    lower, at the upper one), the residual torque ||A f - tau|| [Nm] and whether it meets ``tol`` (1 + ||tau||)
    (False for NaN).  With ``warm`` and the residual met, the next solve's active set in ``sense[:m]`` from the
    bounds' multipliers ``lam`` (daqp's senses: 1 upper active, 3 lower active, 0 inactive)."""
    m = f.shape[0]
    for i in range(m):
        x = f[i]
        if x < lb[i]:                       # = np.minimum(np.maximum(f, lb), ub): NaN stays NaN
            x = lb[i]
        if x > ub[i]:
            x = ub[i]
        f[i] = x
        act[0, i] = x <= lb_tol[i]
        act[1, i] = x >= ub_tol[i]
    r2 = 0.0
    t2 = 0.0
    for j in range(tau.shape[0]):
        s = 0.0
        for i in range(m):
            s += A[j, i] * f[i]
        d = s - tau[j]
        r2 += d * d
        t2 += tau[j] * tau[j]
    res = math.sqrt(r2)
    ok = res <= tol * (1.0 + math.sqrt(t2))
    if warm and ok:
        for i in range(m):
            sense[i] = 1 if lam[i] > 0.0 else (3 if lam[i] < 0.0 else 0)
    return res, ok


#: the status of :func:`_daqp_direct_solve` for an L or tau that is not finite (daqp's own flags are -8 .. 2)
_NOT_FINITE = -1000


@njit(cache=True)
def _daqp_direct_solve(setup: int, update: int, solve: int, L: Array, tau: Array, A: Array, bu: Array,
                       bl: Array, sense: NDArray[np.intc], cold: bool, problem: int, result: int, work: int,
                       ready: NDArray[np.intc], flags: NDArray[np.intc], x: Array, lam: Array, f: Array, lb: Array,
                       ub: Array, lb_tol: Array, ub_tol: Array, act: NDArray[np.bool_], tol: float,
                       warm: bool) -> tuple[int, float, bool]:
    """Eq. 5.28 by daqp's C solver in one compiled call, as ``daqp.Model`` does it: :func:`_daqp_fill`, then
    ``setup_daqp`` on the first solve (``ready[0]`` 0), else ``daqp_update_ldp`` of the rows, bounds and
    senses, then ``daqp_solve`` (on the structs at ``problem``, ``result``, ``work``:
    :class:`msk.control.daqp_direct.DirectProblem`; the functions at the addresses ``setup``, ``update``,
    ``solve``); when daqp found a solution (exit flag > 0), the forces copied into ``f`` [N] and
    :func:`_daqp_finish`.  Returns daqp's exit flag (:data:`_NOT_FINITE`: L or tau
    not finite, nothing solved), the residual torque [Nm] and whether it meets ``tol``."""
    if not _daqp_fill(L, tau, A, bu, bl, sense, cold):
        return _NOT_FINITE, math.nan, False
    if ready[0] == 0:
        flag = call_setup(setup, problem, work, 0)
        if flag < 0:
            return flag, math.nan, False
        ready[0] = 1
    else:
        call_update(update, UPDATE_A_B_SENSE, work, problem)   # (its flag unread, as daqp.Model.update's)
    flags[EXITFLAG] = 0
    call_solve(solve, result, work)
    flag = flags[EXITFLAG]
    if flag <= 0:
        return flag, math.nan, False
    for i in range(f.shape[0]):
        f[i] = x[i]
    res, ok = _daqp_finish(f, lb, ub, A, tau, lb_tol, ub_tol, act, tol, lam, sense, warm)
    return flag, res, ok


def _check_solver(solver: str) -> str:
    """qpsolvers' name of ``solver`` (``proxsuite`` -> ``proxqp``); InputError if it is not installed."""
    name = _QPSOLVERS_NAME.get(solver, solver)
    if name not in qpsolvers.available_solvers:
        raise InputError(f"QP solver {solver!r} is not available; installed: "
                         f"{', '.join(qpsolvers.available_solvers)} (pip install qpsolvers[{name}])")
    return name


def _weights(weights: ArrayLike | None, m: int) -> Array:
    if weights is None:
        return np.ones(m)
    w = np.asarray(weights, dtype=float)
    if w.ndim == 0:
        w = np.full(m, float(w))
    if w.shape != (m,):
        raise InputError(f"force distribution weights: expected {m} values (one per muscle), "
                         f"got shape {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise InputError("force distribution weights must be positive and finite")
    return w


def _bounds(f_min: ArrayLike, f_max: ArrayLike, m: int) -> tuple[Array, Array]:
    lo = np.broadcast_to(np.asarray(f_min, dtype=float), (m,)).copy()
    hi = np.broadcast_to(np.asarray(f_max, dtype=float), (m,)).copy()
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise InputError("force bounds need f_min <= f_max for every muscle")
    return lo, hi


def _check_L_tau(L: ArrayLike, tau: ArrayLike, m: int | None = None) -> tuple[Array, Array]:
    LL = np.asarray(L, dtype=float)
    tt = np.asarray(tau, dtype=float)
    if LL.ndim != 2 or tt.shape != (LL.shape[1],) or (m is not None and LL.shape[0] != m):
        want = f"({m}, nv)" if m is not None else "(m, nv)"
        raise InputError(f"force distribution: L must have shape {want} and tau shape (nv,), "
                         f"got L {LL.shape} and tau {tt.shape}")
    if not math.isfinite(float(LL.sum()) + float(tt.sum())):
        raise FaultError("nonfinite", "force distribution: the muscle Jacobian or the torque is not finite",
                         source="force_distribution")
    return LL, tt


def build_force_problem(L: ArrayLike, tau: ArrayLike, f_min: ArrayLike, f_max: ArrayLike,
                        weights: ArrayLike | None = None) -> ForceProblem:
    """Build the QP of Eq. 5.28-5.29 for the muscle Jacobian ``L`` (m, nv) [m] and the torque ``tau`` (nv,)
    [Nm] with force bounds ``f_min``/``f_max`` (scalars or (m,)) [N] and optional diagonal objective
    ``weights`` (m,) (default 1: the thesis' min ||f||^2)."""
    LL, tt = _check_L_tau(L, tau)
    m = LL.shape[0]
    w = _weights(weights, m)
    lo, hi = _bounds(f_min, f_max, m)
    return ForceProblem(P=_ro(np.diag(2.0 * w * w)), q=_ro(np.zeros(m)), A=_ro(-LL.T.copy()),
                        b=_ro(tt.copy()), lb=_ro(lo), ub=_ro(hi), weights=_ro(w))


def bounded_least_squares(problem: ForceProblem, regularization: float = FALLBACK_REGULARIZATION) -> Array:
    """The fallback force: argmin ||A f - b||^2 + (lambda ||W f||)^2 over lb <= f <= ub [N].

    ``lambda = regularization * sigma_max(A)``: small enough that the residual torque is (nearly) the
    smallest the bounds allow, large enough to make the answer unique (the small forces among the closest).
    Solved as the bounded QP of its normal equations by daqp, 1/2 f^T H f + g^T f with
    H = 2 (A^T A + lambda^2 W^2), g = -2 A^T b, the bounds as daqp's simple bounds; by scipy's
    ``lsq_linear`` (BVLS, on the stacked least-squares system) where daqp does not return a finite optimum.
    Measured (9 muscles, 4 joints, an infeasible torque): 73 against 596 us, forces within 2.4e-8 N of
    BVLS's, the same residual torque to 1e-15 Nm.
    """
    A, b, lb, ub = problem.A, problem.b, problem.lb, problem.ub
    lam = regularization * max(float(np.linalg.norm(A, 2)), 1e-12)
    w = np.asarray(problem.weights, dtype=float)
    fixed = ub <= lb
    ub_ = np.where(fixed, lb + 1e-9 * np.maximum(1.0, np.abs(lb)), ub)  # lb < ub, as lsq_linear wants
    m = problem.m
    H = 2.0 * (A.T @ A + np.diag((lam * w) ** 2))
    g = -2.0 * (A.T @ b)
    x = None
    try:
        xd, _, flag, _ = daqp.solve(np.ascontiguousarray(H), g, np.zeros((0, m)), np.array(ub_, dtype=float),
                                    np.array(lb, dtype=float), np.zeros(m, dtype=np.intc))
        if flag > 0 and np.all(np.isfinite(xd)):
            x = np.asarray(xd, dtype=float)
    except (ValueError, ArithmeticError):
        pass                                  # (BVLS below)
    if x is None:
        M = np.vstack([A, lam * np.diag(w)])
        rhs = np.concatenate([b, np.zeros(m)])
        x = lsq_linear(M, rhs, bounds=(lb, ub_), method="bvls").x
    return np.clip(np.where(fixed, lb, x), lb, ub)


def _norm(x: Array) -> float:
    return math.sqrt(float(x @ x))


def _finish(problem: ForceProblem, f: Array, feasible: bool, fallback: bool, solver: str, t0: float,
            message: str = "", residual: float | None = None) -> ForceSolution:
    if residual is None:
        f = np.clip(f, problem.lb, problem.ub)
        residual = _norm(problem.A @ f - problem.b)
    return ForceSolution(
        f=_ro(f), feasible=feasible, fallback_used=fallback, residual=residual,
        active_lower=_ro(f <= problem.lb + BOUND_TOL), active_upper=_ro(f >= problem.ub - BOUND_TOL),
        solver=solver, solve_time=time.perf_counter() - t0, message=message,
    )


def _solve(problem: ForceProblem, qp: qpsolvers.Problem, solver: str, t0: float,
           initvals: Array | None = None) -> ForceSolution:
    reason = ""
    try:
        # qpsolvers turns unusual solver errors into a warning and found=False: record it as the reason.
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sol = qpsolvers.solve_problem(qp, solver=solver, initvals=initvals)
        if sol.found and sol.x is not None:
            f = np.clip(np.asarray(sol.x, dtype=float), problem.lb, problem.ub)
            res = _norm(problem.A @ f - problem.b)
            if res <= TORQUE_TOL * (1.0 + _norm(problem.b)):  # False for NaN as well
                return _finish(problem, f, True, False, solver, t0, residual=res)
            reason = f"{solver} returned forces {res:.3g} Nm off the torque"
        elif caught:
            reason = f"{solver} failed: {caught[0].message}"
        else:
            reason = "infeasible: the torque cannot be produced within the force bounds"
    except (qpsolvers.QPError, ValueError, ArithmeticError) as e:
        reason = f"{solver} failed: {e}"
    f = bounded_least_squares(problem)
    return _finish(problem, f, False, True, "lsq_linear", t0, reason)


def solve_force_distribution(problem: ForceProblem, solver: str = "quadprog") -> ForceSolution:
    """Solve the force distribution QP of Eq. 5.28 with ``solver`` (qpsolvers name, or ``proxsuite``;
    quadprog's Goldfarb-Idnani method by default); on infeasibility or solver failure, the bounded
    least-squares fallback (see the module docstring), flagged in the returned :class:`ForceSolution`."""
    name = _check_solver(solver)
    t0 = time.perf_counter()
    return _solve(problem, problem.to_qpsolvers(), name, t0)


@dataclass
class DistributorStats:
    """Counters of a :class:`ForceDistributor`: solves, fallbacks, the largest fallback residual [Nm] and
    the total solve time [s]."""

    solves: int = 0
    fallbacks: int = 0
    max_residual: float = 0.0
    total_time: float = 0.0
    last_message: str = ""

    @property
    def mean_time(self) -> float:
        """Mean solve time [s]."""
        return self.total_time / self.solves if self.solves else 0.0


class ForceDistributor:
    """The force distribution of Eq. 5.28 for the control loop: the parts that do not change (P, q and
    the bounds ``f_min``/``f_max`` [N], (m,) or scalars with ``m``) are built once; each :meth:`solve`
    fills in ``A = -L^T`` and ``b = tau``.

    Counts solves and fallbacks (:attr:`stats`) and logs (``logging``, logger
    ``msk.control.force_distribution``) a warning when a run of infeasible poses begins, and the count
    when it ends.

    A mask of active muscles (:meth:`set_active`; all by default) takes a muscle out of the distribution:
    a ruptured, slack or switched-off tendon, which transmits nothing.  The QP is solved over the active
    muscles alone (Eq. 5.28 with the inactive columns of -L^T removed: an inactive muscle adds no torque),
    and an inactive muscle's force is its ``hold`` [N] (default 0; its bounds become [hold, hold]): what its
    ECU is still commanded, e.g. a small tension to take up a slack tendon.
    """

    def __init__(self, f_min: ArrayLike, f_max: ArrayLike, weights: ArrayLike | None = None,
                 solver: str = "quadprog", m: int | None = None, warm_start: bool = False) -> None:
        self._qpsolver = _check_solver(solver)
        self.solver = solver
        self.warm_start = bool(warm_start)
        sizes = [int(np.size(x)) for x in (f_min, f_max, weights) if x is not None and np.ndim(x) > 0]
        n = m if m is not None else max(sizes, default=0)
        if n < 1:
            raise InputError("ForceDistributor: give per-muscle bounds or the number of muscles m")
        lo, hi = _bounds(f_min, f_max, n)
        w = _weights(weights, n)
        self._P = _ro(np.diag(2.0 * w * w))
        self._P_work = np.diag(2.0 * w * w)  # writable: quadprog rejects read-only buffers (never modified)
        self._q = _ro(np.zeros(n))
        self._q_work = np.zeros(n)
        # The bounds as prebuilt inequalities G f <= h, so that qpsolvers need not stack them every call.
        self._G = np.vstack([np.eye(n), -np.eye(n)])
        self._h = np.concatenate([hi, -lo])
        self._lo_all, self._hi_all = lo, hi
        self._lb = _ro(lo)
        self._ub = _ro(hi)
        self._w = _ro(w)
        self._active = np.ones(n, dtype=bool)
        self._hold = np.zeros(n)
        self._reduced: tuple[Array, Array, Array, Array] | None = None   # P, q, G, h over the active muscles
        self.stats = DistributorStats()
        self._streak = 0
        self._x0: Array | None = None          # the previous solve's forces (proxsuite's warm start)
        self._nv = -1                          # daqp's buffers are built for this many torque rows
        self._lb_tol, self._ub_tol = lo + BOUND_TOL, hi - BOUND_TOL

    def __getstate__(self) -> dict[str, object]:
        """A copy or a pickle (e.g. sent to a sweep's worker) leaves daqp's buffers and workspace behind: their
        structs hold this process's addresses; the copy builds its own on its first solve."""
        state = dict(self.__dict__)
        for key in [k for k in state if k.startswith("_daqp_")]:
            del state[key]
        state["_nv"] = -1
        return state

    def _daqp_shape(self, nv: int) -> None:
        """daqp's problem, built once per torque size: the bounds first (daqp's simple bounds), then the nv
        equality rows of ``-L^T`` (filled in per solve), and the constraint senses (5: equality; 1 / 3: a
        bound active at its upper / lower end, daqp's warm start)."""
        m = self.m
        self._nv = nv
        self._daqp_A = np.zeros((nv, m))
        self._daqp_bu = np.concatenate([self._ub, np.zeros(nv)])
        self._daqp_bl = np.concatenate([self._lb, np.zeros(nv)])
        self._daqp_sense = np.zeros(m + nv, dtype=np.intc)
        self._daqp_sense[m:] = 5
        self._daqp_model = None                # daqp.Model (without the direct call), set up on the first solve
        # daqp's C solver called from the solve kernel (msk.control.daqp_direct), where the installed daqp's
        # structs are known
        fns = functions()
        self._daqp_direct = None if fns is None else DirectProblem(
            fns, self._P_work, self._q_work, self._daqp_A, self._daqp_bu, self._daqp_bl, self._daqp_sense)

    @classmethod
    def from_robot(cls, robot: Robot, weights: ArrayLike | None = None,
                   solver: str = "quadprog", warm_start: bool = False) -> ForceDistributor:
        """Bounds from each muscle's ``force_min``/``force_max`` of robot.toml, in robot.toml order."""
        return cls([m.force_min for m in robot.muscles], [m.force_max for m in robot.muscles], weights,
                   solver, warm_start=warm_start)

    @property
    def m(self) -> int:
        """Number of muscles."""
        return int(self._lb.shape[0])

    @property
    def active(self) -> BoolArray:
        """The active muscles (m,) bool: those the distribution may use (a copy)."""
        return self._active.copy()

    def set_active(self, active: ArrayLike, hold: ArrayLike = 0.0) -> None:
        """Use only the muscles where ``active`` (m,) is true; the others get the force ``hold`` [N] (scalar
        or (m,), within [0, f_max]) and add no torque.  InputError for a mask of the wrong length, without any
        active muscle, or a bad hold."""
        a = np.asarray(active, dtype=bool)
        if a.shape != (self.m,):
            raise InputError(f"force distribution: the active mask needs {self.m} entries, got shape {a.shape}")
        if not a.any():
            raise InputError("force distribution: no active muscle left")
        h = np.broadcast_to(np.asarray(hold, dtype=float), (self.m,)).copy()
        if not np.all(np.isfinite(h)) or np.any(h < 0) or np.any(h > self._hi_all):
            raise InputError("force distribution: the hold force of an inactive muscle must lie in [0, f_max]")
        self._active = a.copy()
        self._hold = np.where(a, 0.0, h)
        self._lb = _ro(np.where(a, self._lo_all, self._hold))
        self._ub = _ro(np.where(a, self._hi_all, self._hold))
        if a.all():
            self._reduced = None
            return
        k = int(a.sum())
        w = self._w[a]
        self._reduced = (np.diag(2.0 * w * w), np.zeros(k), np.vstack([np.eye(k), -np.eye(k)]),
                         np.concatenate([self._hi_all[a], -self._lo_all[a]]))

    @property
    def f_min(self) -> Array:
        return self._lb

    @property
    def f_max(self) -> Array:
        return self._ub

    @property
    def weights(self) -> Array:
        return self._w

    def build(self, L: ArrayLike, tau: ArrayLike) -> ForceProblem:
        """The :class:`ForceProblem` for this pose (shares the prebuilt P, q, lb, ub; the columns of the
        inactive muscles are zero)."""
        LL, tt = _check_L_tau(L, tau, self.m)
        A = -LL.T
        if self._reduced is not None:  # an inactive muscle transmits nothing (set_active)
            A[:, ~self._active] = 0.0
        A.setflags(write=False)
        b = np.array(tt)
        b.setflags(write=False)
        return ForceProblem(P=self._P, q=self._q, A=A, b=b, lb=self._lb, ub=self._ub, weights=self._w)

    def solve(self, L: ArrayLike, tau: ArrayLike) -> ForceSolution:
        """Forces [N] for the muscle Jacobian ``L`` (m, nv) [m] and the torque ``tau`` (nv,) [Nm]
        (Eq. 5.28)."""
        t0 = time.perf_counter()
        if self._reduced is not None:  # a mask of active muscles (set_active)
            sol = self._solve_reduced(self.build(L, tau), t0)
        elif self.solver == "daqp":
            sol = self._solve_daqp(L, tau, t0)
        else:
            problem = self.build(L, tau)
            qp = qpsolvers.Problem(self._P_work, self._q_work, G=self._G, h=self._h, A=problem.A, b=problem.b)
            init = self._x0 if (self.warm_start and self.solver == "proxsuite") else None
            sol = _solve(problem, qp, self._qpsolver, t0, init)
            self._x0 = None if sol.fallback_used else np.array(sol.f)
        st = self.stats
        st.solves += 1
        st.total_time += sol.solve_time
        if sol.fallback_used:
            st.fallbacks += 1
            st.max_residual = max(st.max_residual, sol.residual)
            st.last_message = sol.message
            if self._streak == 0:
                log.warning("force distribution infeasible (solve %d): %s; using the bounded least-squares "
                            "force, residual torque %.3g Nm", st.solves, sol.message, sol.residual)
            self._streak += 1
        elif self._streak:
            log.info("force distribution feasible again after %d fallback solve(s)", self._streak)
            self._streak = 0
        return sol

    def _solve_reduced(self, problem: ForceProblem, t0: float) -> ForceSolution:
        """The QP over the active muscles only; the inactive ones at their hold force (their bounds), which
        adds no torque (their columns of ``problem.A`` are zero).  The fallback works on the whole problem."""
        assert self._reduced is not None
        a = self._active
        P, q, G, h = self._reduced
        A = np.ascontiguousarray(problem.A[:, a])
        sub = ForceProblem(P=P, q=q, A=A, b=problem.b, lb=problem.lb[a], ub=problem.ub[a], weights=self._w[a])
        qp = qpsolvers.Problem(P.copy(), q.copy(), G=G.copy(), h=h.copy(), A=A, b=np.array(problem.b))
        part = _solve(sub, qp, self._qpsolver, t0)
        if part.fallback_used:
            f = bounded_least_squares(problem)
            return _finish(problem, f, False, True, "lsq_linear", t0, part.message)
        f = self._hold.copy()
        f[a] = part.f
        return _finish(problem, f, True, False, part.solver, t0, residual=part.residual)

    __call__ = solve

    def _solve_daqp(self, L: ArrayLike, tau: ArrayLike, t0: float) -> ForceSolution:
        """Eq. 5.28 by daqp on the prebuilt buffers (no per-step stacking); the fallback as :func:`_solve`."""
        LL = np.asarray(L, dtype=float)
        tt = np.asarray(tau, dtype=float)
        m = self.m
        if LL.ndim != 2 or tt.ndim != 1 or LL.shape != (m, tt.shape[0]):
            _check_L_tau(L, tau, m)                    # raises, naming the shapes
        nv = tt.shape[0]
        if nv != self._nv:
            self._daqp_shape(nv)
        if self._daqp_direct is not None:
            return self._solve_daqp_direct(LL, tt, t0)
        A, bu, bl, sense = self._daqp_A, self._daqp_bu, self._daqp_bl, self._daqp_sense
        if not _daqp_fill(LL, tt, A, bu, bl, sense, not self.warm_start):   # (a cold start: no active set)
            _check_L_tau(LL, tt, m)                    # raises the FaultError of a non-finite L or tau
        reason = ""
        try:
            # on the workspace kept from the last solve (a cold start gives daqp.solve's result); the warm start
            # from the active set the last solve left in sense
            x, _, flag, info = self._daqp_model_solve(A, bu, bl, sense)
        except (ValueError, ArithmeticError) as e:
            x, flag, info, reason = None, 0, {}, f"daqp failed: {e}"
            self._daqp_model = None
        res, ok, f, act = math.nan, False, None, np.empty((2, m), dtype=bool)
        if flag > 0 and x is not None:
            f = x                                       # (a new float64 array: daqp copies its result out)
            res, ok = _daqp_finish(f, self._lb, self._ub, A, tt, self._lb_tol, self._ub_tol, act, TORQUE_TOL,
                                   info["lam"], sense, self.warm_start)
        return self._daqp_result(LL, tt, t0, flag, res, ok, f, act, reason)

    def _daqp_result(self, LL: Array, tt: Array, t0: float, flag: int, res: float, ok: bool, f: Array | None,
                     act: NDArray[np.bool_], reason: str = "") -> ForceSolution:
        """daqp's solve as a :class:`ForceSolution`: the forces ``f`` when daqp found them (exit flag > 0) and
        they meet the torque (``ok``), else the fallback with the reason."""
        if flag > 0 and ok and f is not None:
            f.setflags(write=False)
            act.setflags(write=False)                   # (its rows, views, are read-only with it)
            return ForceSolution._of(f, True, False, res, act[0], act[1], "daqp", time.perf_counter() - t0)
        if flag > 0:
            reason = f"daqp returned forces {res:.3g} Nm off the torque"
        elif not reason:
            reason = ("infeasible: the torque cannot be produced within the force bounds" if flag == -1
                      else f"daqp failed: exit flag {flag}")
        self._daqp_sense[:self.m] = 0
        problem = self.build(LL, tt)
        return _finish(problem, bounded_least_squares(problem), False, True, "lsq_linear", t0, reason)

    def _solve_daqp_direct(self, LL: Array, tt: Array, t0: float) -> ForceSolution:
        """:meth:`_solve_daqp` by daqp's C solver, fill, solve and finish in one compiled call
        (:func:`_daqp_direct_solve`); the same forces as on ``daqp.Model`` to the bit."""
        m = self.m
        d = self._daqp_direct
        assert d is not None
        fns = d.fns
        f = np.empty(m)
        act = np.empty((2, m), dtype=bool)
        flag, res, ok = _daqp_direct_solve(fns.setup_address, fns.update_address, fns.solve_address, LL, tt,
                                           self._daqp_A, self._daqp_bu, self._daqp_bl, self._daqp_sense,
                                           not self.warm_start, d.problem_address, d.result_address,
                                           d.work_address, d.ready, d.flags, d.x, d.lam, f, self._lb, self._ub,
                                           self._lb_tol, self._ub_tol, act, TORQUE_TOL, self.warm_start)
        if flag == _NOT_FINITE:
            _check_L_tau(LL, tt, m)                    # raises the FaultError of a non-finite L or tau
        return self._daqp_result(LL, tt, t0, flag, res, ok, f, act)

    def _daqp_model_solve(self, A: Array, bu: Array, bl: Array,
                          sense: NDArray[np.intc]) -> tuple:  # type: ignore[type-arg]
        """daqp on its :class:`daqp.Model`, set up on the first solve (and after a failure), its data updated
        after (no workspace allocated per solve; measured: the same forces as ``daqp.solve`` to the bit)."""
        mdl = self._daqp_model
        if mdl is None:
            mdl = daqp.Model()
            mdl.setup(self._P_work, self._q_work, A, bu, bl, sense)
            self._daqp_model = mdl
        else:
            mdl.update(A=A, bupper=bu, blower=bl, sense=sense)
        return mdl.solve()

    def reset_stats(self) -> None:
        self.stats = DistributorStats()
        self._streak = 0
