"""msk.fit.adapted: the online correction folded exactly into the model's polynomial; the model directory."""

from __future__ import annotations

import numpy as np
import pytest

from msk.control.adaptation import ChartBasis
from msk.core.errors import InputError
from msk.fit import load_muscle_model
from msk.fit.adapted import check_model_output, fold_correction, monomials_to_legendre
from msk.fit.model_file import save_model


def test_monomials_to_legendre_is_the_same_polynomial():
    from numpy.polynomial import legendre

    ex = np.array([[2, 1], [0, 3], [1, 0], [0, 0]])
    W = np.array([[0.5, -1.0, 2.0, 0.1]])
    terms = monomials_to_legendre(ex, W)
    z = np.random.default_rng(0).uniform(-1, 1, (20, 2))
    direct = sum(W[0, k] * z[:, 0] ** e[0] * z[:, 1] ** e[1] for k, e in enumerate(ex))
    leg = sum(c[0] * legendre.legval(z[:, 0], [0] * t[0] + [1]) * legendre.legval(z[:, 1], [0] * t[1] + [1])
              for t, c in terms.items())
    np.testing.assert_allclose(leg, direct, atol=1e-12)


def test_fold_is_the_corrected_model_and_loads(anthrob, tmp_path):
    mm = load_muscle_model(anthrob.file("model"))
    basis = ChartBasis.for_skeleton(anthrob.skeleton, 3, mm.ref_quats, mm.poly_center, mm.poly_scale)
    rng = np.random.default_rng(4)
    masks = np.array([basis.mask(basis.joint_vars(mu.joints)) for mu in anthrob.muscles])
    W = rng.normal(scale=1e-3, size=(mm.m, basis.p)) * masks
    folded = fold_correction(mm, basis.exponents, W, {"note": "test"})
    save_model(folded, tmp_path / "m")
    back = load_muscle_model(tmp_path / "m")
    for _ in range(4):
        a = anthrob.skeleton.normalize(np.array([*rng.normal(scale=0.2, size=3), 1.0, rng.uniform(0.3, 1.4)]))
        phi, dphi = basis.features(a)
        np.testing.assert_allclose(back.lengths(a), mm.lengths(a) + W @ phi, atol=1e-12)
        np.testing.assert_allclose(back.jacobian(a), mm.jacobian(a) + W @ dphi, atol=1e-11)
    assert folded.metadata["adaptation"] == {"note": "test"}


def test_model_output_never_replaces_a_directory_unasked(tmp_path):
    check_model_output(tmp_path / "new", overwrite=False)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(InputError, match="--overwrite"):
        check_model_output(tmp_path / "full", overwrite=False)
    check_model_output(tmp_path / "full", overwrite=True)
    with pytest.raises(InputError, match="not a directory"):
        check_model_output(tmp_path / "full" / "x", overwrite=True)
