"""The PPO update of one iteration as one device-side function, captured as one CUDA graph on CUDA.

:class:`PPOUpdate` runs all ``epochs × num_minibatches`` gradient steps of an iteration without a
single host read: mini-batches are gathered from the flat batch by a permutation tensor, the
KL-adaptive learning rate lives in a device tensor (rsl_rl's rule, :func:`adapt_learning_rate`),
Adam is the fused kernel reading that tensor, and the metrics are summed on the device and read once
per iteration by the caller. On CUDA the whole function is recorded once with tensordict's
``CudaGraphModule`` and replayed every iteration (one launch for ~20 mini-batch steps instead of
thousands of kernel launches and ~160 host synchronisations); elsewhere it runs as is.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import ClipPPOLoss

from ..utils.capture import GCSafeCudaGraphModule

__all__ = ["GraphSafeClipPPOLoss", "PPOUpdate", "adapt_learning_rate", "analytic_kl"]

METRICS = ("loss_objective", "loss_critic", "loss_entropy", "kl_approx", "clip_fraction", "entropy", "kl")
"""Per-mini-batch scalars averaged over an iteration (``kl``, last, is the analytic KL of the rate rule)."""

LR_MIN, LR_MAX, LR_FACTOR = 1e-5, 1e-2, 1.5
"""Bounds and step factor of the KL-adaptive learning rate (rsl_rl's values)."""


class GraphSafeClipPPOLoss(ClipPPOLoss):
    """TorchRL's ``ClipPPOLoss`` with the Gaussian's analytic entropy taken as it is.

    The library checks ``entropy.isfinite().all()`` on the host after every entropy (to fall back to a
    Monte-Carlo estimate), a synchronisation that a CUDA graph cannot record; a diagonal Gaussian's
    entropy ``Σ log σ + d/2 · log(2πe)`` is finite for every finite scale, so the check is dropped.
    """

    def _get_entropy(self, dist, adv_shape):
        return dist.entropy().unsqueeze(-1)


def adapt_learning_rate(lr: torch.Tensor, kl: torch.Tensor, desired_kl: float) -> None:
    """rsl_rl's KL rule on the device, in place: ``lr / 1.5`` (≥ 1e-5) if ``kl > 2 desired_kl``,
    ``lr · 1.5`` (≤ 1e-2) if ``kl < desired_kl / 2``, else unchanged.

    Args:
        lr: 0-dim float64 tensor (float64, so that every value equals the host rule's Python float).
        kl: 0-dim mini-batch KL (any float dtype; compared in float64).
        desired_kl: Target KL.
    """
    kl = kl.to(torch.float64)
    down = torch.clamp(lr / LR_FACTOR, min=LR_MIN)
    up = torch.clamp(lr * LR_FACTOR, max=LR_MAX)
    lr.copy_(torch.where(kl > 2.0 * desired_kl, down, torch.where(kl < 0.5 * desired_kl, up, lr)))


def analytic_kl(actor, sample: TensorDictBase, in_keys: list) -> torch.Tensor:
    """``KL(old ‖ new)`` of the diagonal Gaussians, summed over action dims and averaged over ``sample``:
    the collecting policy's ``loc``/``scale`` (stored in the batch) against the current actor's."""
    dist = actor.get_dist(sample.select(*in_keys).clone())
    old = torch.distributions.Normal(sample["loc"], sample["scale"])
    new = torch.distributions.Normal(dist.base_dist.loc, dist.base_dist.scale)
    return torch.distributions.kl_divergence(old, new).sum(-1).mean()


class PPOUpdate:
    """All gradient steps of one PPO iteration, as one function of device tensors.

    Args:
        loss: The ``ClipPPOLoss``.
        actor: Its ``ProbabilisticActor`` (for the analytic KL).
        optim: Optimizer from :func:`~wlocomotion.training.optim.make_adam`.
        lr: 0-dim float64 device tensor holding the learning rate (updated in place).
        epochs: Passes over the batch.
        num_minibatches: Mini-batches per pass.
        desired_kl: Target KL of the rate rule.
        max_grad_norm: Gradient-norm clip.
        critic_only: Update only the critic and keep the rate (the critic warm-up).
        all_reduce_grads: Optional ``f(params)`` averaging gradients over data-parallel ranks.
        all_reduce_mean: Optional ``f(tensor) -> tensor`` averaging a tensor over ranks (the KL).
        capture: Record the function as a CUDA graph (CUDA only).
        compile: Run each mini-batch's loss and KL (and so their backward) through ``torch.compile``, which
            fuses their elementwise kernels; the first calls compile (before the graph is recorded).
    """

    def __init__(
        self,
        loss,
        actor,
        optim,
        lr: torch.Tensor,
        *,
        epochs: int,
        num_minibatches: int,
        desired_kl: float,
        max_grad_norm: float,
        critic_only: bool = False,
        all_reduce_grads=None,
        all_reduce_mean=None,
        capture: bool = True,
        compile: bool = False,
    ):
        self.loss, self.actor, self.optim, self.lr = loss, actor, optim, lr
        self.epochs, self.num_minibatches = int(epochs), int(num_minibatches)
        self.desired_kl, self.max_grad_norm, self.critic_only = float(desired_kl), float(max_grad_norm), critic_only
        self.all_reduce_grads, self.all_reduce_mean = all_reduce_grads, all_reduce_mean
        self.params = list(loss.parameters())
        self.actor_in_keys = list(actor.module[0].in_keys)
        self.captured = bool(capture) and lr.device.type == "cuda"
        """Whether calls replay a CUDA graph (the first call runs eagerly, the second records)."""
        self.compiled = bool(compile)
        """Whether the mini-batch forward (:meth:`_losses`) runs ``torch.compile``'d (its backward too)."""
        self._forward = torch.compile(self._losses, dynamic=False) if self.compiled else self._losses
        self._fn = GCSafeCudaGraphModule(self._run, warmup=2, device=lr.device) if self.captured else self._run

    def permutations(self, n: int, device) -> torch.Tensor:
        """``(epochs, n)`` one ``torch.randperm(n)`` per epoch, drawn in the eager loop's order."""
        return torch.stack([torch.randperm(n, device=device) for _ in range(self.epochs)])

    def __call__(self, flat: TensorDictBase, perms: torch.Tensor) -> TensorDictBase:
        """Run the update on ``flat`` ``(n,)`` (the batch after GAE) with mini-batch indices ``perms``
        ``(epochs, n)``; returns the iteration's mean of every :data:`METRICS` entry (device tensors)."""
        if not self.captured:
            return self._fn(flat, perms)
        try:
            return self._fn(flat, perms)
        except RuntimeError as e:  # e.g. an operation that synchronises with the host inside the capture
            raise RuntimeError(
                f"recording the PPO update as a CUDA graph failed ({e}); run with cuda_graphs=False "
                "(--cuda-graphs false) to use the uncaptured fast path"
            ) from e

    def _losses(self, sample: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The mini-batch's loss to minimise, the analytic KL (0-dim) and the other :data:`METRICS` (in
        their order, ``kl`` left out: it is last): the forward part of a gradient step, compiled with ``compile``."""
        out = self.loss(sample)
        with torch.no_grad():
            kl = analytic_kl(self.actor, sample, self.actor_in_keys)
        if self.critic_only:
            total = out["loss_critic"]
        else:
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
        values = torch.stack([out[k].detach().float().reshape(()) for k in METRICS[:-1]])
        return total, kl, values

    def _run(self, flat: TensorDictBase, perms: torch.Tensor) -> TensorDictBase:
        n = flat.shape[0]
        mb = n // self.num_minibatches
        sums = None
        for e in range(self.epochs):
            for i in range(self.num_minibatches):
                sample = flat[perms[e, i * mb : (i + 1) * mb]]
                total, kl, values = self._forward(sample)
                if self.all_reduce_mean is not None:
                    kl = self.all_reduce_mean(kl)  # one learning rate on every rank
                self.optim.zero_grad(set_to_none=True)
                total.backward()
                if self.all_reduce_grads is not None:
                    self.all_reduce_grads(self.params)
                torch.nn.utils.clip_grad_norm_(self.params, self.max_grad_norm, foreach=True)
                self.optim.step()
                if not self.critic_only:
                    adapt_learning_rate(self.lr, kl, self.desired_kl)
                for group in self.optim.param_groups:
                    group["lr"].copy_(self.lr)
                values = torch.cat([values, kl.float().reshape(1)])
                sums = values if sums is None else sums + values
        mean = sums / (self.epochs * self.num_minibatches)
        return TensorDict({k: mean[j] for j, k in enumerate(METRICS)}, batch_size=[])
