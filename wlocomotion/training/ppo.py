"""PPO for batched locomotion envs, on TorchRL's ``Collector``, ``GAE`` and ``ClipPPOLoss``.

Defaults are the paper's Table 3 (docs/design.md): a batch of num_envs × 24 steps,
mini-batches of num_envs × 6 (4 per epoch), 5 epochs, clip 0.2, entropy 0.01, γ 0.99, λ 0.95 and a
KL-adaptive learning rate targeting KL 0.01 (rsl_rl's rule: divide the rate by 1.5 when the
mini-batch KL between the collecting and the current Gaussian policy exceeds 2× the target,
multiply by 1.5 below half of it, within [1e-5, 1e-2]).

The update runs by default as one device-side function per iteration (:class:`~.ppo_update.PPOUpdate`:
fused Adam, the rate rule on the device, metrics read once per iteration), recorded as one CUDA graph
on CUDA, and the collector replays the policy as a CUDA graph too; ``PPOConfig.fast_update=False``
selects the per-mini-batch eager loop with host reads (the reference path of the benchmarks).
"""

from __future__ import annotations

import json
import math
import signal
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from ..envs.config_checks import check_fields
from ..envs.locomotion import prepare_env_step
from ..modules import make_actor_critic, update_normalizers
from . import distributed as ddp
from .checkpoint import Checkpointing
from .interrupts import sigterm_as_interrupt
from .logging import make_logger
from .optim import make_adam
from .ppo_update import GraphSafeClipPPOLoss, PPOUpdate, analytic_kl

__all__ = ["PPOConfig", "PPOTrainer"]


@dataclass
class PPOConfig:
    """PPO hyper-parameters (Table 3 defaults) and run options."""

    iterations: int = 100
    """PPO iterations (collect one batch, then update)."""
    steps_per_env: int = 24
    """Env steps per iteration per env: batch = num_envs × steps_per_env (Table 3: 4096 × 24)."""
    num_minibatches: int = 4
    """Mini-batches per epoch (Table 3: mini-batch 4096 × 6 = batch / 4)."""
    epochs: int = 5
    """Passes over each batch (Table 3: 5)."""
    clip_epsilon: float = 0.2
    """PPO ratio clip (Table 3)."""
    entropy_coeff: float = 0.01
    """Entropy bonus weight (Table 3)."""
    gamma: float = 0.99
    """Discount factor (Table 3)."""
    lmbda: float = 0.95
    """GAE λ (Table 3)."""
    desired_kl: float = 0.01
    """Target KL of the adaptive learning rate (Table 3)."""
    learning_rate: float = 1e-3
    """Initial learning rate."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    critic_coeff: float = 1.0
    """Value-loss weight."""
    init_std: float = 1.0
    """Initial action standard deviation."""
    actor_hidden: tuple[int, ...] = (512, 256, 128)
    """Actor MLP hidden sizes."""
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    """Critic MLP hidden sizes."""
    actor_keys: tuple[str, ...] = ("policy", "privileged")
    """Observation groups of the actor (the teacher sees privileged information)."""
    critic_keys: tuple[str, ...] = ("policy", "privileged")
    """Observation groups of the critic."""
    critic_warmup: int = 0
    """Iterations at the start that update only the critic (the actor stays as it is): fine-tuning a
    distilled actor with a fresh critic, whose first advantages would otherwise be noise."""
    save_interval: int = 50
    """Write a checkpoint every this many iterations (and at the end)."""
    random_episode_start: bool = False
    """At the start of :meth:`PPOTrainer.train`, spread the robots' episode clocks over the episode
    (:meth:`~wlocomotion.envs.locomotion.LocomotionEnv.randomize_episode_steps`, legged_gym's
    ``init_at_random_ep_len``), so that they do not all time out on the same step."""
    time_limit_min: float = 0.0
    """Stop after this many minutes of training in this call (0: no limit); a checkpoint is written."""
    fast_update: bool = True
    """Run each iteration's update as one device-side function (fused Adam with a tensor learning rate,
    the KL rule on the device, mini-batches gathered by index, metrics read once per iteration). False:
    the per-mini-batch eager loop with a host read of the KL and of every metric (the reference path)."""
    cuda_graphs: bool = True
    """With ``fast_update`` on CUDA: record the update and the collector's policy forward as CUDA graphs
    (tensordict's ``CudaGraphModule``) and replay them. Ignored on the CPU and in data-parallel runs."""
    compile_update: bool = False
    """With ``fast_update``: ``torch.compile`` each mini-batch's loss and KL (and with them their backward),
    which fuses their elementwise kernels before the update is recorded; the first iteration of each
    update kind (critic warm-up, full) compiles (tens of seconds, less with a warm inductor cache)."""
    seed: int = 0
    """Seed of torch and of the env."""


class PPOTrainer(Checkpointing):
    """Train a Gaussian MLP policy on a batched TorchRL env with PPO.

    Args:
        env: A batched env (``batch_size=[num_envs]``) with flat observation groups named in
            ``config.actor_keys``/``critic_keys``.
        config: Hyper-parameters.
        run_dir: Where the config, metrics CSV, plots and checkpoints go.
        preprocess: Optional TensorDict module run before the actor while collecting, writing inputs
            the env does not (e.g. the student's decision-layer features,
            :class:`~wlocomotion.training.student_ppo.StudentFeatures`); the loss then reads them from
            the batch. It is not trained.
        extra_sizes: Sizes of the keys ``preprocess`` writes, by key.
        auxiliary: Optional ``f(batch) -> dict`` run after every PPO update on the collected batch, for
            training that rides along (e.g. refitting the student's estimator on the current gait,
            :class:`~wlocomotion.training.student_ppo.EstimatorRefit`); its metrics are logged and its
            time counts as training time. If it has ``state_dict()``/``load_state_dict()``, its state
            goes into the checkpoint and is resumed.
        logger: Where the metrics go: ``"csv"``, ``"tensorboard"`` or ``"wandb"``
            (:func:`~wlocomotion.training.logging.make_logger`; experiment ``"ppo"``).
    """

    def __init__(
        self,
        env,
        config: PPOConfig,
        run_dir: Path,
        *,
        preprocess=None,
        extra_sizes: dict[str, int] | None = None,
        auxiliary=None,
        logger: str = "csv",
    ):
        check_fields(
            config,
            positive=(
                "iterations",
                "steps_per_env",
                "num_minibatches",
                "epochs",
                "clip_epsilon",
                "gamma",
                "desired_kl",
                "max_grad_norm",
                "init_std",
                "save_interval",
                "actor_hidden",
                "critic_hidden",
            ),
            non_negative=("learning_rate", "entropy_coeff", "lmbda", "critic_coeff", "critic_warmup", "time_limit_min"),
        )
        self.env, self.cfg, self.run_dir = env, config, Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(config.seed)
        self.preprocess, self.auxiliary = preprocess, auxiliary
        sizes = {k: env.observation_spec[k].shape[-1] for k in env.observation_spec.keys()}
        sizes.update(extra_sizes or {})
        self.actor, self.critic = make_actor_critic(
            sizes,
            env.action_spec.shape[-1],
            actor_keys=config.actor_keys,
            critic_keys=config.critic_keys,
            actor_hidden=config.actor_hidden,
            critic_hidden=config.critic_hidden,
            init_std=config.init_std,
            action_spec=env.action_spec,
        )
        self.actor.to(env.device)
        self.critic.to(env.device)
        self.fast = bool(config.fast_update)
        self.loss = (GraphSafeClipPPOLoss if self.fast else ClipPPOLoss)(
            self.actor,
            self.critic,
            clip_epsilon=config.clip_epsilon,
            entropy_coeff=config.entropy_coeff,
            critic_coeff=config.critic_coeff,
            loss_critic_type="l2",
            normalize_advantage=True,
        )
        self._actor_in_keys = list(self.actor.module[0].in_keys)
        self.gae = GAE(gamma=config.gamma, lmbda=config.lmbda, value_network=self.critic, average_gae=False)
        self._lr = torch.tensor(float(config.learning_rate), dtype=torch.float64, device=env.device)
        if self.fast:
            self.optim = make_adam(self.loss.parameters(), config.learning_rate, env.device)
        else:
            self.optim = torch.optim.Adam(self.loss.parameters(), lr=config.learning_rate)
        self._updates: dict[bool, PPOUpdate] = {}
        self.iteration = 0
        self.env_steps = 0
        self.is_main = ddp.rank() == 0
        """Only rank 0 logs, draws the progress bar and writes files (data-parallel runs)."""
        ddp.broadcast_module(self.actor)
        ddp.broadcast_module(self.critic)
        self.logger = make_logger(logger, "ppo", self.run_dir, config=asdict(config)) if self.is_main else None
        self.history: list[dict] = []
        self.env_compile_s = 0.0
        """Seconds the last :meth:`train` spent compiling and recording the env step before its clock started."""
        self.local_history: list[dict] = []
        """This rank's own batch metrics before averaging over ranks (equal to ``history`` on one process)."""
        if self.is_main:
            (self.run_dir / "config.json").write_text(json.dumps(asdict(config), indent=2, default=str))

    @property
    def lr(self) -> float:
        """The current learning rate (the KL rule adapts it after every mini-batch)."""
        return float(self._lr)

    @lr.setter
    def lr(self, value: float) -> None:
        self._lr.fill_(float(value))
        for group in self.optim.param_groups:
            if torch.is_tensor(group["lr"]):
                group["lr"].fill_(float(value))
            else:
                group["lr"] = float(value)

    @property
    def captured(self) -> bool:
        """Whether the update and the collector's policy are replayed as CUDA graphs."""
        return self.fast and self.cfg.cuda_graphs and self.env.device.type == "cuda" and not ddp.is_distributed()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "optim": self.optim.state_dict(),
            "lr": self.lr,
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "history": self.history,
            "config": asdict(self.cfg),
            **({"auxiliary": self.auxiliary.state_dict()} if hasattr(self.auxiliary, "state_dict") else {}),
        }

    def load(self, path: Path, *, networks_only: bool = False) -> None:
        """Resume from a checkpoint written by :meth:`save`.

        Args:
            path: The ``checkpoint.pt``.
            networks_only: Load only the actor and critic and keep this trainer's optimizer, learning rate
                and counters: a warm start for fine-tuning a trained policy on a new task (e.g. randomized
                friction). The observation normalizers keep their statistics as a prior worth 10 batches
                only (:meth:`RunningNorm.discount`): a feature that was constant in the old task (friction
                at μ = 1) has variance 0 there and would otherwise stay clipped whatever its new value.
        """
        ckpt = torch.load(path, map_location=self.env.device, weights_only=False)
        self.actor.load_state_dict(ckpt["actor"])
        self.critic.load_state_dict(ckpt["critic"])
        if networks_only:
            for net in (self.actor.module[0], self.critic):
                net.module.norm.discount(10 * self.env.num_envs * self.cfg.steps_per_env)
            return
        lr_tensor = [g["lr"] for g in self.optim.param_groups]
        self.optim.load_state_dict(ckpt["optim"])
        for group, tensor in zip(self.optim.param_groups, lr_tensor):  # keep this optimizer's kind of rate
            group["lr"] = tensor
        if "auxiliary" in ckpt and hasattr(self.auxiliary, "load_state_dict"):
            self.auxiliary.load_state_dict(ckpt["auxiliary"])
        self.lr = float(ckpt["lr"])
        self.iteration, self.env_steps = ckpt["iteration"], ckpt["env_steps"]
        self.history = ckpt["history"]

    # ------------------------------------------------------------------ training
    def _update(self, batch) -> dict:
        return self._update_fast(batch) if self.fast else self._update_eager(batch)

    def _loss_keys(self) -> list:
        """The batch entries that the loss and the KL rule read."""
        keys = (
            set(self._actor_in_keys)
            | set(self.critic.in_keys)
            | {"loc", "scale", "action", "advantage", "value_target"}
        )
        keys.add(self.loss.tensor_keys.sample_log_prob)
        return sorted(keys, key=str)

    def _update_fast(self, batch) -> dict:
        cfg = self.cfg
        critic_only = self.iteration < cfg.critic_warmup
        if critic_only not in self._updates:
            distributed = ddp.is_distributed()
            self._updates[critic_only] = PPOUpdate(
                self.loss,
                self.actor,
                self.optim,
                self._lr,
                epochs=cfg.epochs,
                num_minibatches=cfg.num_minibatches,
                desired_kl=cfg.desired_kl,
                max_grad_norm=cfg.max_grad_norm,
                critic_only=critic_only,
                all_reduce_grads=ddp.all_reduce_grads if distributed else None,
                all_reduce_mean=ddp.mean_tensor if distributed else None,
                capture=self.captured,
                compile=cfg.compile_update,
            )
        update = self._updates[critic_only]
        with torch.no_grad():
            self.gae(batch)
        flat = batch.select(*self._loss_keys()).reshape(-1)
        means = update(flat, update.permutations(flat.shape[0], flat.device))
        update_normalizers(self.actor, self.critic, batch)
        return dict(zip(means.keys(), torch.stack(list(means.values())).tolist()))  # the one host read

    def _update_eager(self, batch) -> dict:
        cfg = self.cfg
        with torch.no_grad():
            self.gae(batch)
        flat = batch.reshape(-1)
        lr = self.lr
        n = flat.shape[0]
        mb = n // cfg.num_minibatches
        sums: dict[str, float] = {}
        count = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(n, device=flat.device)
            for i in range(cfg.num_minibatches):
                sample = flat[perm[i * mb : (i + 1) * mb]]
                out = self.loss(sample)
                # rsl_rl's rule on the analytic KL between the collecting policy (loc/scale stored
                # in the batch) and the current one; the loss's sample-based kl_approx is too noisy.
                with torch.no_grad():
                    kl = float(analytic_kl(self.actor, sample, self._actor_in_keys))
                kl = ddp.mean_scalars({"kl": kl}, flat.device)["kl"]  # one learning rate on every rank
                out.set("kl", torch.tensor(kl))
                warmup = self.iteration < cfg.critic_warmup
                total = (
                    out["loss_critic"] if warmup else out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                )
                self.optim.zero_grad(set_to_none=True)
                total.backward()
                ddp.all_reduce_grads(self.loss.parameters())
                torch.nn.utils.clip_grad_norm_(self.loss.parameters(), cfg.max_grad_norm)
                self.optim.step()
                if not warmup:  # in the warm-up the actor does not move: no KL to adapt the rate to
                    if kl > 2.0 * cfg.desired_kl:
                        lr = max(1e-5, lr / 1.5)
                    elif kl < 0.5 * cfg.desired_kl:
                        lr = min(1e-2, lr * 1.5)
                for g in self.optim.param_groups:
                    g["lr"] = lr
                for k in (
                    "loss_objective",
                    "loss_critic",
                    "loss_entropy",
                    "kl",
                    "kl_approx",
                    "clip_fraction",
                    "entropy",
                ):
                    if k in out.keys():
                        sums[k] = sums.get(k, 0.0) + float(out[k].detach())
                count += 1
        # Fold this batch into the observation statistics only now, so that the update above saw the
        # same normalisation as the policy that collected the batch (ratio 1 at the first step).
        update_normalizers(self.actor, self.critic, batch)
        self._lr.fill_(lr)
        return {k: v / count for k, v in sums.items()}

    def make_collector(self) -> Collector:
        """TorchRL's ``Collector`` of this trainer: batches of ``num_envs × steps_per_env`` from the
        (preprocess +) actor; without a preprocess the policy is replayed as a CUDA graph when :attr:`captured`."""
        policy = self.actor if self.preprocess is None else TensorDictSequential(self.preprocess, self.actor)
        # a preprocess keeps its own state between calls, which a replayed graph would not see rebound
        return Collector(
            self.env,
            policy,
            frames_per_batch=self.env.num_envs * self.cfg.steps_per_env,
            total_frames=-1,
            device=self.env.device,  # policy, env and storage: the carrier keeps one device, as a replayed graph needs
            track_traj_ids=False,  # unused here; tracking them reads a done flag back to the host every step
            trust_policy=True,
            cudagraph_policy=self.captured and self.preprocess is None,
            auto_register_policy_transforms=True,  # an InitTracker for an env that writes no "is_init"
        )

    def train(self, iterations: int | None = None, on_iteration=None) -> list[dict]:
        """Run PPO up to ``iterations`` (default ``config.iterations``) total; returns the metric history.

        Args:
            iterations: Total iterations to reach (counting those of a resumed checkpoint).
            on_iteration: Optional ``f(trainer, metrics) -> dict | None`` called after every update
                (e.g. a periodic evaluation); what it returns is merged into the logged metrics.
                Its time is excluded from ``wall_s`` and ``steps_per_s``.

        Stops at ``iterations``, after ``config.time_limit_min`` minutes, or on Ctrl-C (and SIGTERM,
        as sent by schedulers on pre-emption), always writing a checkpoint.
        """
        cfg, env = self.cfg, self.env
        target = iterations or cfg.iterations
        frames = env.num_envs * cfg.steps_per_env
        self.env_compile_s = prepare_env_step(env)  # compiled before the clock, as the world's Warp kernels are
        collector = self.make_collector()
        if cfg.random_episode_start:  # after the collector's reset, before its first rollout
            env.randomize_episode_steps()
        bar = tqdm(total=target, initial=self.iteration, desc="PPO", unit="it", disable=not self.is_main)
        previous_sigterm = sigterm_as_interrupt()
        t_start = t_prev = time.perf_counter()
        wall0 = self.history[-1]["wall_s"] if self.history else 0.0
        paused = 0.0  # seconds spent in on_iteration
        try:
            for batch in collector:
                if self.iteration >= target:
                    break
                metrics = self._update(batch)
                if self.auxiliary is not None:
                    metrics.update(self.auxiliary(batch))
                self.iteration += 1
                self.env_steps += frames
                metrics.update(env.batch_metrics(batch) if hasattr(env, "batch_metrics") else {})
                metrics["reward"] = float(batch["next", "reward"].mean())
                metrics["done_fraction"] = float(batch["next", "done"].float().mean())
                metrics["learning_rate"] = self.lr
                metrics["action_std"] = float(self.actor.module[0].module.log_std.detach().exp().mean())
                self.local_history.append({"iteration": self.iteration, **metrics})
                metrics = ddp.mean_scalars(metrics, env.device)  # = the metrics of the aggregated batch
                metrics["env_steps"] = self.env_steps * ddp.world_size()
                now = time.perf_counter()
                metrics["wall_s"] = wall0 + now - t_start - paused
                metrics["steps_per_s"] = frames * ddp.world_size() / max(now - t_prev, 1e-9)  # collection + update
                if on_iteration is not None and self.is_main:
                    metrics.update(on_iteration(self, metrics) or {})
                    paused += time.perf_counter() - now
                t_prev = time.perf_counter()
                self.history.append({"iteration": self.iteration, **metrics})
                if self.logger is not None:
                    for k, v in metrics.items():
                        self.logger.log_scalar(k, v, step=self.iteration)
                bar.update(1)
                bar.set_postfix(
                    reward=f"{metrics['reward']:.3f}",
                    err=f"{metrics.get('lin_vel_error', math.nan):.2f}",
                    sps=f"{metrics['steps_per_s']:,.0f}",
                )
                if self.iteration % cfg.save_interval == 0:
                    self.save()
                if ddp.any_flag(
                    bool(cfg.time_limit_min) and time.perf_counter() - t_start > 60.0 * cfg.time_limit_min, env.device
                ):
                    print(f"time limit of {cfg.time_limit_min} min reached at iteration {self.iteration}")
                    break
                if self.iteration >= target:
                    break
        except KeyboardInterrupt:
            print(f"interrupted at iteration {self.iteration}; checkpoint saved to {self.save()}")
        finally:
            bar.close()
            collector.shutdown()
            if previous_sigterm is not None:
                signal.signal(signal.SIGTERM, previous_sigterm)
            if self.logger is not None:
                self.logger.flush()
        self.save()
        return self.history
