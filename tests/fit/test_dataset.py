"""msk.fit.dataset: measured lengths, force band, blocked split, bad-input errors."""

from __future__ import annotations

import numpy as np
import pytest
from fit_synth import write_synthetic_session

from msk.core.errors import DataFileError, InputError
from msk.fit.dataset import blocked_split, build_dataset, measured_lengths
from msk.io.session import read_session


@pytest.fixture(scope="module")
def session(anthrob, tmp_path_factory):
    p = tmp_path_factory.mktemp("ds") / "s.parquet"
    truth = write_synthetic_session(p, anthrob, duration=120.0, seed=3)
    return read_session(p, anthrob), truth


def test_measured_lengths_follow_eq_4_48(anthrob, session):
    s, truth = session
    l = measured_lengths(s, anthrob, "model")
    # l = l0 - R_S theta + g^-1(f): equal to the true length up to a constant (force-sensor noise only)
    d = l - truth["lengths"]
    noise = np.array([anthrob.sensors.force_noise / mu.stiffness for mu in anthrob.muscles])
    assert np.all(np.std(d, axis=0) < 1.5 * noise)
    l_none = measured_lengths(s, anthrob, "none")
    assert np.all(np.std(l_none - truth["lengths"], axis=0) > np.std(d, axis=0))
    with pytest.raises(InputError, match="spring"):
        measured_lengths(s, anthrob, "linear")


def test_force_band_and_masks(anthrob, session):
    s, _ = session
    d = build_dataset([s], anthrob, force_band=0.5, val_fraction=0.2, seed=1)
    assert np.array_equal(d.in_band, np.abs(s.force - 2.0) <= 0.5)
    assert not (d.train & d.val).any()
    assert not (d.train & ~d.in_band).any() and not (d.val & ~d.in_band).any()
    share = d.val_rows.sum() / d.n
    assert 0.12 < share < 0.25


def test_blocked_split_leaves_a_guard_between_train_and_val():
    t = np.arange(30000) / 50.0
    val, guard = blocked_split(t, 0.2, block=10.0, guard=1.0, rng=np.random.default_rng(0))
    train = ~val & ~guard
    # no training sample within 1 s of a validation sample
    tv, tt = t[val], t[train]
    j = np.searchsorted(tv, tt)
    near = np.minimum(np.abs(tt - tv[np.clip(j, 0, len(tv) - 1)]), np.abs(tt - tv[np.clip(j - 1, 0, len(tv) - 1)]))
    assert near.min() >= 1.0 - 1e-9
    # validation blocks are spread over the whole recording: one per stratum of 5 blocks
    blocks = np.unique((tv // 10).astype(int))
    assert len(blocks) == 12            # 60 blocks of 10 s, one in five
    assert np.all(np.diff(blocks) <= 9)


def test_blocked_split_is_seeded():
    t = np.arange(5000) / 50.0
    a, _ = blocked_split(t, 0.2, 10.0, 1.0, np.random.default_rng(5))
    b, _ = blocked_split(t, 0.2, 10.0, 1.0, np.random.default_rng(5))
    assert np.array_equal(a, b)


def test_multiple_sessions_concatenate(anthrob, session, tmp_path):
    s, _ = session
    p2 = tmp_path / "s2.parquet"
    write_synthetic_session(p2, anthrob, duration=60.0, seed=4)
    s2 = read_session(p2, anthrob)
    d = build_dataset([s, s2], anthrob)
    assert d.n == len(s) + len(s2) and d.n_sessions == 2
    assert set(np.unique(d.session)) == {0, 1}
    assert d.val_rows[d.session == 1].any()


def test_too_few_samples_in_band_names_the_file(anthrob, session):
    s, _ = session
    with pytest.raises(DataFileError, match="too few samples in the force band") as e:
        build_dataset([s], anthrob, force_band=1.0, min_samples=len(s) + 1)
    assert str(s.path) in str(e.value)
    with pytest.raises(DataFileError, match="no sample has a force within"):
        build_dataset([s], anthrob, force_band=1e-9)
    with pytest.raises(InputError):
        build_dataset([s], anthrob, val_fraction=0.0)


def test_sensor_delays_are_latency_plus_half_a_sample_period(anthrob):
    from msk.fit.dataset import sensor_delays

    d = sensor_delays(anthrob)
    sh, el = anthrob.sensors.joints["shoulder"], anthrob.sensors.joints["elbow"]
    assert d["shoulder"] == pytest.approx(sh.latency + 0.5 / sh.rate)
    assert d["elbow"] == pytest.approx(el.latency + 0.5 / el.rate)


def test_shift_poses_moves_along_the_recording(anthrob):
    from msk.fit.dataset import shift_poses
    from msk.model import quaternion as quat

    t = np.concatenate([np.arange(100) * 0.02, np.arange(50) * 0.02])          # two stretches (t restarts)
    w = 0.7                                                                     # rad/s about a fixed axis
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    q = np.array([quat.to_pinocchio(quat.from_axis_angle(axis, w * x)) for x in t])
    q[1::3] *= -1.0                                                             # either sign of a quaternion
    alpha = np.column_stack([q, 0.2 + 0.5 * t])
    out = shift_poses(t, alpha, anthrob, {"shoulder": 0.012, "elbow": 0.004})
    inner = np.r_[1:99, 101:149]
    assert np.allclose(out[inner, 4], 0.2 + 0.5 * (t[inner] + 0.004))
    want = np.array([quat.to_pinocchio(quat.from_axis_angle(axis, w * (x + 0.012))) for x in t[inner]])
    got = out[inner, :4]
    # slerp follows a constant-rate rotation exactly; the sign is continuous with the stretch's first sample
    assert np.allclose(np.abs(np.einsum("ij,ij->i", got, want)), 1.0, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", got[1:], got[:-1])[np.diff(inner) == 1] > 0.0)
    ends = [99, 149]                                                            # a stretch's end keeps its pose
    assert np.allclose(out[ends, 4], alpha[ends, 4])
    assert np.allclose(np.abs(np.einsum("ij,ij->i", out[ends, :4], alpha[ends, :4])), 1.0)
    assert np.array_equal(shift_poses(t, alpha, anthrob, {}), alpha)


def test_shift_poses_slerps_between_neighbouring_samples(anthrob):
    """Between two random orientations the shifted pose is the explicit slerp formula
    (sin((1-u) W) a + sin(u W) b) / sin W, cos W = a.b >= 0, to 1e-12."""
    from msk.fit.dataset import shift_poses
    from msk.model import quaternion as quat

    rng = np.random.default_rng(8)
    t = np.arange(60) * 0.02
    q = quat.normalize(rng.standard_normal((60, 4)))                            # thesis order
    alpha = np.column_stack([quat.to_pinocchio(q), rng.standard_normal(60)])
    out = shift_poses(t, alpha, anthrob, {"shoulder": 0.007})
    u = 0.007 / 0.02
    for i in range(59):
        a, b = q[i], q[i + 1] * (1.0 if q[i] @ q[i + 1] >= 0.0 else -1.0)
        W = np.arccos(np.clip(a @ b, -1.0, 1.0))
        want = (np.sin((1 - u) * W) * a + np.sin(u * W) * b) / np.sin(W)
        got = quat.to_thesis(out[i, :4])
        assert abs(abs(got @ want) - 1.0) < 1e-12
        assert np.allclose(min(np.abs(got - want).max(), np.abs(got + want).max()), 0.0, atol=1e-12)
    assert np.array_equal(out[:, 4], alpha[:, 4])                               # elbow not shifted
