"""TD3 for batched envs on TorchRL's ``Collector``, ``TD3Loss``, ``SoftUpdate`` and a replay buffer.

Defaults are the thesis' Table 2 (docs/design.md): mini-batch 256, γ 0.9995, τ 0.005,
target-policy noise 0.2 clipped at 0.1, actor (and target) update every 2 critic updates, actor
and critic 600-400 ReLU with a tanh actor output, Adam at 1e-4, a replay buffer of 1,000,000
transitions. Collection runs all envs at once: each batch is ``num_envs × steps_per_env``
transitions, followed by ``updates_per_step ×`` that many gradient steps (the thesis' one update
per step is ``updates_per_step = 1``; batched worlds make cheaper ratios worthwhile). The first
``init_random_steps`` transitions use uniform random actions; afterwards the actor acts with
Gaussian exploration noise (σ = ``exploration_noise``).

By default the updates run in chunks of ``updates_per_graph``, each one device-side function
(:class:`~.td3_update.TD3Update`: sampling by index on the device, fused Adam, losses summed on the
device) replayed as a CUDA graph on CUDA; ``fast_update=False`` selects the eager loop of one
``ReplayBuffer.sample`` and one Python-driven update at a time (the reference path of the benchmarks).

Episode returns are tracked per env from the collected rewards and done flags (an episode's return
is logged when it ends), so the reward / moving-average curves match the thesis' Figures 20–22.
"""

from __future__ import annotations

import json
import math
import signal
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule
from torchrl.objectives import SoftUpdate, TD3Loss
from tqdm import tqdm

from ..envs.config_checks import check_fields
from ..envs.locomotion import prepare_env_step
from ..modules.heading import HeadingHold
from ..modules.td3 import action_mask, make_td3_actor, make_td3_critic
from . import distributed as ddp
from .checkpoint import Checkpointing
from .interrupts import sigterm_as_interrupt
from .logging import make_logger
from .optim import gradient_step, make_adam
from .td3_update import TD3Update, actor_objective, critic_objective

__all__ = ["TD3Config", "TD3Trainer"]

_KEYS = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"), ("next", "terminated"))


@dataclass
class TD3Config:
    """TD3 hyper-parameters (thesis Table 2 defaults) and run options."""

    total_steps: int = 150_000
    """Env transitions to collect in all (summed over envs)."""
    steps_per_env: int = 8
    """Env steps per env per collected batch."""
    init_random_steps: int = 10_000
    """Transitions collected with uniform random actions before the actor acts."""
    updates_per_step: float = 0.25
    """Gradient (critic) updates per collected transition."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity (Table: 1,000,000 transitions)."""
    batch_size: int = 256
    """Mini-batch size (Table 2)."""
    gamma: float = 0.9995
    """Discount factor (Table 2)."""
    tau: float = 0.005
    """Polyak averaging of the target networks (Table 2)."""
    policy_noise: float = 0.2
    """Std of the target-policy smoothing noise (Table 2)."""
    noise_clip: float = 0.1
    """Clip of the target-policy noise (Table 2)."""
    policy_delay: int = 2
    """Critic updates per actor (and target) update (Table 2)."""
    critic_warmup: int = 0
    """Critic updates before the actor's first update (the target networks follow on the actor's schedule).
    With a ``prior`` the untrained actor already walks well, and an actor that follows the gradient of a
    critic not yet fitted to that walk moves away from it; residual policy learning trains the critic
    alone for a burn-in period for this reason (Silver et al. 2018). 0: the actor steps from the first
    update (TD3)."""
    exploration_noise: float = 0.1
    """Std of the exploration noise added to the actor's action while collecting (for ``"ou"``: its
    stationary std)."""
    exploration: str = "gaussian"
    """``"gaussian"``: white noise, independent at every step (TD3's default). ``"ou"``: TorchRL's
    Ornstein-Uhlenbeck noise (DDPG's), correlated over ~1/``ou_theta`` control steps. Through a
    trajectory generator, an action only shows its effect when held for a stride: with white noise
    the step length is uncorrelated with progress (measured: docs/results/spotdog.md)."""
    exploration_dims: tuple[int, ...] = ()
    """With ``"ou"``: the action dimensions that get exploration noise (empty: all, or ``action_dims``).
    SpotDog's 0 1 2 3 are the four step lengths l; on flat ground only they can raise the reward
    (docs/results/spotdog.md)."""
    action_dims: tuple[int, ...] = ()
    """The action dimensions the actor controls (empty: all). The others stay at 0 (the trajectory
    generator's nominal ellipse) and the critic does not see them. Needs ``"ou"`` exploration (noise only
    on these). E.g. 0 1 2 3: only SpotDog's step lengths, for flat ground, where the x/z shifts have
    nothing to correct and, left free, end at the ends of their range (docs/results/spotdog.md) — a
    departure from the thesis' 12-dim action, off by default."""
    preactivation_penalty: float = 0.0
    """Weight λ of ``λ · mean(u²)`` added to the actor loss, ``u`` the actor's output before its tanh.
    Without it the actors of the SpotDog runs ended saturated, ``|u| ≫ 1`` in most dimensions (a
    constant ±1 action whose tanh gradient vanishes, so the critic can no longer move it; measured in
    docs/results/spotdog.md). Not in the thesis; 0 turns it off."""
    prior_anchor: float = 0.0
    """α of TD3+BC's actor loss with the prior as the behaviour policy: the actor minimises
    ``−α · Q / mean|Q| + mean(c²)``, ``c`` its correction (the tanh output, 0 at the prior or, without a
    prior, the nominal gait), so that α sets how far Q may pull the actor from its prior whatever the scale
    of Q (Fujimoto and Gu 2021 use 2.5). Without it, in an H100 run on the hill course, the first actor
    updates after the critic burn-in took the trainer's check from 5.27 to 3.28 reward per step; with α = 2.5 a
    CPU run on that course learned the first correction that beats its prior (docs/results/spotdog.md). 0: off
    (TD3's actor loss)."""
    ou_theta: float = 0.04
    """Mean reversion of the OU noise per control step (0.04: ~25 steps, one 2 Hz stride at 50 Hz)."""
    actor_hidden: tuple[int, ...] = (600, 400)
    """Actor hidden layers (Table 2)."""
    critic_hidden: tuple[int, ...] = (600, 400)
    """Critic hidden layers (Table 2)."""
    actor_output_init: float = 0.01
    """Scale of the actor's initial output-layer weights (bias zeroed), so that the untrained actor
    outputs ≈ 0 — the trajectory generator's nominal gait — and exploration starts around it; 0 ≤ x
    ≤ 1, or a negative value for PyTorch's default initialisation (the thesis does not say which it
    used). With the default initialisation the untrained actor is a random constant action (some legs
    stepping backwards), which the critic's early, still meaningless gradients then push around."""
    prior: Literal["none", "heading_hold"] = "none"
    """``"heading_hold"``: the actor learns a correction of :class:`~wlocomotion.modules.heading.HeadingHold`
    (the step length ``prior_step_length`` steered by the observed yaw with ``prior_gain``), residual
    policy learning; the exported actor contains the prior. ``"none"``: the actor's action is its own
    (the thesis). Not in the thesis: the heading hold is the feedback a learned policy should at least
    match (docs/results/spotdog.md)."""
    prior_step_length: float = 0.9
    """a_l of the heading-hold prior, in [−1, 1] (below 1 leaves it room to turn both ways)."""
    prior_gain: float = 8.0
    """Gain of the heading-hold prior [1/rad], ≥ 0."""
    obs_scale: float = 10.0
    """Actor and critic multiply the observation by this first (a fixed input normalisation, inside
    the exported actor). SpotDog's observation is angles in radians, ~0.01–0.2; unscaled, next to
    actions in [−1, 1] and biases of ±1/√fan_in, it barely moves the first layer, and the networks
    learn a near-constant action that saturates the tanh (measured: docs/results/spotdog.md)."""
    learning_rate: float = 1e-4
    """Adam learning rate of actor and critic (Table 2)."""
    reward_scale: float = 0.02
    """Rewards are multiplied by this in the replay buffer (not in the logs). With γ = 0.9995 and
    per-step rewards of ~4, unscaled Q-values reach ~8000, which a critic at Adam 1e-4 needs very
    many steps to fit; scaling changes no optimum. (The thesis does not say what it did.)"""
    save_interval: int = 100
    """Write a checkpoint every this many batches (and at the end)."""
    save_replay: bool = False
    """Also write the replay buffer (TorchRL's ``ReplayBuffer.dumps``, memory-mapped, into
    ``run_dir/replay/``) with the final checkpoint, so that a resumed run learns from the same data
    instead of refilling the buffer (needed where a run is split over calls of limited length)."""
    eval_interval: int = 0
    """Evaluate the deterministic actor every this many batches once learning has started (0: never;
    needs an ``eval_fn``). The best evaluated actor is kept (:attr:`TD3Trainer.best`): TD3's actor is
    known to oscillate, and keeping the best evaluated policy is the field's usual remedy (SB3's
    ``EvalCallback``, the TD3 paper's evaluation protocol)."""
    time_limit_min: float = 0.0
    """Stop after this many minutes in this call (0: no limit); a checkpoint is written."""
    fast_update: bool = True
    """Run the updates in chunks of ``updates_per_graph`` as device-side functions (sampling by index on
    the device, fused Adam, losses read once per batch). False: one ``ReplayBuffer.sample`` and one
    eager update at a time (the reference path)."""
    updates_per_graph: int = 32
    """Updates per recorded chunk with ``fast_update`` (a multiple of ``policy_delay``); a batch's
    updates run as whole chunks, the rest with the same function unrecorded."""
    compile_update: bool = False
    """With ``fast_update``: ``torch.compile`` each update's critic and actor objectives (and with them
    their backward), fusing their elementwise kernels; a recorded update on CUDA is bound by its kernel
    launches. The first chunk of each kind (burn-in, full) compiles (tens of seconds, less with a warm
    inductor cache)."""
    cuda_graphs: bool = True
    """With ``fast_update`` on CUDA: record each chunk as a CUDA graph and replay it. Ignored on the CPU
    and in data-parallel runs."""
    seed: int = 0
    """Seed of torch and of the env."""


class TD3Trainer(Checkpointing):
    """Train a deterministic tanh policy with TD3 on a batched TorchRL env (``"observation"`` → ``"action"``).

    Args:
        env: Batched env (``batch_size=[num_envs]``) with an ``"observation"`` entry and actions in [−1, 1].
        config: Hyper-parameters.
        run_dir: Where the config, metrics CSV, plots and checkpoints go.
        eval_fn: Optional ``f(actor) -> dict`` with at least ``"reward_per_step"`` and ``"falls"``
            (e.g. :func:`~wlocomotion.eval.evaluate.evaluate_slope_walk` on a separate env), called
            every ``config.eval_interval`` batches on rank 0 with the deterministic actor; its results
            are logged as ``eval/<key>``. An actor ranks above another if it has no falls and the other
            has, else by ``reward_per_step``.
        logger: Where the metrics go: ``"csv"``, ``"tensorboard"`` or ``"wandb"``
            (:func:`~wlocomotion.training.logging.make_logger`; experiment ``"td3"``).
    """

    def __init__(self, env, config: TD3Config, run_dir: Path, eval_fn=None, *, logger: str = "csv"):
        check_fields(
            config,
            positive=(
                "total_steps",
                "steps_per_env",
                "buffer_size",
                "batch_size",
                "gamma",
                "policy_delay",
                "save_interval",
                "updates_per_graph",
                "actor_hidden",
                "critic_hidden",
            ),
            non_negative=(
                "learning_rate",
                "init_random_steps",
                "critic_warmup",
                "updates_per_step",
                "tau",
                "policy_noise",
                "noise_clip",
                "exploration_noise",
                "reward_scale",
                "eval_interval",
                "time_limit_min",
                "preactivation_penalty",
                "prior_anchor",
            ),
        )
        if "observation" not in env.observation_spec.keys():
            raise ValueError(
                f"TD3Trainer reads the observation key 'observation'; the env has {list(env.observation_spec.keys())}"
            )
        obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
        if config.prior not in ("none", "heading_hold"):
            raise ValueError(f"prior={config.prior!r}: must be 'none' or 'heading_hold'")
        if config.prior == "heading_hold" and (obs_dim, act_dim) != (11, 12):
            raise ValueError(
                f"prior='heading_hold' needs SpotDogSlopeEnv's 11 observations and 12 actions, got {obs_dim}, {act_dim}"
            )
        self.env, self.cfg, self.run_dir, self.eval_fn = env, config, Path(run_dir), eval_fn
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(config.seed)
        dev = env.device
        controlled = tuple(int(d) for d in config.action_dims)
        prior = HeadingHold(config.prior_step_length, config.prior_gain) if config.prior == "heading_hold" else None
        self.actor = make_td3_actor(
            obs_dim,
            act_dim,
            config.actor_hidden,
            output_init=config.actor_output_init if config.actor_output_init >= 0 else None,
            obs_scale=config.obs_scale,
            action_dims=controlled,
            prior=prior,
        ).to(dev)
        self.critic = make_td3_critic(
            obs_dim, act_dim, config.critic_hidden, obs_scale=config.obs_scale, action_dims=controlled
        ).to(dev)
        dims = tuple(int(d) for d in config.exploration_dims) or controlled
        if dims and config.exploration != "ou":
            name = "exploration_dims" if config.exploration_dims else "action_dims"
            raise ValueError(f"{name}={dims} needs exploration='ou', got {config.exploration!r}")
        noisy = action_mask(act_dim, dims, "exploration_dims")  # validates the indices
        if controlled and not set(dims) <= set(controlled):
            raise ValueError(
                f"exploration_dims={dims} must lie within action_dims={controlled}: noise elsewhere "
                "would reach the env but not the critic"
            )
        if config.exploration == "gaussian":
            noise = AdditiveGaussianModule(
                env.action_spec_unbatched.to(dev),
                sigma_init=float(config.exploration_noise),
                sigma_end=float(config.exploration_noise),
                annealing_num_steps=1,
                device=dev,
            )
        elif config.exploration == "ou":
            if not 0.0 < config.ou_theta < 1.0:
                raise ValueError(f"ou_theta={config.ou_theta} must lie in (0, 1)")
            theta = float(config.ou_theta)  # with dt = 1: stationary std = sigma / sqrt(2 theta - theta^2)
            sigma = float(config.exploration_noise) * math.sqrt(2 * theta - theta**2)
            if dims:  # TorchRL's OU noise takes a per-dimension sigma; zero leaves a dimension noise-free
                sigma = noisy.to(dev) * sigma
            noise = OrnsteinUhlenbeckProcessModule(
                env.action_spec_unbatched.to(dev),
                eps_init=1.0,
                eps_end=1.0,
                annealing_num_steps=1,
                theta=theta,
                sigma=sigma,
                dt=1.0,
                device=dev,
            )
        else:
            raise ValueError(f"exploration={config.exploration!r}: expected 'gaussian' or 'ou'")
        self.explore = TensorDictSequential(self.actor, noise)
        self.loss = TD3Loss(
            self.actor,
            self.critic,
            action_spec=env.action_spec_unbatched.to(dev),
            num_qvalue_nets=2,
            policy_noise=config.policy_noise,
            noise_clip=config.noise_clip,
            loss_function="l2",
            delay_actor=True,
            delay_qvalue=True,
        )
        self.loss.make_value_estimator(gamma=config.gamma)
        self.target_update = SoftUpdate(self.loss, tau=config.tau)
        ddp.broadcast_module(self.loss)  # data-parallel: every rank starts from rank 0's networks and targets
        torch.manual_seed(config.seed + 1000 * ddp.rank())  # each rank its own exploration noise and sampling
        self._actor_params = list(self.loss.actor_network_params.flatten_keys().values())
        self._critic_params = list(self.loss.qvalue_network_params.flatten_keys().values())
        regularised = config.preactivation_penalty > 0 or config.prior_anchor > 0
        self._penalty = self._actor_regulariser if regularised else None
        """The actor loss's added terms ``f(sample)`` (pre-activation penalty, anchor), or None where both are off."""
        self._q_weight = config.prior_anchor if config.prior_anchor > 0 else None
        """α of the actor loss's normalised Q term (the prior anchor), or None where α is 0."""
        self.fast = bool(config.fast_update)
        if self.fast:
            if config.updates_per_graph <= 0 or config.updates_per_graph % config.policy_delay:
                raise ValueError(
                    f"updates_per_graph={config.updates_per_graph} must be a positive multiple of "
                    f"policy_delay={config.policy_delay}"
                )
            self.optim_actor = make_adam(self._actor_params, config.learning_rate, dev)
            self.optim_critic = make_adam(self._critic_params, config.learning_rate, dev)
        else:
            self.optim_actor = torch.optim.Adam(self._actor_params, lr=config.learning_rate)
            self.optim_critic = torch.optim.Adam(self._critic_params, lr=config.learning_rate)
        self._chunk: TD3Update | None = None
        self._size = torch.zeros((), dtype=torch.long, device=dev)
        self.buffer = ReplayBuffer(
            storage=LazyTensorStorage(config.buffer_size, device=dev), batch_size=config.batch_size
        )
        self.env_steps = self.updates = self.batches = 0
        self.history: list[dict] = []
        self.env_compile_s = 0.0
        """Seconds the last :meth:`train` spent compiling and recording the env step before its clock started."""
        self.episodes: list[dict] = []  # {"env_steps", "return", "length"} of every finished episode
        self._ep_return = torch.zeros(env.num_envs, device=dev)
        self._ep_length = torch.zeros(env.num_envs, dtype=torch.long, device=dev)
        self._update_credit = 0.0
        self.best: dict | None = None
        """``{"env_steps", "updates", "eval", "actor"}`` of the best evaluated actor (its state dict), or None."""
        self.is_main = ddp.rank() == 0
        """Only rank 0 logs, draws the progress bar and writes files (data-parallel runs)."""
        self.logger = make_logger(logger, "td3", self.run_dir, config=asdict(config)) if self.is_main else None
        if self.is_main:
            (self.run_dir / "config.json").write_text(json.dumps(asdict(config), indent=2, default=str))

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "loss": self.loss.state_dict(),
            "optim_actor": self.optim_actor.state_dict(),
            "optim_critic": self.optim_critic.state_dict(),
            "env_steps": self.env_steps,
            "updates": self.updates,
            "batches": self.batches,
            "history": self.history,
            "episodes": self.episodes,
            "config": asdict(self.cfg),
            "best": self.best,
        }

    def save(self, path: Path | None = None, *, replay: bool = False) -> Path:
        """Write the checkpoint (see ``Checkpointing.save``); with ``replay`` also the replay buffer."""
        path = super().save(path)
        if replay and self.is_main and len(self.buffer):
            self.buffer.dumps(self.run_dir / "replay")
        return path

    def load(self, path: Path) -> None:
        """Resume from :meth:`save`'s checkpoint, with the replay buffer if one was saved next to it
        (``replay/``, see ``TD3Config.save_replay``); otherwise the buffer refills from fresh collection."""
        replay = Path(path).parent / "replay"
        if replay.is_dir():
            self.buffer.loads(replay)
        ckpt = self.load_networks(path)
        self.optim_actor.load_state_dict(ckpt["optim_actor"])
        self.optim_critic.load_state_dict(ckpt["optim_critic"])
        self.env_steps, self.updates, self.batches = ckpt["env_steps"], ckpt["updates"], ckpt["batches"]
        self.history, self.episodes = ckpt["history"], ckpt["episodes"]
        self.best = ckpt.get("best")

    def load_networks(self, path: Path) -> dict:
        """Warm start (a curriculum): take actor, critics and their targets from another run's checkpoint,
        but none of its optimiser state, counters, episodes, best actor or replay buffer. Returns the
        loaded checkpoint (:meth:`load` takes the rest from it).

        Raises:
            ValueError: If the checkpoint's networks have other sizes than this trainer's.
        """
        ckpt = torch.load(path, map_location=self.env.device, weights_only=False)
        # the action masks come from this trainer's config (action_dims), not from the checkpoint, whose
        # run may have controlled other dimensions (or predate the masks)
        state = {k: v for k, v in ckpt["loss"].items() if not k.endswith("action_mask")}
        state.update({k: v for k, v in self.loss.state_dict().items() if k.endswith("action_mask")})
        try:
            self.loss.load_state_dict(state)
        except RuntimeError as e:
            raise ValueError(f"{path}: its networks do not fit this trainer ({str(e).splitlines()[0]})") from None
        return ckpt

    # ------------------------------------------------------------------ training
    def _track_episodes(self, batch) -> None:
        reward, done = batch["next", "reward"][..., 0], batch["next", "done"][..., 0]  # (N, T)
        for t in range(reward.shape[1]):
            self._ep_return += reward[:, t]
            self._ep_length += 1
            ended = done[:, t]
            if bool(ended.any()):
                for r, n in zip(self._ep_return[ended].tolist(), self._ep_length[ended].tolist()):
                    self.episodes.append({"env_steps": self.env_steps, "return": r, "length": n})
                self._ep_return.masked_fill_(ended, 0.0)
                self._ep_length.masked_fill_(ended, 0)

    @property
    def captured(self) -> bool:
        """Whether the update chunks are replayed as CUDA graphs."""
        return self.fast and self.cfg.cuda_graphs and self.env.device.type == "cuda" and not ddp.is_distributed()

    def _actor_regulariser(self, sample) -> torch.Tensor:
        """``λ · mean(u²) + mean(tanh(u)²)``, each term where its weight is on, from one forward of ``u``
        (the actor's pre-activation): the pre-activation penalty and the prior anchor's behaviour term."""
        u = self.policy_module().pre_activation(sample["observation"])
        terms = [torch.tanh(u).square().mean()] if self.cfg.prior_anchor > 0 else []
        if self.cfg.preactivation_penalty > 0:
            terms.append(self.cfg.preactivation_penalty * u.square().mean())
        return sum(terms)

    def _update(self) -> dict[str, float]:
        cfg = self.cfg
        self._update_credit += cfg.updates_per_step * self.env.num_envs * cfg.steps_per_env
        n = int(self._update_credit)
        self._update_credit -= n
        return self._update_fast(n) if self.fast else self._update_eager(n)

    def _update_fast(self, n: int) -> dict[str, float]:
        cfg = self.cfg
        if self._chunk is None:
            distributed = ddp.is_distributed()
            self._chunk = TD3Update(
                self.loss,
                self.target_update,
                self.optim_critic,
                self.optim_actor,
                self.buffer.storage._storage,  # the preallocated (capacity,) tensors that TorchRL's storage writes
                batch_size=cfg.batch_size,
                chunk=cfg.updates_per_graph,
                policy_delay=cfg.policy_delay,
                actor_penalty=self._penalty,
                actor_q_weight=self._q_weight,
                all_reduce_grads=ddp.all_reduce_grads if distributed else None,
                capture=self.captured,
                compile=cfg.compile_update,
            )
        self._size.fill_(len(self.buffer))
        q_sum = torch.zeros((), device=self.env.device)
        a_sum = torch.zeros((), device=self.env.device)
        start, actor_updates = self.updates, 0
        burn_in = min(n, max(0, cfg.critic_warmup - start))
        for phase, actor in ((burn_in, False), (n - burn_in, True)):
            # eager until the count is a multiple of the policy delay, then whole (graph) chunks, then the rest
            head = min(phase, (-start) % cfg.policy_delay)
            chunks, tail = divmod(phase - head, cfg.updates_per_graph)
            for count in ([head] if head else []) + [cfg.updates_per_graph] * chunks + ([tail] if tail else []):
                out = self._chunk(self._size, count, start, actor=actor)
                q_sum += out["loss_qvalue"]
                a_sum += out["loss_actor"]
                if actor:
                    actor_updates += (start + count) // cfg.policy_delay - start // cfg.policy_delay
                start += count
        self.updates = start
        q, a = torch.stack([q_sum, a_sum]).tolist()  # the one host read of the batch
        return {"loss_qvalue": q / max(n, 1), "loss_actor": a / max(actor_updates, 1), "updates": self.updates}

    def _update_eager(self, n: int) -> dict[str, float]:
        cfg = self.cfg
        # losses are summed on the device and read once per batch: a float() per update would stall
        # the GPU queue hundreds of times per batch
        q_sum = torch.zeros((), device=self.env.device)
        a_sum = torch.zeros((), device=self.env.device)
        actor_updates = 0
        for _ in range(n):
            sample = self.buffer.sample()
            q_loss = critic_objective(self.loss, sample)
            gradient_step(self.optim_critic, q_loss, self._critic_params, ddp.all_reduce_grads)
            q_sum += q_loss.detach()
            self.updates += 1
            if self.updates % cfg.policy_delay == 0:
                if self.updates > cfg.critic_warmup:  # during the burn-in: the critics and the targets only
                    a_loss = actor_objective(self.loss, sample, self._penalty, self._q_weight)
                    gradient_step(self.optim_actor, a_loss, self._actor_params, ddp.all_reduce_grads)
                    a_sum += a_loss.detach()
                    actor_updates += 1
                self.target_update.step()
        return {
            "loss_qvalue": float(q_sum) / max(n, 1),
            "loss_actor": float(a_sum) / max(actor_updates, 1),
            "updates": self.updates,
        }

    def _evaluate(self) -> dict[str, float]:
        """Run ``eval_fn`` on the current actor; keep it as :attr:`best` if it ranks above the best so far."""
        self.actor.eval()
        with torch.no_grad():
            result = self.eval_fn(self.policy_module())
        self.actor.train()
        rank = (result["falls"] == 0, result["reward_per_step"])
        if self.best is None or rank > (self.best["eval"]["falls"] == 0, self.best["eval"]["reward_per_step"]):
            state = {k: v.detach().clone() for k, v in self.policy_module().state_dict().items()}
            self.best = {"env_steps": self.env_steps, "updates": self.updates, "eval": dict(result), "actor": state}
        return result

    def best_policy_module(self) -> torch.nn.Module:
        """A copy of the actor with the best evaluated weights (the current actor if none was evaluated)."""
        import copy

        module = copy.deepcopy(self.policy_module())
        if self.best is not None:
            module.load_state_dict(self.best["actor"])
        return module

    def make_collector(self) -> Collector:
        """TorchRL's ``Collector`` of this trainer: batches of ``num_envs × steps_per_env`` from the
        exploring actor, uniform random actions for the first ``init_random_steps`` transitions."""
        cfg = self.cfg
        # the OU noise keeps its state per env and restarts it where "is_init" marks a fresh episode: the
        # locomotion envs write it, and TorchRL appends an InitTracker to an env that does not
        return Collector(
            self.env,
            self.explore,
            frames_per_batch=self.env.num_envs * cfg.steps_per_env,
            total_frames=-1,
            device=self.env.device,
            track_traj_ids=False,  # unused here; tracking them reads a done flag back to the host every step
            trust_policy=True,
            init_random_frames=max(0, cfg.init_random_steps - self.env_steps),
            auto_register_policy_transforms=True,
        )

    def store(self, batch) -> None:
        """Append a collected batch to the replay buffer (rewards scaled by ``reward_scale``)."""
        stored = batch.reshape(-1).select(*_KEYS)
        stored["next", "reward"] = stored["next", "reward"] * self.cfg.reward_scale
        self.buffer.extend(stored)

    def train(self, total_steps: int | None = None) -> list[dict]:
        """Collect and learn until ``total_steps`` transitions (default ``config.total_steps``); returns the history.

        Stops early after ``config.time_limit_min`` minutes or on Ctrl-C / SIGTERM, writing a checkpoint.
        """
        cfg, env = self.cfg, self.env
        target = total_steps or cfg.total_steps
        frames = env.num_envs * cfg.steps_per_env
        self.env_compile_s = prepare_env_step(env)  # compiled before the clock, as the world's Warp kernels are
        collector = self.make_collector()
        bar = tqdm(
            total=target, initial=self.env_steps, desc="TD3", unit="step", unit_scale=True, disable=not self.is_main
        )
        previous_sigterm = sigterm_as_interrupt()
        t_start = t_prev = time.perf_counter()
        eval_s = 0.0  # evaluation time, excluded from the training wall-clock
        wall0 = self.history[-1]["wall_s"] if self.history else 0.0
        try:
            for batch in collector:
                if self.env_steps >= target:
                    break
                self.env_steps += frames
                self.batches += 1
                self._track_episodes(batch)
                self.store(batch)
                metrics = self._update() if self.env_steps >= cfg.init_random_steps else {}
                metrics.update(env.batch_metrics(batch) if hasattr(env, "batch_metrics") else {})
                metrics["reward"] = float(batch["next", "reward"].mean())
                metrics["done_fraction"] = float(batch["next", "done"].float().mean())
                metrics = ddp.mean_scalars(metrics, env.device)  # the aggregated batch over ranks
                recent = [e["return"] for e in self.episodes[-20:]]
                if recent:
                    metrics["episode_return_avg20"] = sum(recent) / len(recent)
                metrics["episodes"] = len(self.episodes)
                metrics["env_steps"] = self.env_steps
                if (
                    self.eval_fn is not None
                    and self.is_main
                    and cfg.eval_interval > 0
                    and self.batches % cfg.eval_interval == 0
                    and self.env_steps >= cfg.init_random_steps
                ):
                    t_eval = time.perf_counter()
                    metrics.update({f"eval/{k}": float(v) for k, v in self._evaluate().items()})
                    spent = time.perf_counter() - t_eval
                    eval_s += spent  # excluded from the wall-clock and from this batch's steps/s
                    t_prev += spent
                now = time.perf_counter()
                metrics["wall_s"] = wall0 + now - t_start - eval_s
                metrics["steps_per_s"] = frames / max(now - t_prev, 1e-9)
                t_prev = now
                self.history.append({"batch": self.batches, **metrics})
                if self.logger is not None:
                    for k, v in metrics.items():
                        self.logger.log_scalar(k, v, step=self.env_steps)
                bar.update(frames)
                bar.set_postfix(
                    ret=f"{metrics.get('episode_return_avg20', math.nan):.0f}",
                    r=f"{metrics['reward']:.2f}",
                    sps=f"{metrics['steps_per_s']:,.0f}",
                )
                if self.batches % cfg.save_interval == 0:
                    self.save()
                if ddp.any_flag(bool(cfg.time_limit_min) and now - t_start > 60.0 * cfg.time_limit_min, env.device):
                    print(f"time limit of {cfg.time_limit_min} min reached at {self.env_steps} steps")
                    break
                if self.env_steps >= target:
                    break
        except KeyboardInterrupt:
            print(f"interrupted at {self.env_steps} steps; checkpoint saved to {self.save()}")
        finally:
            bar.close()
            collector.shutdown()
            if previous_sigterm is not None:
                signal.signal(signal.SIGTERM, previous_sigterm)
            if self.logger is not None:
                self.logger.flush()
        self.save(replay=self.cfg.save_replay)
        return self.history

    def policy_module(self) -> torch.nn.Module:
        """The trained deterministic actor (observation → tanh action) as a plain ``nn.Module``."""
        return self.actor[0].module
