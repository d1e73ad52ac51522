"""Shared helpers of the law tests (tests/control/test_{cmv,cfc,cmp,backstepping,dsc,adaptive}.py): a sphere5
with progressive springs (so that K(f) = K0 + b f is not constant), a fixed state and reference, and the
terms of the laws computed by an independent route: Pinocchio's crba / computeCoriolisMatrix /
computeGeneralizedGravity / rnea called directly, the rotation error by scipy's Rotation.

The controllers are called through their public ``step()``; the torque they hand to the force distribution
is recorded by wrapping ``distributor.solve``, so the tests see the torque of the law itself, whatever the
QP makes of it.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from msk.control.controller import ControlContext, HostState, make_controller
from msk.control.trajectory import Reference
from msk.io.control_toml import load_control_params
from msk.model.path import MusclePaths
from msk.model.robot import load_robot

ROBOTS = Path(__file__).parents[1] / "robots"
HARDENING = 40.0   # [1/m] b of the progressive springs: K(f) = K0 + b f


def sphere5_progressive(tmp_dir: Path):  # type: ignore[no-untyped-def]
    """sphere5 copied to ``tmp_dir`` with every spring progressive (b = HARDENING)."""
    d = tmp_dir / "sphere5"
    shutil.copytree(ROBOTS / "sphere5", d)
    p = d / "robot.toml"
    text = p.read_text()
    n = text.count("stiffness = 5000.0\n")
    assert n == 5
    text = text.replace("stiffness = 5000.0\n",
                        f'stiffness = 5000.0\nspring = {{ kind = "progressive", hardening = {HARDENING} }}\n')
    p.write_text(text)
    return load_robot(p)


@dataclass
class Case:
    """A fixed state and reference of sphere5 (all rotations about different axes, velocities nonzero)."""

    state: HostState
    ref: Reference


def fixed_case(robot) -> Case:  # type: ignore[no-untyped-def]
    q = Rotation.from_rotvec([0.15, -0.1, 0.05]).as_quat()          # x, y, z, w (Pinocchio order)
    q_ref = Rotation.from_rotvec([0.1, 0.05, -0.08]).as_quat()
    m = len(robot.muscles)
    state = HostState(t=0.1, alpha=q, v=np.array([0.3, -0.2, 0.5]),
                      theta=np.linspace(0.2, 1.0, m), theta_dot=np.linspace(-1.0, 2.0, m),
                      force=np.array([10.0, 20.0, 15.0, 30.0, 25.0])[:m])
    ref = Reference(k=20, t=0.1, rep=0, alpha=q_ref, v=np.array([-0.1, 0.4, 0.2]),
                    a=np.array([1.5, -0.7, 0.9]), target=q_ref)
    return Case(state, ref)


def rotation_error(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Moving-frame error vec(Q~ o Q_ref) (Eq. 5.19/5.23) by scipy: the vector part of the quaternion of
    R(q)^T R(q_ref), on the hemisphere w >= 0."""
    d = (Rotation.from_quat(q).inv() * Rotation.from_quat(q_ref)).as_quat()
    return d[:3] * (1.0 if d[3] >= 0 else -1.0)


def dynamics(robot, alpha, v):  # type: ignore[no-untyped-def]
    """(H, C, g) straight from Pinocchio, with a Data of its own."""
    model = robot.skeleton.model
    data = model.createData()
    H = pin.crba(model, data, alpha)
    H = np.triu(H) + np.triu(H, 1).T
    C = np.array(pin.computeCoriolisMatrix(model, data, alpha, v))
    g = np.array(pin.computeGeneralizedGravity(model, data, alpha))
    return H, C, g


def make(robot, name: str, options: dict | None = None, overrides: dict | None = None):  # type: ignore[no-untyped-def]
    """Controller ``name`` on ``robot`` with the exact path model; its distributor's torques recorded in
    ``ctl.torques``."""
    params = load_control_params(robot)
    if overrides:
        params = params.with_overrides(**overrides)
    ctl = make_controller(name, ControlContext(robot, params, MusclePaths(robot), None, dict(options or {})))
    ctl.torques = []
    solve = ctl.distributor.solve

    def recording(L, tau):  # type: ignore[no-untyped-def]
        ctl.torques.append(np.array(tau, dtype=float))
        return solve(L, tau)

    ctl.distributor.solve = recording
    return ctl


def expected_cfc_torque(robot, P, D, case):  # type: ignore[no-untyped-def]
    """Eq. 5.35 into Eq. 5.30 by Pinocchio's RNEA: tau = rnea(alpha, v, a_d + D (v_d - v) + P dq), and dq."""
    st, ref = case.state, case.ref
    dq = rotation_error(st.alpha, ref.alpha)
    acc = ref.a + D * (ref.v - st.v) + P * dq
    model = robot.skeleton.model
    return np.array(pin.rnea(model, model.createData(), st.alpha, st.v, acc)), dq
