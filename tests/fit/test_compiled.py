"""msk.fit.compiled: the single-pose kernel against the numpy reference (``MuscleModel._single_numpy``) by
value and against finite differences on the manifold, on the shipped Anthrob model and on synthetic models
of other robots and shapes (widths that are not multiples of the 8-lane block, 1-3 layers, every activation,
several outputs per network); its results are new arrays at every call; its vector tanh."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from fit_synth import manifold_fd, random_model, random_poses

from msk.fit import compiled
from msk.fit.model import OutOfDomainWarning


def assert_equals_reference(mm, a):  # type: ignore[no-untyped-def]
    """The kernel's lengths and Jacobian at ``a`` equal the numpy evaluation to 1e-12 of the largest entry."""
    l, L = mm.lengths_and_jacobian(a)
    l0, _ = mm._single_numpy(a, False)
    _, L0 = mm._single_numpy(a, True, lengths=False)
    assert l.shape == l0.shape and L.shape == L0.shape
    assert np.max(np.abs(l - l0)) <= 1e-12 * np.max(np.abs(l0))
    assert np.max(np.abs(L - L0)) <= 1e-12 * np.max(np.abs(L0))
    return l, L


def test_shipped_anthrob_model_by_value_and_by_finite_differences(anthrob):
    from msk.fit import load_muscle_model

    mm = load_muscle_model(anthrob.file("model"))
    rng = np.random.default_rng(31)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfDomainWarning)
        for a in random_poses(anthrob, 12, rng, shrink=0.8):
            a = anthrob.skeleton.normalize(a)
            _, L = assert_equals_reference(mm, a)
            np.testing.assert_allclose(L, manifold_fd(mm, anthrob.skeleton, a),
                                       atol=1e-8 * np.abs(L).max() + 1e-10, rtol=1e-5)
            np.testing.assert_array_equal(mm.jacobian(a), L)


@pytest.mark.parametrize("robot_name", ["anthrob", "hopper2", "sphere5"])
@pytest.mark.parametrize("activation,hidden,layers", [("tanh", 13, 2), ("silu", 5, 1), ("softplus", 8, 3),
                                                      ("tanh", 32, 2)])
def test_synthetic_models_by_value_and_by_finite_differences(request, robot_name, activation, hidden, layers):
    """Other robots (ball and hinge joints, five spheres) and shapes: widths padded to the 8-lane block,
    zero first-layer rows of the joints a muscle does not span left out."""
    robot = request.getfixturevalue(robot_name)
    rng = np.random.default_rng(7 + hidden + layers)
    mm = random_model(robot, rng, hidden=hidden, layers=layers, activation=activation)
    for a in random_poses(robot, 4, rng):
        _, L = assert_equals_reference(mm, a)
        np.testing.assert_allclose(L, manifold_fd(mm, robot.skeleton, a), atol=1e-7, rtol=1e-5)


def test_results_are_new_arrays_at_every_call(anthrob):
    """Callers keep what they got (the adaptation monitor caches (l, L) per pose): a later call at another pose
    must not overwrite it."""
    rng = np.random.default_rng(3)
    mm = random_model(anthrob, rng)
    a1, a2 = random_poses(anthrob, 2, rng)
    l1, L1 = mm.lengths_and_jacobian(a1)
    keep = l1.copy(), L1.copy()
    l2, L2 = mm.lengths_and_jacobian(a2)
    J2 = mm.jacobian(a2)
    m2 = mm.lengths(a2)
    assert l2 is not l1 and L2 is not L1 and J2 is not L2 and m2 is not l2
    np.testing.assert_array_equal(l1, keep[0])
    np.testing.assert_array_equal(L1, keep[1])
    assert not np.array_equal(L1, L2)


def test_lengths_alone_equal_the_lengths_of_the_joint_evaluation(anthrob):
    """Without the derivatives the kernel computes the same lengths, bit for bit (same operations per lane)."""
    from msk.fit import load_muscle_model

    mm = load_muscle_model(anthrob.file("model"))
    rng = np.random.default_rng(5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfDomainWarning)
        for a in random_poses(anthrob, 5, rng, shrink=0.8):
            a = anthrob.skeleton.normalize(a)
            np.testing.assert_array_equal(mm.lengths(a), mm.lengths_and_jacobian(a)[0])


def test_the_first_layer_keeps_only_the_inputs_a_network_uses(anthrob):
    """The shoulder muscles' networks do not see the elbow (their weights there are zero): their first layer
    is packed without those rows; the biceps' networks keep all 16 + 1 used inputs (chart, rotation matrix,
    elbow angle, cos, sin; the bias row apart)."""
    from msk.fit import load_muscle_model

    mm = load_muscle_model(anthrob.file("model"))
    I = mm._packed.ints                                                   # noqa: E741
    rows = [I[I[compiled._I_NETS] + k * I[compiled._NTW] + compiled._T_NR] for k in range(I[compiled._NNETS])]
    biceps = mm.muscle_names.index("biceps") if "biceps" in mm.muscle_names else 8
    n_biceps = sum(int(np.sum(st.rows == biceps)) for st in mm.mlps)
    assert sorted(rows)[-n_biceps:] == [mm.fmap.n_inputs] * n_biceps
    assert min(rows) < mm.fmap.n_inputs


def test_vector_tanh_within_two_ulp_of_numpy():
    from numba import njit

    from msk.fit.compiled import _activate, _tanh_n

    @njit
    def vec(x, h, d):  # type: ignore[no-untyped-def]
        _tanh_n(x, 0, h, 0, d, 0, x.size)

    x = np.concatenate([np.linspace(-25, 25, 4001), np.geomspace(1e-300, 1e-2, 200),
                        -np.geomspace(1e-300, 1e-2, 200), [0.0, -0.0, 0.34657359, 0.6931471805599453]])
    x = np.concatenate([x, np.full(-x.size % 8, 0.5)])
    h, d = np.empty_like(x), np.empty_like(x)
    vec(x, h, d)
    ref = np.tanh(x)
    assert np.all(np.abs(h - ref) <= 2 * np.spacing(np.abs(ref)) + 1e-320)
    np.testing.assert_allclose(d, 1 - ref * ref, rtol=0, atol=1e-15)
    hs, ds = np.empty_like(x), np.empty_like(x)
    _activate(0, x, hs, ds, x.size)                                      # the scalar version: the same numbers
    np.testing.assert_array_equal(h, hs)
    np.testing.assert_array_equal(d, ds)


def _net_column(mm, col):  # type: ignore[no-untyped-def]
    I = mm._packed.ints                                                   # noqa: E741
    return [int(I[I[compiled._I_NETS] + k * I[compiled._NTW] + col]) for k in range(I[compiled._NNETS])]


def test_float32_hidden_weights_give_the_same_bits(anthrob, monkeypatch):
    """The shipped model's hidden layers were trained in float32: packed as float32 (two to a slot, widened
    on loading) the kernel returns exactly what it returns with every weight stored as float64."""
    from msk.fit import load_muscle_model

    args = []
    real = compiled.pack
    monkeypatch.setattr(compiled, "pack", lambda *a, **k: args.append((a, k)) or real(*a, **k))
    mm = load_muscle_model(anthrob.file("model"))
    monkeypatch.undo()
    assert set(_net_column(mm, compiled._T_F32)) == {1}
    wide = real(*args[0][0], **args[0][1], f32=False)
    assert wide.flts.size > mm._packed.flts.size
    rng = np.random.default_rng(17)
    l, L = np.empty(wide.m), np.empty((wide.m, wide.nv))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfDomainWarning)
        for a in random_poses(anthrob, 8, rng, shrink=0.8):
            a = anthrob.skeleton.normalize(a)
            compiled.evaluate(a, wide.ints, wide.flts, l, L, True)
            l32, L32 = mm.lengths_and_jacobian(a)
            np.testing.assert_array_equal(l32, l)
            np.testing.assert_array_equal(L32, L)


@pytest.mark.parametrize("hidden,layers", [(13, 3), (32, 2), (8, 2)])
def test_float32_hidden_layers_of_other_widths(hopper2, hidden, layers):
    """Hidden layers of float32 numbers in widths padded to 16 and 8 and in three layers: stored as float32
    (the widened 16- and 8-lane products and the backward dot products), equal to the numpy evaluation and
    to finite differences; random float64 weights stay float64."""
    rng = np.random.default_rng(hidden + layers)
    mm = random_model(hopper2, rng, hidden=hidden, layers=layers, float32_hidden=True)
    assert set(_net_column(mm, compiled._T_F32)) == {1}
    assert set(_net_column(random_model(hopper2, rng, hidden=hidden, layers=layers), compiled._T_F32)) == {0}
    for a in random_poses(hopper2, 4, rng):
        _, L = assert_equals_reference(mm, a)
        np.testing.assert_allclose(L, manifold_fd(mm, hopper2.skeleton, a), atol=1e-7, rtol=1e-5)
