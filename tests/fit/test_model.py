"""msk.fit.model: the numpy evaluator -- exact Jacobian (against finite differences on the manifold),
velocity-space mapping, zero columns, hemisphere invariance, coverage, no torch."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest
from fit_synth import manifold_fd, random_model, random_polynomial_base, random_poses

from msk.core.errors import InputError
from msk.fit.model import OutOfDomainWarning
from msk.model import quaternion as quat


@pytest.mark.parametrize("activation,layers", [("tanh", 2), ("silu", 1), ("softplus", 3)])
def test_jacobian_is_the_exact_derivative_in_velocity_space(anthrob, activation, layers):
    rng = np.random.default_rng(0)
    mm = random_model(anthrob, rng, activation=activation, layers=layers)
    for a in random_poses(anthrob, 5, rng):
        L = mm.jacobian(a)
        assert L.shape == (len(anthrob.muscles), anthrob.skeleton.nv)
        assert np.allclose(L, manifold_fd(mm, anthrob.skeleton, a), atol=1e-7, rtol=1e-5)


def test_generic_robot_ball_and_hinge(hopper2):
    rng = np.random.default_rng(1)
    mm = random_model(hopper2, rng)
    for a in random_poses(hopper2, 4, rng):
        assert np.allclose(mm.jacobian(a), manifold_fd(mm, hopper2.skeleton, a), atol=1e-7, rtol=1e-5)


def test_unspanned_columns_are_exactly_zero(anthrob):
    mm = random_model(anthrob, np.random.default_rng(2))
    L = mm.jacobian_batch(random_poses(anthrob, 20, np.random.default_rng(3)))
    elbow = anthrob.skeleton.joint("elbow").idx_v
    for i, mu in enumerate(anthrob.muscles):
        if "elbow" not in mu.joints:
            assert np.all(L[:, i, elbow] == 0.0)
        if "shoulder" not in mu.joints:
            assert np.all(L[:, i, :3] == 0.0)
        assert np.all(np.abs(L[:, i][:, mm.span[i]]) > 0)


def test_quaternion_sign_does_not_matter(anthrob):
    mm = random_model(anthrob, np.random.default_rng(4))
    a = random_poses(anthrob, 1, np.random.default_rng(5))[0]
    b = a.copy()
    b[:4] *= -1.0
    assert np.allclose(mm.lengths(a), mm.lengths(b)) and np.allclose(mm.jacobian(a), mm.jacobian(b))
    c = a.copy()
    c[:4] *= 1.7        # not normalised: normalised before use
    assert np.allclose(mm.jacobian(a), mm.jacobian(c))


def test_batch_equals_single_calls(anthrob):
    mm = random_model(anthrob, np.random.default_rng(6))
    A = random_poses(anthrob, 7, np.random.default_rng(7))
    assert np.allclose(mm.jacobian_batch(A), np.array([mm.jacobian(a) for a in A]))
    assert np.allclose(mm.lengths_batch(A), np.array([mm.lengths(a) for a in A]))
    l, L = mm.lengths_and_jacobian(A[0])
    assert np.allclose(l, mm.lengths(A[0])) and np.allclose(L, mm.jacobian(A[0]))


def test_bad_configuration_shape(anthrob):
    mm = random_model(anthrob, np.random.default_rng(8))
    with pytest.raises(InputError, match="nq = 5"):
        mm.jacobian(np.zeros(4))
    with pytest.raises(InputError):
        mm.lengths_batch(np.zeros((3, 6)))


def test_in_domain_and_warning_once(anthrob):
    rng = np.random.default_rng(9)
    covered = random_poses(anthrob, 4000, rng, shrink=0.5)
    mm = random_model(anthrob, rng, domain_alphas=covered)
    inside = mm.in_domain(random_poses(anthrob, 50, rng, shrink=0.4))
    assert inside.mean() > 0.95
    far = anthrob.skeleton.neutral()
    far[:4] = quat.to_pinocchio(quat.from_axis_angle([1.0, 0, 0], 2.5))
    far[4] = 3.0
    assert mm.in_domain(far) is False
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mm.jacobian(covered[0])                       # inside: silent
    with pytest.warns(OutOfDomainWarning, match="far outside"):
        mm.jacobian(far)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mm.jacobian(far)                              # warned once only


def test_loading_and_evaluating_does_not_import_torch(anthrob, tmp_path):
    from msk.fit.model_file import save_model

    mm = random_model(anthrob, np.random.default_rng(10))
    save_model(mm, tmp_path / "m")
    code = ("import sys, numpy as np\n"
            "from msk.fit import load_muscle_model\n"
            f"mm = load_muscle_model({str(tmp_path / 'm')!r})\n"
            "a = np.array([0.1, 0.0, 0.0, 0.995, 0.5]); mm.jacobian(a); mm.lengths(a); mm.in_domain(a)\n"
            "assert 'torch' not in sys.modules, 'torch was imported'\n")
    subprocess.run([sys.executable, "-c", code], check=True)


# ---- the single-pose path (forward mode, fused weights) against the batch path and an independent torch model
def _structured_model(robot, rng, stacks, degree=3):
    """A random model with the given MLP stacks, every muscle's parts restricted to the joints it spans.

    ``stacks``: (muscle groups (each a list of muscles with the same joints: one network with one output per
    muscle), ensemble copies, hidden sizes, activation).
    """
    from msk.fit.fitting import joint_layout
    from msk.fit.mlp_stack import MLPStack
    from msk.fit.model import MuscleModel

    sk = robot.skeleton
    layout = joint_layout(robot)
    fmap, E, coef, fmask, span = random_polynomial_base(robot, rng, layout, degree, decay=True)
    m = len(robot.muscles)
    mlps = []
    for groups, copies, sizes, activation in stacks:
        o = max(len(g) for g in groups)
        nets = [g for g in groups for _ in range(copies)]
        G = len(nets)
        rows = np.array([g + [g[0]] * (o - len(g)) for g in nets])       # padding adds a zero-weight output
        mask = np.array([fmask[g[0]] for g in nets])                      # (G, n_inputs)
        W = [rng.normal(size=(fmap.n_inputs, G, sizes[0])) * mask.T[:, :, None]]
        b = [rng.normal(size=(G, sizes[0]))]
        for h0, h1 in zip(sizes[:-1], sizes[1:], strict=True):
            W.append(rng.normal(size=(G, h0, h1)) / np.sqrt(h0))
            b.append(rng.normal(size=(G, h1)))
        Wout = rng.normal(scale=0.003, size=(G, sizes[-1], o))
        for gi, g in enumerate(nets):
            Wout[gi, :, len(g):] = 0.0
        W.append(Wout)
        b.append(rng.normal(scale=0.01, size=(G, o)))
        mlps.append(MLPStack(W, b, rows, activation))
    kinds = ["mlp" if any(i in g for st in stacks for g in st[0]) else "polynomial" for i in range(m)]
    return MuscleModel(robot.name, robot.muscle_names, kinds, layout, sk.nq, sk.nv, fmap.ref_quats,
                       rng.normal(size=m), rng.normal(scale=0.1, size=fmap.n_chart),
                       rng.uniform(0.6, 1.2, size=fmap.n_chart), E, coef, mlps, span, [])


SHOULDER, BICEPS, ELBOW = list(range(8)), [8], [9, 10]
STRUCTURES = {
    "grouped tanh + per-muscle softplus, one layer": [
        ([SHOULDER], 2, [16, 12], "tanh"), ([BICEPS, ELBOW[:1], ELBOW[1:]], 1, [8], "softplus")],
    "per-muscle silu 3 layers + tanh ensemble last": [
        ([[i] for i in range(11)], 1, [6, 7, 5], "silu"), ([BICEPS], 3, [10, 10], "tanh")],
    "tanh, one layer, mixed groups": [([SHOULDER, BICEPS, ELBOW], 2, [9], "tanh")],
    "polynomials only, degree 6": [],
}


@pytest.mark.parametrize("name", list(STRUCTURES))
def test_single_pose_path_equals_batch_path(anthrob, name):
    rng = np.random.default_rng(20)
    mm = _structured_model(anthrob, rng, STRUCTURES[name], degree=6 if not STRUCTURES[name] else 3)
    A = random_poses(anthrob, 12, rng)
    Lb, lb = mm.jacobian_batch(A), mm.lengths_batch(A)
    for a, L_ref, l_ref in zip(A, Lb, lb, strict=True):
        L = mm.jacobian(a)
        assert L.shape == (11, 4) and L.flags.c_contiguous
        assert np.allclose(L, L_ref, rtol=1e-11, atol=1e-13)
        assert np.allclose(mm.lengths(a), l_ref, rtol=1e-12, atol=1e-13)
        l2, L2 = mm.lengths_and_jacobian(a)
        assert np.array_equal(L2, L) and np.allclose(l2, l_ref, rtol=1e-12, atol=1e-13)
    a = A[0]
    assert np.allclose(mm.jacobian(a), manifold_fd(mm, anthrob.skeleton, a), atol=1e-7, rtol=1e-5)


def test_single_pose_results_are_fresh_arrays(anthrob):
    mm = _structured_model(anthrob, np.random.default_rng(21), STRUCTURES["tanh, one layer, mixed groups"])
    A = random_poses(anthrob, 2, np.random.default_rng(22))
    L0, l0 = mm.jacobian(A[0]), mm.lengths(A[0])
    keep = L0.copy(), l0.copy()
    mm.jacobian(A[1]), mm.lengths(A[1]), mm.lengths_and_jacobian(A[1])
    assert np.array_equal(L0, keep[0]) and np.array_equal(l0, keep[1])
    bad = A[1].copy()
    bad[4] = np.nan                                   # a NaN pose does not poison later evaluations
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mm.jacobian(bad), mm.lengths(bad)
    assert np.array_equal(mm.jacobian(A[0]), L0) and np.array_equal(mm.lengths(A[0]), l0)


def test_hopper2_single_pose_path_equals_batch_path(hopper2):
    rng = np.random.default_rng(23)
    mm = random_model(hopper2, rng, hidden=12, layers=3)
    A = random_poses(hopper2, 6, rng)
    assert np.allclose(np.array([mm.jacobian(a) for a in A]), mm.jacobian_batch(A), rtol=1e-11, atol=1e-13)
    assert np.allclose(np.array([mm.lengths(a) for a in A]), mm.lengths_batch(A), rtol=1e-12, atol=1e-13)


def _torch_lengths(mm, alpha, v, torch):
    """The model's lengths at alpha (+) v, written independently in torch (float64), for one spherical joint
    followed by revolute joints (the Anthrob): moving-frame increment Q o exp(omega) to first order."""
    t = torch.as_tensor
    q = t(alpha[:4])                                                    # Pinocchio (x, y, z, w)
    om = v[:3] / 2
    Q = torch.stack([q[3] * om[0] + q[0] + q[1] * om[2] - q[2] * om[1],   # q o (om, 1), Hamilton product
                     q[3] * om[1] + q[1] + q[2] * om[0] - q[0] * om[2],
                     q[3] * om[2] + q[2] + q[0] * om[1] - q[1] * om[0],
                     q[3] - q[0] * om[0] - q[1] * om[1] - q[2] * om[2]])
    A = torch.cat([Q, t(alpha[4:]) + v[3:]])
    F = A @ t(mm.fmap.G)
    x = F[:4] / torch.linalg.norm(F[:4])
    x = x * torch.sign(x[0])
    F = torch.cat([x, F[4:]])
    C = F[t(mm.fmap.chart_from_f)]
    z = (C - t(mm.poly_center)) / t(mm.poly_scale)
    deg = int(mm.poly_exponents.max())
    P = [torch.ones_like(z), z]
    for n in range(1, deg):
        P.append(((2 * n + 1) * z * P[n] - n * P[n - 1]) / (n + 1))
    P = torch.stack(P)                                                   # (deg+1, n_chart)
    B = torch.stack([torch.prod(P[t(e), torch.arange(len(e))]) for e in mm.poly_exponents])
    lengths = t(mm.poly_coef) @ B + t(mm.offset)
    w, x1, y1, z1 = x
    R = torch.stack([1 - 2 * (y1 * y1 + z1 * z1), 2 * (x1 * y1 - w * z1), 2 * (x1 * z1 + w * y1),
                     2 * (x1 * y1 + w * z1), 1 - 2 * (x1 * x1 + z1 * z1), 2 * (y1 * z1 - w * x1),
                     2 * (x1 * z1 - w * y1), 2 * (y1 * z1 + w * x1), 1 - 2 * (x1 * x1 + y1 * y1)])
    inp = [x, R]
    for qe in F[4:]:
        inp.append(torch.stack([qe, torch.cos(qe), torch.sin(qe)]))
    E = torch.cat(inp)
    act = {"tanh": torch.tanh, "silu": torch.nn.functional.silu, "softplus": torch.nn.functional.softplus}
    for st in mm.mlps:
        f = act[st.activation]
        h = f(torch.einsum("i,igh->gh", E, t(st.weights[0])) + t(st.biases[0]))
        for W, b in zip(st.weights[1:-1], st.biases[1:-1], strict=True):
            h = f(torch.einsum("gh,ghj->gj", h, t(W)) + t(b))
        out = torch.einsum("gh,gho->go", h, t(st.weights[-1])) + t(st.biases[-1])
        lengths = lengths.index_add(0, t(st.rows.reshape(-1)), out.reshape(-1))
    return lengths


def test_shipped_anthrob_model_against_torch_autograd(anthrob):
    """The shipped model's fast Jacobian equals torch autograd of an independent torch version of the model."""
    torch = pytest.importorskip("torch")
    from msk.fit import load_muscle_model

    mm = load_muscle_model(anthrob.directory / "model")
    assert [j.kind for j in mm.joints] == ["spherical", "revolute"]
    rng = np.random.default_rng(24)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfDomainWarning)
        for a in random_poses(anthrob, 6, rng, shrink=0.6):
            v0 = torch.zeros(anthrob.skeleton.nv, dtype=torch.float64)
            L_torch = torch.autograd.functional.jacobian(lambda v, a=a: _torch_lengths(mm, a, v, torch), v0)
            l_torch = _torch_lengths(mm, a, v0, torch).detach().numpy()
            scale = np.abs(L_torch.numpy()).max()
            assert np.allclose(mm.jacobian(a), L_torch.numpy(), rtol=1e-9, atol=1e-11 * scale)
            assert np.allclose(mm.lengths(a), l_torch, rtol=1e-12, atol=1e-12)
            assert np.allclose(mm.jacobian_batch(a[None])[0], L_torch.numpy(), rtol=1e-9, atol=1e-11 * scale)


@pytest.mark.parametrize("name", list(STRUCTURES))
def test_compiled_kernel_equals_the_numpy_single_pose_path(anthrob, name):
    """msk.fit.compiled.evaluate (what lengths / jacobian call) against the former numpy evaluation."""
    rng = np.random.default_rng(24)
    mm = _structured_model(anthrob, rng, STRUCTURES[name], degree=6 if not STRUCTURES[name] else 3)
    for a in random_poses(anthrob, 10, rng):
        l, L = mm.lengths_and_jacobian(a)
        l0, _ = mm._single_numpy(a, False)
        _, L0 = mm._single_numpy(a, True, lengths=False)
        np.testing.assert_allclose(l, l0, rtol=1e-12, atol=1e-14 * np.abs(l0).max())
        np.testing.assert_allclose(L, L0, rtol=1e-12, atol=1e-14 * np.abs(L0).max())


def test_shipped_model_compiled_equals_numpy_and_finite_differences(anthrob):
    from msk.fit import load_muscle_model

    mm = load_muscle_model(anthrob.file("model"))
    rng = np.random.default_rng(25)
    for a in random_poses(anthrob, 8, rng):
        a = anthrob.skeleton.normalize(a)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OutOfDomainWarning)
            l, L = mm.lengths_and_jacobian(a)
            l0, _ = mm._single_numpy(a, False)
            _, L0 = mm._single_numpy(a, True, lengths=False)
            fd = manifold_fd(mm, anthrob.skeleton, a)
        assert np.max(np.abs(l - l0)) <= 1e-12 * np.max(np.abs(l0))
        assert np.max(np.abs(L - L0)) <= 1e-12 * np.max(np.abs(L0))
        np.testing.assert_allclose(L, fd, atol=1e-8 * np.abs(L).max() + 1e-10, rtol=1e-5)


def test_compiled_tanh_within_two_ulp_of_numpy():
    from msk.fit.compiled import _activate

    x = np.concatenate([np.linspace(-25, 25, 4001), np.geomspace(1e-300, 1e-2, 200),
                        -np.geomspace(1e-300, 1e-2, 200), [0.0, -0.0, 0.34657359, 0.6931471805599453]])
    h, d = np.empty_like(x), np.empty_like(x)
    _activate(0, x, h, d, x.size)
    ref = np.tanh(x)
    assert np.all(np.abs(h - ref) <= 2 * np.spacing(np.abs(ref)) + 1e-320)
    np.testing.assert_allclose(d, 1 - ref * ref, rtol=0, atol=1e-15)
