"""Every controller on sphere5 in the simulator; DSC's Lyapunov decrease (Eq. 6.43); adaptive weights bounded."""

from pathlib import Path

import numpy as np
import pytest

from msk.app.loop import host_loop
from msk.app.run import RunConfig, execute_run
from msk.control.controller import REGISTRY, ControlContext, HostState, make_controller
from msk.control.gains import default_ecu_gains
from msk.core.errors import InputError
from msk.ecu import low_level as ll

SHORT = str(Path(__file__).parents[1] / "data" / "sphere5_short.toml")

# mean ||dq|| bound per controller on the short step (measured figures in the comments)
BOUNDS = {
    "dsc": 0.004,            # ~0.0005
    "backstepping": 0.005,   # ~0.0006
    "dsc-jf": 0.004,
    "dsc-mf": 0.004,
    "dsc-adaptive": 0.004,
    "cfc": 0.08,             # computed force control lags its slow force loop
    "cmp": 0.06,
    "cmv": 0.08,
}


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_each_controller_tracks_a_short_trajectory(tmp_path, name):
    res = execute_run(RunConfig(controller=name, robot="sphere5", jacobian="geometric", trajectory=SHORT,
                                output=str(tmp_path / "run.parquet")))
    assert res.exit_reason == "completed", res.fault
    (m,) = res.metrics
    print(name, m["dq_mean"], m["dq_max"])
    assert m["dq_mean"] < BOUNDS[name]
    assert np.isfinite(m["dv_max"])


def test_unknown_controller_lists_the_valid_ones():
    with pytest.raises(InputError, match="dsc-adaptive"):
        execute_run(RunConfig(controller="pid", robot="sphere5"))


def _lyapunov_run(tmp_path):
    """DSC regulating sphere5 back to rest from a tilted start with perfect models: no friction, ideal
    sensors, the exact path model, host period = ECU period (the quasi-continuous control of Section 6.2.2)."""
    from msk.control.trajectory import load_trajectory
    from msk.io.control_toml import load_control_params
    from msk.model import load_robot
    from msk.model import quaternion as quat
    from msk.model.path import MusclePaths
    from msk.sim.backend import SimBackend
    from msk.sim.plant import PlantOptions

    robot = load_robot("sphere5")
    # Kd about the link axis scaled to its tiny inertia (see robots/sphere5/control.toml): no friction here
    params = load_control_params(robot).with_overrides(**{"periods.host": 1e-3, "Kd": [2.0, 2.0, 0.01]})
    traj = load_trajectory(SHORT, robot, params)
    kin = MusclePaths(robot)
    ctl = make_controller("dsc", ControlContext(robot, params, kin, None, {}))
    be = SimBackend(robot, PlantOptions(friction="none", sensor_noise=False), host_period=1e-3)
    sk = robot.skeleton
    alpha0 = np.concatenate([quat.to_pinocchio(quat.from_axis_angle([1, 0, 0], 0.02)), []])
    f0 = ctl.distributor.solve(kin.jacobian(alpha0), sk.gravity(alpha0)).f

    def start():
        meas = be.start(alpha0, forces=f0)
        be.configure(ctl.low_level_mode, ctl.ecu_gains())
        return meas

    ref = traj.generator(1e-3).at(0)          # the rest pose, held: regulation
    ref = type(ref)(ref.k, ref.t, ref.rep, traj.start, np.zeros(3), np.zeros(3), traj.start)
    V, bound = [], []
    from msk.ecu.dsc_ecu import X_S1, X_S2

    def step(k, meas):
        st = HostState(meas.t, sk.normalize(meas.alpha), meas.v, meas.theta, meas.theta_dot, meas.force)
        cmd = ctl.step(st, ref)
        r = cmd.info["r"]
        H = sk.mass_matrix(st.alpha)
        z1 = meas.force - be.plant.ecu_state[:, X_S1]
        z2 = meas.theta_dot - be.plant.ecu_state[:, X_S2]
        V.append(0.5 * r @ H @ r + 0.5 * z1 @ z1 + 0.5 * z2 @ z2)
        bound.append(r @ (ctl.Kd * r) + z1 @ (ctl.Lambda2 * z1) + z2 @ (ctl.Lambda3 * z2))
        return cmd.setpoint

    out = host_loop(be, start, 1500, step)
    assert out.exit_reason == "completed", out.fault
    return np.array(V), np.array(bound)


def test_dsc_lyapunov_function_decreases(tmp_path):
    """Eq. 6.43/6.61: with perfect models V = 1/2 r^T H r + 1/2 z1^T z1 + 1/2 z2^T z2 decreases along the
    run at a rate of the order of r^T Kd r + z1^T L2 z1 + z2^T L3 z2, up to the bounded DSC filter terms:
    it falls by orders of magnitude (measured: 60 -> 5e-5) and never grows by more than the numerical
    tolerance between control ticks."""
    V, W = _lyapunov_run(tmp_path)
    print("V", V[[0, 10, 50, 100, 200, 400, 800]])
    assert V[-1] < 1e-4 * V[:50].max()
    # once the filters' transient has passed (7.5 mu1), V never grows by more than a numerical tolerance
    # (1e-4 of its peak; the small bumps are the discrete force distribution changing its active set)
    settled = V[150:]
    assert np.all(np.diff(settled) < 1e-4 * V.max())
    # where V is not negligible it decreases at a rate of the order of the bound of Eq. 6.43
    dt = 1e-3
    k = np.flatnonzero(V[50:-1] > 1e-3 * V[50]) + 50
    rate = -(V[k + 1] - V[k]) / dt
    assert np.median(rate / np.maximum(W[k], 1e-12)) > 0.1


def test_adaptive_weights_stay_bounded(tmp_path):
    """Under high friction and a repeated trajectory the sigma-modification (Eq. 7.31) keeps the RBF
    weights bounded and the friction estimates near their physical bounds."""
    res = execute_run(RunConfig(controller="dsc-adaptive", robot="sphere5", jacobian="geometric",
                                trajectory=SHORT, friction="high", repeat=3, output=str(tmp_path / "a.parquet")))
    assert res.exit_reason == "completed"
    s = res.extra["controller_summary"]
    assert s["joint_friction_weights_max"] < 1.0
    assert s["muscle_friction_weights_max"] < 5.0


def test_ecu_gain_layout_is_complete():
    from msk.model import load_robot

    robot = load_robot("anthrob")
    g = default_ecu_gains(robot)
    assert g.shape == (11, ll.G)
    assert np.all(g[:, ll.G_VLIM] == 12.0)
    np.testing.assert_allclose(g[:, ll.G_FMAX], [50, 50, 50, 50, 50, 90, 90, 80, 170, 80, 50])
