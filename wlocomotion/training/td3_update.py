"""TD3 gradient steps in chunks, each chunk one device-side function, captured as a CUDA graph on CUDA.

A chunk of ``k`` updates (``k`` a multiple of the policy delay) samples ``k`` mini-batches from the
replay storage by index on the device, steps the twin critics ``k`` times and the actor and the target
networks ``k / policy_delay`` times, and sums the losses on the device: no host read, no Python per
update once recorded. With ``compile`` each update's critic and actor objectives (and so their backward)
run through ``torch.compile``, which fuses their elementwise kernels and drops the loss module's
logging outputs: on CUDA a recorded update is bound by the number of kernels it launches.

TorchRL's ``ReplayBuffer`` still owns the storage and its writes; the sampler here reads the storage's
preallocated tensors directly, because an index drawn inside a CUDA graph must address the whole
capacity (``ReplayBuffer.sample`` slices the filled part on the host, which fixes the slice at capture
time).
"""

from __future__ import annotations

import functools

import torch
from tensordict import TensorDict, TensorDictBase

from ..utils.capture import GCSafeCudaGraphModule
from .optim import gradient_step

__all__ = ["TD3Update", "actor_objective", "critic_objective", "uniform_indices"]


def uniform_indices(size: torch.Tensor, batch_size: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """``(batch_size,)`` int64 indices drawn uniformly with replacement from ``[0, size)``, with
    ``size`` a 0-dim device tensor (the filled length of the buffer): ``floor(u · size)``, ``u ~ U[0, 1)``.
    The same distribution as TorchRL's ``RandomSampler`` (``torch.randint(0, len, ...)``)."""
    u = torch.rand(batch_size, device=size.device, generator=generator, dtype=torch.float64)
    return (u * size).long().clamp_(max=size - 1)


def critic_objective(loss, sample: TensorDictBase) -> torch.Tensor:
    """The twin critics' TD loss of TorchRL's ``TD3Loss`` ``loss`` on ``sample`` (0-dim)."""
    return loss.value_loss(sample)[0]


def actor_objective(loss, sample: TensorDictBase, penalty=None, q_weight=None) -> torch.Tensor:
    """The actor's loss of ``loss`` on ``sample`` (0-dim), plus ``penalty(sample)`` where given (the
    pre-activation penalty and the prior anchor's behaviour term, from one actor forward). With ``q_weight = α``
    the Q term is TD3+BC's normalised one, ``α · loss / mean|Q|`` with mean|Q| held out of the gradient
    (Fujimoto and Gu 2021, "A Minimalist Approach to Offline Reinforcement Learning")."""
    a_loss, meta = loss.actor_loss(sample)
    if q_weight is not None:
        q_scale = meta["state_action_value_actor"][0].abs().mean().clamp_min(1e-6)  # detached by TorchRL
        a_loss = q_weight * a_loss / q_scale
    return a_loss if penalty is None else a_loss + penalty(sample)


class TD3Update:
    """TD3 updates in chunks of ``chunk``, each one function of the replay storage (module docstring).

    Args:
        loss: TorchRL's ``TD3Loss``.
        target_update: Its ``SoftUpdate``.
        optim_critic: Optimizer of the twin critics (capturable on CUDA).
        optim_actor: Optimizer of the actor (capturable on CUDA).
        storage: The replay storage's ``TensorDict`` of full capacity ``(capacity,)``.
        batch_size: Transitions per mini-batch.
        chunk: Critic updates per call (a multiple of ``policy_delay``).
        policy_delay: Critic updates per actor and target update.
        actor_penalty: Optional ``f(sample) -> tensor`` added to the actor loss (:func:`actor_objective`).
        actor_q_weight: Optional α of :func:`actor_objective`'s normalised Q term (the prior anchor).
        all_reduce_grads: Optional ``f(params)`` averaging gradients over data-parallel ranks.
        capture: Record the function as a CUDA graph (CUDA only).
        compile: Run the critic and actor objectives through ``torch.compile`` (module docstring); the
            first calls compile, before the graph is recorded.
    """

    def __init__(
        self,
        loss,
        target_update,
        optim_critic,
        optim_actor,
        storage: TensorDictBase,
        *,
        batch_size: int,
        chunk: int,
        policy_delay: int,
        actor_penalty=None,
        actor_q_weight=None,
        all_reduce_grads=None,
        capture: bool = True,
        compile: bool = False,
    ):
        if chunk <= 0 or chunk % policy_delay:
            raise ValueError(f"chunk={chunk} must be a positive multiple of policy_delay={policy_delay}")
        self.loss, self.target_update = loss, target_update
        self.optim_critic, self.optim_actor, self.storage = optim_critic, optim_actor, storage
        self.batch_size, self.chunk, self.policy_delay = int(batch_size), int(chunk), int(policy_delay)
        self.all_reduce_grads = all_reduce_grads
        self.critic_params = [p for g in optim_critic.param_groups for p in g["params"]]
        self.actor_params = [p for g in optim_actor.param_groups for p in g["params"]]
        self.captured = bool(capture) and storage.device is not None and storage.device.type == "cuda"
        """Whether calls replay a CUDA graph (the first call runs eagerly, the second records)."""
        self.compiled = bool(compile)
        """Whether the critic and actor objectives run ``torch.compile``'d (their backward too)."""
        q_fn = functools.partial(critic_objective, loss)
        a_fn = functools.partial(actor_objective, loss, penalty=actor_penalty, q_weight=actor_q_weight)
        self._critic_objective = torch.compile(q_fn, dynamic=False) if compile else q_fn
        self._actor_objective = torch.compile(a_fn, dynamic=False) if compile else a_fn
        dev = storage.device
        self._fn = GCSafeCudaGraphModule(self._run, warmup=2, device=dev) if self.captured else None
        self._fn_critic = GCSafeCudaGraphModule(self._run_critic, warmup=2, device=dev) if self.captured else None
        """The recorded chunk and the critic-only one (a burn-in before the actor's first update), on CUDA."""

    def __call__(
        self, size: torch.Tensor, count: int | None = None, start: int = 0, actor: bool = True
    ) -> TensorDictBase:
        """Run ``count`` updates (default ``chunk``) sampling from the first ``size`` (0-dim device tensor)
        transitions; returns the summed ``loss_qvalue`` and ``loss_actor``.

        ``start`` is the number of updates done before (the actor steps after every ``policy_delay``-th
        critic update in all). A whole chunk starting on a multiple of ``policy_delay`` replays the
        graph; other counts run the same function eagerly (a batch's remainder, a realignment). With
        ``actor`` False only the critics step (and the targets on the actor's schedule): a burn-in."""
        if not (count is None or (count == self.chunk and start % self.policy_delay == 0)):
            return self._run(size, count, start, actor)
        if not self.captured:
            return self._run(size, actor=actor)
        try:
            return self._fn(size) if actor else self._fn_critic(size)
        except RuntimeError as e:  # e.g. an operation that synchronises with the host inside the capture
            raise RuntimeError(
                f"recording the TD3 updates as a CUDA graph failed ({e}); run with cuda_graphs=False "
                "(--cuda-graphs false) to use the uncaptured fast path"
            ) from e

    def _run_critic(self, size: torch.Tensor) -> TensorDictBase:
        return self._run(size, actor=False)

    def _run(self, size: torch.Tensor, count: int | None = None, start: int = 0, actor: bool = True) -> TensorDictBase:
        q_sum = torch.zeros((), device=size.device)
        a_sum = torch.zeros((), device=size.device)
        for j in range(self.chunk if count is None else count):
            sample = self.storage[uniform_indices(size, self.batch_size)]
            q_loss = self._critic_objective(sample)
            gradient_step(self.optim_critic, q_loss, self.critic_params, self.all_reduce_grads)
            q_sum = q_sum + q_loss.detach()
            if (start + j + 1) % self.policy_delay == 0:
                if actor:  # not during a burn-in
                    a_loss = self._actor_objective(sample)
                    gradient_step(self.optim_actor, a_loss, self.actor_params, self.all_reduce_grads)
                    a_sum = a_sum + a_loss.detach()
                self.target_update.step()
        return TensorDict({"loss_qvalue": q_sum, "loss_actor": a_sum}, batch_size=[])
