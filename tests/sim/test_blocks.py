"""msk.sim.blocks: the compiled host periods read the joint sensors as JointSensors.read does."""

import numpy as np

from msk.model.robot import JointSensor
from msk.sim.blocks import HostBlocks, read_joints
from msk.sim.plant import PlantOptions
from msk.sim.sensors import JointSensors


def test_normal_draws_are_scaled_standard_normal_draws():
    """read_joints uses 0 + s z for rng.normal(0, s, k): the same numbers and the same stream."""
    a, b = np.random.default_rng([7, 2]), np.random.default_rng([7, 2])
    got = np.concatenate([a.normal(0.0, 0.01, 3), a.normal(0.0, 0.2, 1), a.normal(0.0, 3.0, 2)])
    z = b.standard_normal(6)
    want = np.concatenate([0.0 + 0.01 * z[:3], 0.0 + 0.2 * z[3:4], 0.0 + 3.0 * z[4:]])
    np.testing.assert_array_equal(got, want)
    assert a.standard_normal() == b.standard_normal()


def test_compiled_joint_reading_equals_the_sensors_read(anthrob):
    """Sample times, latency, noise (spherical and revolute), velocities and offsets: the same readings and
    the same draws as JointSensors.read, period by period."""
    sk = anthrob.skeleton
    tick = 1e-3
    offset = np.linspace(-0.02, 0.03, sk.nv)
    specs = []
    for n in range(len(sk.joints)):
        specs.append(JointSensor(rate=[60.0, 1000.0, 250.0][n % 3], latency=[4.3e-3, 0.0, 2e-3][n % 3],
                                 noise=[0.01, 0.002, 0.0][n % 3], velocity=n % 2 == 0, velocity_noise=0.05))
    ref = JointSensors(anthrob, tick, np.random.default_rng([3, 2]), offset=offset)
    ref.specs = specs
    ours = JointSensors(anthrob, tick, np.random.default_rng([3, 2]), offset=offset)
    ours.specs = specs
    plan = HostBlocks._plan_arrays(ours)
    s_int, s_flt, s_off, draws = plan
    rng = np.random.default_rng(11)
    nj = len(sk.joints)
    last_k = np.full(nj, -1, dtype=np.int64)
    held_ok = np.zeros(nj, dtype=np.bool_)
    held_t, held_q, held_v = np.zeros(nj), np.zeros((nj, 4)), np.zeros((nj, 3))
    alpha, vel = np.empty(sk.nq), np.empty(sk.nv)
    for period in range(1, 120):
        t = np.arange((period - 1) * 5 + 1, period * 5 + 1) * tick
        q = np.array([sk.normalize(sk.neutral() + 0.3 * rng.standard_normal(sk.nq)) for _ in t])
        v = rng.standard_normal((t.shape[0], sk.nv))
        ref.record(t, q, v)
        ours.record(t, q, v)
        want = ref.read(float(t[-1]))
        state = ours.rng.bit_generator.state
        z = ours.rng.standard_normal(draws + 1)
        used = read_joints(float(t[-1]), tick, ours._t, ours._q, ours._v, ours._head, ours._count, s_int, s_flt,
                           s_off, z, 0, last_k, held_ok, held_t, held_q, held_v, alpha, vel)
        ours.rng.bit_generator.state = state
        ours.rng.standard_normal(used)
        np.testing.assert_array_equal(alpha, want.alpha)
        np.testing.assert_array_equal(np.isnan(vel), np.isnan(want.v))
        np.testing.assert_array_equal(vel[~np.isnan(vel)], want.v[~np.isnan(want.v)])
    assert ours.rng.standard_normal() == ref.rng.standard_normal()


def test_fault_drills_take_the_per_period_path(anthrob):
    from msk.backend.faults import Injection
    from msk.sim.backend import SimBackend

    be = SimBackend(anthrob, PlantOptions(), seed=0)
    assert HostBlocks.supports(be)
    be2 = SimBackend(anthrob, PlantOptions(), seed=0, injections=[Injection("heartbeat-loss", 0.5)])
    assert not HostBlocks.supports(be2)
    assert not HostBlocks.supports(SimBackend(anthrob, PlantOptions(dynamics="pinocchio"), seed=0))
