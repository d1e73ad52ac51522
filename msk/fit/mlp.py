"""Training of the muscle-length MLPs with torch (Section 2.3.2, Eq. 2.17-2.29; Section 4.3.3).

Only fitting needs torch: the trained weights are exported to numpy (:class:`msk.fit.mlp_stack.MLPStack`,
input normalisation and output scaling folded into the first and last layers), and the model evaluates
and differentiates them without torch.

``G`` networks of identical shape are trained together as one batched ("stacked") network: each network
sees only the features of the joints its muscles span (its other input weights are held at zero), has
``o`` outputs (one per muscle: ``o = 1`` for per-muscle networks, the group's muscles for per-group
networks) and its own loss, normalised inputs and outputs, and its own early stopping on the validation
samples (the weights of its best validation epoch are kept).  Adam with a one-cycle learning-rate schedule;
smooth activations (tanh by default), so that the derivative -- the muscle Jacobian -- is smooth too.

The backward pass is written out (the chain rule of the forward pass, Eq. 2.24-2.29) on preallocated
buffers instead of autograd's graph: the same arithmetic up to float32 rounding at 0.6x the CPU time
(docs/fit-jacobian.md, "Fit time against issue 18's 45 s").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from msk.core.errors import InputError
from msk.fit.mlp_stack import ACTIVATIONS

Array = NDArray[np.float64]


@dataclass
class MLPSettings:
    """MLP training settings: ``hidden`` neurons per hidden layer, ``layers`` hidden layers, ``activation``,
    ``epochs`` (upper bound; early stopping ends a network earlier), minibatch ``batch`` size, peak
    learning rate ``lr``, ``weight_decay``, ``patience`` (epochs without a validation improvement before
    training stops), ``seed`` and torch ``threads`` (0: :func:`auto_threads`, the cores the machine leaves idle,
    measured when the training starts; the trained weights do not depend on it, tests/fit/test_mlp.py)."""

    hidden: int = 32
    layers: int = 2
    activation: str = "tanh"
    epochs: int = 150
    batch: int = 2048
    lr: float = 3e-3
    weight_decay: float = 0.0
    patience: int = 80
    eval_every: int = 2
    seed: int = 0
    threads: int = 0

    def validate(self) -> None:
        if self.activation not in ACTIVATIONS:
            raise InputError(f"unknown activation {self.activation!r}; valid: {', '.join(ACTIVATIONS)}")
        for name in ("hidden", "layers", "epochs", "batch"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"MLP setting {name} must be at least 1, got {getattr(self, name)}")
        if int(self.threads) < 0:
            raise InputError(f"--threads must be 0 (automatic) or a positive count, got {self.threads}")
        if not self.lr > 0:
            raise InputError(f"MLP learning rate must be positive, got {self.lr}")


#: cgroup v2's CPU quota of this process's group ("max PERIOD" or "QUOTA PERIOD" [us]), as in a container
CPU_MAX = "/sys/fs/cgroup/cpu.max"


def usable_cores() -> int:
    """The cores this process may use: its CPU affinity, capped by a cgroup v2 CPU quota (:data:`CPU_MAX`,
    rounded up), at least 1.  In a container the machine's core count is the host's, not the quota."""
    import os

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        with open(CPU_MAX) as f:
            quota, period = f.read().split()[:2]
        if quota != "max":
            n = min(n, -(-int(quota) // int(period)))
    except (OSError, ValueError):
        pass
    return max(1, int(n))


def idle_cores(window: float = 0.3, cores: int | None = None) -> float | None:
    """The cores the machine leaves idle now: the idle share of all CPU time in ``/proc/stat`` over
    ``window`` seconds (idle + iowait, this process asleep meanwhile), times the core count (default
    :func:`usable_cores`); None where there is no ``/proc/stat`` (not Linux)."""

    def read() -> tuple[int, int]:
        with open("/proc/stat") as f:
            vals = [int(x) for x in f.readline().split()[1:9]]     # user nice system idle iowait irq softirq steal
        return vals[3] + vals[4], sum(vals)

    try:
        i0, t0 = read()
        time.sleep(window)
        i1, t1 = read()
    except (OSError, ValueError, IndexError):
        return None
    n = int(cores if cores is not None else usable_cores())
    return n * (i1 - i0) / (t1 - t0) if t1 > t0 else None


def auto_threads(cores: int | None = None, load: float | None = None, idle: float | None = None) -> int:
    """Torch threads for training: the cores the machine leaves idle, at least 1 and at most ``cores``
    (default :func:`usable_cores`).  ``idle`` (cores) is measured by :func:`idle_cores` unless given;
    ``load`` (a load average, the work of other processes) instead gives ``cores - load`` idle cores; where
    neither can be had, the 1-minute load average.

    Measured on the 2-core machines of issue 18 (docs/fit-jacobian.md): with other jobs running, a second
    torch thread that has no idle core to run on made each training step 2.6 times slower, not faster; on
    an idle machine two threads fit the 60 000 Anthrob samples in 42 s against 70 s with one.  The load
    average is not what decides by default: it counts this process's own work of the last minute (reading
    the session, the polynomials), so on an idle machine it often stood near 1 when the training began.
    """
    import os

    n = int(cores if cores is not None else usable_cores())
    if idle is None and load is None:
        idle = idle_cores(cores=n)
    if idle is None:
        if load is None:
            try:
                load = os.getloadavg()[0]
            except (OSError, AttributeError):  # pragma: no cover - no load average (Windows)
                load = 0.0
        idle = n - float(load)
    return max(1, min(n, int(float(idle) + 0.5)))


@dataclass
class MLPTrainResult:
    """Exported weights (see :class:`msk.fit.mlp_stack.MLPStack`) and the training record.

    ``val_rmse`` (G, o) [target units] at the kept epoch ``best_epoch`` (G,); ``epochs_run``; ``seconds``.
    """

    weights: list[Array]
    biases: list[Array]
    val_rmse: Array
    best_epoch: NDArray[np.int64]
    epochs_run: int
    seconds: float
    history: list[float] = field(default_factory=list)


def train_mlp_stack(F: Array, targets: Array, train: NDArray[np.bool_], val: NDArray[np.bool_],
                    feature_mask: NDArray[np.bool_], settings: MLPSettings,
                    target_scale: Array | None = None,
                    progress: Callable[[float], None] | None = None) -> MLPTrainResult:
    """Train G stacked MLPs.

    ``F`` (N, n_features) inputs; ``targets`` (N, G, o) [m]; ``train``/``val`` (N, G, o) masks (a False
    entry leaves that output out of the loss: out-of-band samples, padding of smaller groups);
    ``feature_mask`` (G, n_features) the inputs each network may use; ``target_scale`` (G, o) the output
    normalisation (default: the standard deviation of the training targets).
    """
    import torch

    settings.validate()
    N, nf = F.shape
    _, G, o = targets.shape
    H, nl = int(settings.hidden), int(settings.layers)
    old_threads = torch.get_num_threads()
    threads = int(settings.threads) if int(settings.threads) > 0 else auto_threads()
    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    try:
        rows_tr = np.flatnonzero(train.any(axis=(1, 2)))
        rows_va = np.flatnonzero(val.any(axis=(1, 2)))
        fm = feature_mask.astype(float)
        # input normalisation (training rows), output normalisation per network output
        mx = F[rows_tr].mean(axis=0)
        sx = F[rows_tr].std(axis=0)
        sx = np.where(sx > 1e-9, sx, 1.0)
        w = train.astype(float)
        cnt = np.maximum(w.sum(axis=0), 1.0)
        my = (np.where(train, targets, 0.0)).sum(axis=0) / cnt
        if target_scale is None:
            var = (np.where(train, (targets - my) ** 2, 0.0)).sum(axis=0) / cnt
            sy = np.sqrt(np.maximum(var, 1e-24))
        else:
            sy = np.asarray(target_scale, dtype=float).reshape(G, o)
        Xn = torch.tensor((F - mx) / sx, dtype=torch.float32)
        Yn = torch.tensor(np.where(train | val, (targets - my) / sy, 0.0), dtype=torch.float32)
        Wtr = torch.tensor(train, dtype=torch.float32)
        Wva = torch.tensor(val, dtype=torch.float32)
        mask_in = torch.tensor(fm[:, :, None], dtype=torch.float32)          # (G, nf, 1)

        gen = torch.Generator().manual_seed(int(settings.seed))
        rng = np.random.default_rng(settings.seed)

        def init(rows: int, fan_in: int, fan_out: int, gain: float = 1.0) -> torch.Tensor:
            bound = gain * np.sqrt(6.0 / (fan_in + fan_out))                   # Glorot uniform
            return ((torch.rand(G, rows, fan_out, generator=gen) * 2 - 1) * bound).requires_grad_()

        n_in = np.maximum(fm.sum(axis=1), 1)
        params: list[torch.Tensor] = []
        W0 = init(nf, int(n_in.max()), H)
        with torch.no_grad():
            W0 *= mask_in
        params += [W0, torch.zeros(G, 1, H, requires_grad=True)]
        for _ in range(nl - 1):
            params += [init(H, H, H), torch.zeros(G, 1, H, requires_grad=True)]
        params += [init(H, H, o, 0.1), torch.zeros(G, 1, o, requires_grad=True)]
        tanh = settings.activation == "tanh"

        def forward(x: torch.Tensor, bufs: list[torch.Tensor] | None = None,
                    keep: bool = False) -> tuple[torch.Tensor, list[torch.Tensor], list[torch.Tensor]]:
            """(B, nf) -> outputs (G, B, o); with ``keep`` also the layer inputs (G, B, .) and (for
            activations other than tanh, whose derivative comes from its output) the pre-activations.
            ``bufs``: preallocated (G, B, H) arrays for the layers' outputs (reused every step)."""
            h = x.unsqueeze(0).expand(G, -1, -1)
            hs, pre = [h], []
            for k in range(nl):
                W = params[0] * mask_in if k == 0 else params[2 * k]
                if bufs is not None:
                    a = torch.baddbmm(params[2 * k + 1], h, W, out=bufs[k])
                else:
                    a = torch.baddbmm(params[2 * k + 1], h, W)
                if tanh:
                    # tanh(a) = 2 sigmoid(2 a) - 1, in place: torch's tanh_ is the slower of the two (a float32
                    # (19, 2048, 32) layer, one thread, AMD EPYC: tanh_ 4.24 ms, this 1.73 ms; they agree to
                    # 1.8e-7, float32's rounding at 1; tanh' = 1 - h^2 below takes h as it is)
                    h = torch.sigmoid(a.mul_(2.0), out=a).mul_(2.0).sub_(1.0)
                else:
                    if keep:
                        pre.append(a)
                    h = (torch.nn.functional.silu(a) if settings.activation == "silu"
                         else torch.nn.functional.softplus(a))
                if keep:
                    hs.append(h)
            return torch.baddbmm(params[-1], h, params[-2]), hs, pre

        def backward(r: torch.Tensor, hs: list[torch.Tensor], pre: list[torch.Tensor],
                     scratch: list[torch.Tensor]) -> list[torch.Tensor]:
            """The gradients of the loss (in the order of ``params``) from ``r`` = d loss / d outputs
            (G, B, o): the chain rule of :func:`forward` written out (Eq. 2.24-2.29), without autograd's
            graph and its copies.  ``scratch``: two preallocated (G, B, H) arrays."""
            out: list[torch.Tensor | None] = [None] * len(params)
            out[-2] = torch.bmm(hs[-1].transpose(1, 2), r)
            out[-1] = r.sum(dim=1, keepdim=True)
            d = torch.bmm(r, params[-2].transpose(1, 2), out=scratch[0])     # d loss / d h (G, B, H)
            for k in range(nl - 1, -1, -1):
                if tanh:                                                       # tanh' = 1 - h^2
                    d = torch.ops.aten.tanh_backward.grad_input(d, hs[k + 1], grad_input=d)
                elif settings.activation == "silu":                            # s (1 + a (1 - s))
                    sg = torch.sigmoid(pre[k])
                    d.mul_(sg * (1.0 + pre[k] * (1.0 - sg)))
                else:                                                          # softplus' = sigmoid
                    d.mul_(torch.sigmoid(pre[k]))
                gW = torch.bmm(hs[k].transpose(1, 2), d)
                out[2 * k] = gW.mul_(mask_in) if k == 0 else gW
                out[2 * k + 1] = d.sum(dim=1, keepdim=True)
                if k > 0:
                    d = torch.bmm(d, params[2 * k].transpose(1, 2),
                                  out=scratch[1] if d is scratch[0] else scratch[0])
            return [g for g in out if g is not None]

        bs = int(min(settings.batch, max(len(rows_tr), 1)))
        n_batches = max(1, len(rows_tr) // bs)
        steps = settings.epochs * n_batches
        opt = torch.optim.Adam(params, lr=settings.lr, weight_decay=settings.weight_decay)
        sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=settings.lr, total_steps=steps,
                                                    pct_start=0.15)
        best = np.full(G, np.inf)
        best_epoch = np.zeros(G, dtype=np.int64)
        best_params = [p.detach().clone() for p in params]
        cnt_tr = torch.tensor(np.maximum(train.sum(axis=0), 1), dtype=torch.float32)
        history: list[float] = []
        va_t = torch.tensor(rows_va)
        cnt_va = Wva[va_t].sum(dim=0).clamp(min=1.0)
        bufs = [torch.empty(G, bs, H) for _ in range(nl)]                     # reused every step
        scratch = [torch.empty(G, bs, H) for _ in range(2)]
        coef = ((2.0 * len(rows_tr) / bs) / cnt_tr)[:, None, :]                # (G, 1, o)

        def validation_mse() -> np.ndarray:
            """Mean squared normalised error (G, o) on the validation rows, in blocks of the batch size."""
            acc = torch.zeros(G, o)
            for b0 in range(0, len(rows_va), bs):
                idx = va_t[b0:b0 + bs]
                out = forward(Xn[idx])[0]
                acc += (((out - Yn[idx].permute(1, 0, 2)) ** 2) * Wva[idx].permute(1, 0, 2)).sum(dim=1)
            return (acc / cnt_va).numpy()

        epochs_run = 0
        with torch.no_grad():
            for ep in range(settings.epochs):
                perm = torch.tensor(rng.permutation(rows_tr)[:n_batches * bs])
                Xe, Ye, We = Xn[perm], Yn[perm], Wtr[perm]                      # one gather per epoch
                for b in range(n_batches):
                    sl = slice(b * bs, (b + 1) * bs)
                    out, hs, pre = forward(Xe[sl], bufs, keep=True)
                    # loss: per output the mean squared error over its own samples, scaled to the batch
                    # share of its sample count; r = d loss / d out
                    r = out.sub_(Ye[sl].permute(1, 0, 2)).mul_(We[sl].permute(1, 0, 2)).mul_(coef)
                    for p, g in zip(params, backward(r, hs, pre, scratch), strict=True):
                        p.grad = g
                    opt.step()
                    sched.step()
                epochs_run = ep + 1
                if (ep + 1) % settings.eval_every == 0 or ep + 1 == settings.epochs:
                    ev = validation_mse()
                    score = ev.sum(axis=1)
                    history.append(float(score.mean()))
                    improved = score < best * (1.0 - 1e-4)
                    if improved.any():
                        gi = torch.tensor(np.flatnonzero(improved))
                        for bp, p in zip(best_params, params, strict=True):
                            bp[gi] = p.detach()[gi]
                        best[improved] = score[improved]
                        best_epoch[improved] = ep + 1
                    if progress is not None:
                        progress(epochs_run / settings.epochs)
                    if np.all(ep + 1 - best_epoch >= settings.patience):
                        break
        with torch.no_grad():
            for bp, p in zip(best_params, params, strict=True):
                p.copy_(bp)
            ev = validation_mse()
        val_rmse = np.sqrt(ev) * sy
        # export: fold the input normalisation into layer 0 and the output scaling into the last layer
        P = [p.detach().double().numpy() for p in params]
        W0n = P[0] * fm[:, :, None]                                            # (G, nf, H)
        W0e = W0n / sx[None, :, None]
        b0e = P[1][:, 0, :] - np.einsum("f,gfh->gh", mx / sx, W0n)
        weights = [np.ascontiguousarray(np.transpose(W0e, (1, 0, 2)))]          # (nf, G, H)
        biases = [b0e]
        for k in range(1, nl):
            weights.append(P[2 * k])
            biases.append(P[2 * k + 1][:, 0, :])
        weights.append(P[-2] * sy[:, None, :])
        biases.append(P[-1][:, 0, :] * sy + my)
    finally:
        torch.set_num_threads(old_threads)
    return MLPTrainResult(weights, biases, val_rmse, best_epoch, epochs_run, time.perf_counter() - t0,
                          history)
