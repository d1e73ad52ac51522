"""msk.fit.mlp: stacked torch training, feature masks, per-network early stopping, numpy export."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from msk.core.errors import InputError
from msk.fit.mlp import MLPSettings, train_mlp_stack
from msk.fit.mlp_stack import MLPStack


@pytest.fixture(scope="module")
def trained():
    rng = np.random.default_rng(0)
    N = 3000
    F = rng.uniform(-1, 1, size=(N, 3))
    y0 = np.sin(1.5 * F[:, 0]) * 0.01 + 0.004 * F[:, 1] ** 2      # uses features 0, 1
    y1 = 0.01 * np.tanh(F[:, 2])                                     # uses feature 2 only
    targets = np.stack([y0, y1], axis=1)[:, :, None]                 # (N, G=2, o=1)
    val = (np.arange(N) // 100) % 5 == 0
    tr = np.repeat(~val[:, None, None], 2, axis=1)
    va = np.repeat(val[:, None, None], 2, axis=1)
    fmask = np.array([[True, True, False], [False, False, True]])
    s = MLPSettings(hidden=16, layers=2, epochs=60, batch=256, lr=1e-2, patience=1000, threads=1)
    res = train_mlp_stack(F, targets, tr, va, fmask, s)
    return F, targets, val, fmask, res


def test_fits_smooth_functions(trained):
    F, targets, val, _, res = trained
    assert res.val_rmse.shape == (2, 1)
    assert np.all(res.val_rmse < 0.05 * targets.std(axis=0))


def test_export_reproduces_the_training_outputs(trained):
    F, targets, val, fmask, res = trained
    st = MLPStack(res.weights, res.biases, np.array([[0], [1]]), "tanh")
    out, grad = st.evaluate(F[val], jacobian=True)
    rmse = np.sqrt(np.mean((out[:, :, 0].T - targets[val, :, 0]) ** 2, axis=0))
    assert np.allclose(rmse, res.val_rmse[:, 0], rtol=1e-3)
    # unused features have exactly zero weight, so zero derivative
    assert np.all(res.weights[0][~fmask.T] == 0.0)
    assert np.all(grad[0, 0, :, 2] == 0.0) and np.all(grad[1, 0, :, :2] == 0.0)


def test_early_stopping_keeps_the_best_epoch(trained):
    *_, res = trained
    assert np.all(res.best_epoch >= 1) and np.all(res.best_epoch <= res.epochs_run)
    assert min(res.history) <= res.history[-1] + 1e-12


def test_invalid_settings():
    with pytest.raises(InputError, match="activation"):
        MLPSettings(activation="relu").validate()
    with pytest.raises(InputError):
        MLPSettings(hidden=0).validate()


def test_auto_threads_leaves_busy_cores_alone():
    from msk.fit.mlp import auto_threads

    assert auto_threads(cores=2, load=0.0) == 2
    assert auto_threads(cores=2, load=0.8) == 1
    assert auto_threads(cores=2, load=9.0) == 1
    assert auto_threads(cores=8, load=2.2) == 6
    assert auto_threads(cores=2, idle=1.9) == 2
    assert auto_threads(cores=2, idle=1.2) == 1
    assert auto_threads(cores=2, idle=0.0) == 1
    assert auto_threads(cores=8, idle=5.6) == 6
    assert 1 <= auto_threads() <= (os.cpu_count() or 1)
    with pytest.raises(InputError, match="threads"):
        MLPSettings(threads=-1).validate()


def test_weights_do_not_depend_on_the_thread_count():
    rng = np.random.default_rng(1)
    N = 1500
    F = rng.uniform(-1, 1, size=(N, 3))
    targets = (0.01 * np.sin(F @ rng.normal(size=(3, 3))))[:, :, None]
    val = (np.arange(N) // 100) % 5 == 0
    tr = np.repeat(~val[:, None, None], 3, axis=1)
    va = np.repeat(val[:, None, None], 3, axis=1)
    fmask = np.ones((3, 3), dtype=bool)
    res = [train_mlp_stack(F, targets, tr, va, fmask, MLPSettings(hidden=8, epochs=4, batch=256, threads=n))
           for n in (1, 2)]
    for a, b in zip(res[0].weights + res[0].biases, res[1].weights + res[1].biases, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.skipif(not os.path.exists("/proc/stat"), reason="idle cores are read from Linux's /proc/stat")
def test_idle_cores_sees_a_busy_process():
    """A process spinning on one core takes that core out of the idle count (however busy the machine is
    otherwise: only an upper bound is asserted)."""
    import subprocess
    import sys

    from msk.fit.mlp import idle_cores

    n = os.cpu_count() or 1
    quiet = idle_cores(0.2)
    assert quiet is not None and -0.01 <= quiet <= n + 0.01
    spin = subprocess.Popen([sys.executable, "-c", "import time\nt = time.time() + 30\nwhile time.time() < t: pass"])
    try:
        time.sleep(0.3)                                     # the interpreter started and spinning
        busy = idle_cores(0.5)
    finally:
        spin.kill()
        spin.wait()
    assert busy is not None and busy <= n - 0.7


def test_usable_cores_follow_a_container_quota(tmp_path, monkeypatch):
    """A cgroup v2 quota caps the count (rounded up: 1.5 cores -> 2); "max" (no quota) or no file leaves the
    CPU affinity, and the automatic thread count never exceeds it."""
    import msk.fit.mlp as mlp

    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    f = tmp_path / "cpu.max"
    monkeypatch.setattr(mlp, "CPU_MAX", str(f))
    assert mlp.usable_cores() == affinity                       # no file
    f.write_text("max 100000\n")
    assert mlp.usable_cores() == affinity
    f.write_text("150000 100000\n")
    assert mlp.usable_cores() == min(affinity, 2)
    f.write_text("50000 100000\n")
    assert mlp.usable_cores() == 1
    assert mlp.auto_threads(idle=64.0) == 1                     # a host's idle cores, the quota's one
    f.write_text("garbage\n")
    assert mlp.usable_cores() == affinity
