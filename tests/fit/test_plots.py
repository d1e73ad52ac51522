"""msk.fit.plots: the exact geometry the Jacobian plots overlay for simulated sessions only."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from fit_synth import random_poses

from msk.fit.plots import exact_geometry, simulated
from msk.io.session import SessionWriter
from msk.model.path import MusclePaths


def _session(path, robot, source):  # type: ignore[no-untyped-def]
    m = len(robot.muscles)
    with SessionWriter(path, robot, 50.0, 2.0, source) as w:
        w.write(0.0, np.array([0.0, 0.0, 0.0, 1.0, 0.8]), np.zeros(m), np.full(m, 2.0), np.zeros(m))
    return path


def test_exact_jacobian_only_for_simulated_sessions(anthrob, tmp_path):
    names = list(reversed(anthrob.muscle_names))            # the model's order need not be robot.toml's
    def result(*sources):  # type: ignore[no-untyped-def]
        paths = [_session(tmp_path / f"s{i}-{s}.parquet", anthrob, s) for i, s in enumerate(sources)]
        return SimpleNamespace(data=SimpleNamespace(paths=paths, robot=anthrob),
                               model=SimpleNamespace(muscle_names=names))

    alphas = random_poses(anthrob, 4, np.random.default_rng(3))
    sim = result("sim", "sim")
    assert simulated(sim)
    lengths, jac = exact_geometry(sim, alphas)
    truth = MusclePaths(anthrob)
    k = anthrob.muscle_names.index(names[0])
    assert np.allclose(jac[2, 0], truth.jacobian(alphas[2])[k])
    assert np.allclose(lengths[1, 0], truth.lengths(alphas[1])[k])
    assert jac.shape == (4, len(names), anthrob.skeleton.nv)
    mixed = result("sim", "can")                             # a real robot's geometry is not known
    assert not simulated(mixed) and exact_geometry(mixed, alphas) is None
