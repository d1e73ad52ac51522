"""Dynamic surface control (thesis Section 6.2): phi_1 on the host, the filters and phi_2, phi_3 on the
ECUs (:mod:`msk.ecu.dsc_ecu`), the feed-forward of Eq. 6.44 sent from the host."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import pinocchio as pin
from numba import njit
from numpy.typing import NDArray

from msk.control.controller import Command, ControlContext, Controller, HostState
from msk.control.options import DscOptions
from msk.ecu import low_level as ll
from msk.ecu.dsc_ecu import S_FFW, S_LB, S_RATE, S_SEQ, dsc_gains
from msk.ecu.layout import S_REF
from msk.model.skeleton import error_into

Array = NDArray[np.float64]


@njit(cache=True)
def _phi1_torque(jt: NDArray[np.int64], alpha: Array, v: Array, ref_alpha: Array, ref_v: Array, ref_a: Array,
                 H: Array, C: Array, g: Array, lam1: Array, kd: Array, dq: Array, r: Array, vr: Array,
                 tau: Array) -> None:
    """The torque of phi_1, Eq. 6.21: dq = the error of Eq. 5.23 (moving frame) [rad],
    r = v - v_d - Lambda_1 dq [rad/s], vr = v_d + Lambda_1 dq [rad/s],
    tau = H [a_d + Lambda_1 (v_d - v)] + C vr + tau_G - K_d r [Nm].  ``H`` [kg m^2] as CRBA fills it (the upper
    triangle; the lower one is its mirror), ``C`` [kg m^2/s] the Coriolis matrix, ``g`` = tau_G [Nm]."""
    error_into(jt, alpha, ref_alpha, 1.0, dq)
    n = v.shape[0]
    x = np.empty(n)
    for i in range(n):
        r[i] = v[i] - ref_v[i] - lam1[i] * dq[i]
        vr[i] = ref_v[i] + lam1[i] * dq[i]
        x[i] = ref_a[i] + lam1[i] * (ref_v[i] - v[i])
    for i in range(n):
        hx = 0.0
        cv = 0.0
        for j in range(n):
            hx += (H[i, j] if i <= j else H[j, i]) * x[j]
            cv += C[i, j] * vr[j]
        tau[i] = hx + cv + g[i] - kd[i] * r[i]


@njit(cache=True)
def _dsc_setpoints(L: Array, v: Array, vr: Array, r: Array, force: Array, k0: Array, kb: Array, phi1: Array,
                   phi1_prev: Array, has_prev: bool, period: float, seq: float, sp: Array) -> None:
    """The ECUs' setpoints of DSC (Eq. 6.44-6.52) in ``sp`` (m x S, zero-filled): phi_1 [N], the length rate of
    the reference L vr [m/s], the feed-forward of Eq. 6.44 L r - k(f) L v [m/s, N/s] with the spring's stiffness
    k(f) = k0 + kb max(f, 0) [N/m], phi_1's backward-difference rate [N/s] (when ``has_prev``) and the
    sequence number."""
    m, n = L.shape
    for i in range(m):
        ldot = 0.0
        lvr = 0.0
        lr = 0.0
        for j in range(n):
            ldot += L[i, j] * v[j]
            lvr += L[i, j] * vr[j]
            lr += L[i, j] * r[j]
        f = force[i]
        kf = k0[i] + kb[i] * (0.0 if f < 0.0 else f)       # np.maximum(f, 0): NaN stays NaN
        sp[i, S_REF] = phi1[i]
        sp[i, S_LB] = lvr
        sp[i, S_FFW] = lr - kf * ldot
        if has_prev:
            sp[i, S_RATE] = (phi1[i] - phi1_prev[i]) / period
        sp[i, S_SEQ] = seq


class DynamicSurfaceControl(Controller):
    """DSC (Eq. 6.21 on the host; Eq. 6.45-6.52 on the ECUs), gains from control.toml [backstepping]/[dsc]."""

    name = "dsc"
    low_level_mode = ll.MODE_DSC
    description = "dynamic surface control (Section 6.2)"
    filtered = True

    def __init__(self, ctx: ControlContext) -> None:
        super().__init__(ctx)
        bs = self.params.require("backstepping")
        self.Kd = np.asarray(bs.Kd, dtype=float)
        self.Lambda1 = np.asarray(bs.Lambda1, dtype=float)
        self.Lambda2 = np.asarray(bs.Lambda2, dtype=float)
        self.Lambda3 = np.asarray(bs.Lambda3, dtype=float)
        if self.filtered:
            d = self.params.require("dsc")
            self.mu1, self.mu2 = np.asarray(d.mu1, dtype=float), np.asarray(d.mu2, dtype=float)
        else:
            self.mu1 = self.mu2 = np.zeros(self.m)
        opts = cast(DscOptions, self.options)
        self.local_rate = opts.ecu_length_rate
        # phi_1 extrapolated between host updates with its backward-difference rate: without it the filter
        # derivative (phi_1 - s1)/mu_1 kicks at every 5 ms step (measured on sphere5: mean ||dv|| 0.022
        # rad/s held, 0.0013 rad/s extrapolated; ||dq|| unchanged at 0.0005 rad)
        self.extrapolate = opts.extrapolate
        self.derivatives = opts.derivatives
        self.k0 = np.array([mu.spring.stiffness for mu in self.robot.muscles])
        self.kb = np.array([mu.spring.hardening for mu in self.robot.muscles])
        self._phi1_prev: np.ndarray | None = None
        # the per-step forms: the joint table, a Pinocchio data of the controller's own (CRBA, Coriolis, gravity)
        self._jt = self.sk.joint_table
        self._pin = (self.sk.model, self.sk.model.createData())

    def ecu_gains(self) -> np.ndarray:
        return dsc_gains(self.robot, self.Lambda2, self.Lambda3, self.mu1, self.mu2, local_rate=self.local_rate,
                         extrapolate=self.extrapolate, derivatives=self.derivatives)

    def friction_terms(self, state: HostState, r: np.ndarray, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint-friction torque and muscle-friction force estimates added to phi_1 (Eq. 7.9); none here."""
        return np.zeros(self.nv), np.zeros(self.m)

    def reset(self, state: HostState) -> None:
        """Before the first step: the compiled kernels of the step loaded (numba's cache, or compiled once) on
        inputs of the loop's types, so that the first period's latency is the step's own."""
        super().reset(state)
        self._warm_kernels()

    def _gains(self) -> tuple[np.ndarray, np.ndarray]:
        """Lambda_1 [1/s] and K_d [Nm s/rad] as (nv,) arrays."""
        lam1, kd, nv = self.Lambda1, self.Kd, self.nv
        if lam1.shape != (nv,) or kd.shape != (nv,):
            lam1, kd = np.broadcast_to(lam1, (nv,)).copy(), np.broadcast_to(kd, (nv,)).copy()
        return lam1, kd

    def _warm_kernels(self) -> None:
        """Call each kernel of :meth:`step` once on zero inputs of the types the loop passes (read-only
        reference and force arrays where the loop's are read-only); nothing of the controller's state changes."""
        nv, m = self.nv, self.m
        z = np.zeros(nv)
        ro = np.zeros(nv)
        ro.setflags(write=False)
        lam1, kd = self._gains()
        _phi1_torque(self._jt, self.sk.neutral(), z, ro, ro, ro, np.eye(nv), np.zeros((nv, nv)), z, lam1, kd,
                     np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv))
        fro = np.zeros(m)
        fro.setflags(write=False)
        _dsc_setpoints(np.zeros((m, nv)), z, z, z, np.zeros(m), self.k0, self.kb, fro, fro, False, 1.0, 0.0,
                       np.zeros((m, ll.S)))

    def add_friction(self, state: HostState, r: np.ndarray, L: np.ndarray, tau: np.ndarray) -> None:
        """tau += tau_F_hat - L^T f_F_hat (Eq. 7.9) in place [Nm], from :meth:`friction_terms`.  DSC itself adds
        nothing (zero estimates: skipped); a subclass that overrides only :meth:`friction_terms` is used as
        before; msk's adaptive controllers override this too (one compiled pass)."""
        if type(self).friction_terms is not DynamicSurfaceControl.friction_terms:
            tau_f, f_f = self.friction_terms(state, r, L)
            tau[:] = tau + tau_f - L.T @ f_f

    def step(self, state: HostState, ref: Any) -> Command:
        """phi_1 of Eq. 6.21 (with the optional friction terms of Eq. 7.9) and the feed-forward of Eq. 6.44.

        tau_ref = H [a_d + Lambda_1 (v_d - v)] + C(alpha, v) [v_d + Lambda_1 dq] + tau_G - K_d r [Nm],
        r = v - v_d - Lambda_1 dq, phi_1 = the force distribution of Eq. 5.28 for tau_ref [N].
        """
        a = np.asarray(state.alpha, dtype=float)
        v = np.asarray(state.v, dtype=float)
        model, data = self._pin
        H = pin.crba(model, data, a)
        C = pin.computeCoriolisMatrix(model, data, a, v)
        g = pin.computeGeneralizedGravity(model, data, a)
        nv = self.nv
        dq, r, vr, tau = np.empty(nv), np.empty(nv), np.empty(nv), np.empty(nv)
        lam1, kd = self._gains()
        _phi1_torque(self._jt, a, v, ref.alpha, ref.v, ref.a, H, C, g, lam1, kd, dq, r, vr, tau)
        L = self.kin.jacobian(a)
        self.add_friction(state, r, L, tau)
        sol = self.distributor.solve(L, tau)
        phi1 = sol.f
        sp = np.zeros((self.m, ll.S))
        prev = self._phi1_prev
        _dsc_setpoints(L, v, vr, r, np.asarray(state.force, dtype=float), self.k0, self.kb, phi1,
                       phi1 if prev is None else prev, prev is not None, self.host_period, float(self._k), sp)
        self._k += 1
        self._phi1_prev = phi1
        return Command(sp, phi1.copy(), bool(sol.fallback_used), {"r": r, "dq": dq})
