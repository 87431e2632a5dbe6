"""PPO fine-tuning of a distilled student (the paper's optional step after DAgger).

DAgger copies the teacher's actions; where the teacher relies on what the student cannot sense (body
velocity on ice), the copy falls short. Fine-tuning optimises the student on the task reward itself:

* :class:`StudentFeatures` runs the student's decision layer (history, estimator, centroid
  adapter: :meth:`StudentPolicy.observe`) inside the collector, before the actor, and writes its MLP
  input under ``"student"``. It clears the rows that the env marks ``"is_init"`` (the first step of an
  episode, as TorchRL's ``InitTracker`` marks them) and, with an adaptive student, sends the adapter's
  height command to the env, as the robot would run it. Optional fixed rows keep the centroid at the
  adapter's ``h_base`` instead, so the policy also learns Table 4's fixed-centroid baseline.
* The actor is a Gaussian over the student's MLP (:class:`~wlocomotion.modules.policies.GaussianHead`,
  initialised with the student's MLP and normaliser); the critic may read privileged observations (an
  asymmetric critic: it is not deployed), e.g. the teacher's critic as a warm start.
* :class:`EstimatorRefit` (optional, after every PPO update) keeps the estimator fitted to the gait being
  learned, on the batch just collected, with the labels of :mod:`wlocomotion.training.estimation`. It is
  needed: the estimator was trained on the teacher's gait, and as PPO changes the gait its friction
  estimate drifts (measured: on μ = 0.05 a frozen estimator's μ_est rose from 0.15 to 0.42 within 250
  CPU iterations, so the centroid adapter stopped lowering). This is concurrent training of the policy
  and its estimator (Ji et al., 2022). The student's pipelined LSTM chunks of the last ≤ 9 steps were
  computed with the previous weights; the next window starts afresh.
* :func:`copy_actor_into_student` writes the fine-tuned mean policy back into the student, which is then
  exported like a distilled one.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from ..modules.estimator import TerrainEstimator, estimator_loss
from ..modules.student import H_COM_INDEX, StudentPolicy
from .estimation import future_slide
from .ppo import PPOConfig, PPOTrainer

__all__ = ["StudentFeatures", "EstimatorRefit", "make_student_ppo", "copy_actor_into_student"]

STUDENT_KEY = "student"


class StudentFeatures(nn.Module):
    """One control step of the student's decision layer (no gradients): ``(policy, is_init) -> student features``.

    Args:
        student: The student (one row per env); its state advances by one step per call.
        send_height: Called with ``(N,)`` the adapter's h_com command [m] after every step of an
            adaptive student (e.g. ``lambda h: env.commands[:, 4].copy_(h)``).
        fixed_rows: Optional ``(N,)`` bool: rows of an adaptive student that run with a fixed centroid
            (their MLP input and the command sent read the adapter's ``h_base`` instead of its command).
    """

    def __init__(
        self,
        student: StudentPolicy,
        send_height: Callable[[torch.Tensor], None] | None = None,
        fixed_rows: torch.Tensor | None = None,
    ):
        super().__init__()
        if fixed_rows is not None and fixed_rows.shape != (student.history.shape[0],):
            raise ValueError(f"fixed_rows must have shape ({student.history.shape[0]},), got {tuple(fixed_rows.shape)}")
        self.student, self.send_height, self.fixed_rows = student, send_height, fixed_rows

    @torch.no_grad()
    def forward(self, policy: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        """Args: ``policy`` ``(N, 57)``, ``is_init`` ``(N, 1)`` bool. Returns ``(N, 59)``."""
        self.student.reset(is_init.reshape(-1))  # masked fills: no host sync to ask whether any row is fresh
        x = self.student.observe(policy)
        if not self.student.adaptive:
            return x
        h = self.student.height_command()
        if self.fixed_rows is not None:
            h = h.masked_fill(self.fixed_rows, self.student.adapter.h_base)
            x[:, H_COM_INDEX] = h
        if self.send_height is not None:
            self.send_height(h)
        return x


class EstimatorRefit:
    """Fit the estimator on each PPO batch: ``refit(batch) -> metrics`` (a :class:`PPOTrainer` ``auxiliary``).

    The batch must come from a :class:`~wlocomotion.envs.GaitTrotEnv` with ``history_length > 0``
    (``"history"``, ``"history_mask"``, ``"command"``, ``("next", "foot_slip")``). Labels as in
    :mod:`wlocomotion.training.estimation`: μ from ``"privileged"[..., 0]``, the slide over the next
    ``window`` steps from :func:`future_slide` (steps whose window runs past the batch or across an
    episode end are skipped).

    Args:
        estimator: The student's estimator (trained here, left in eval mode and frozen in between).
        dt: Control period [s].
        learning_rate: Adam learning rate.
        epochs: Passes over each batch's labelled samples.
        batch_size: Samples per Adam step.
        max_samples: Labelled samples drawn at random from each batch (the rest are skipped: the
            backward pass through the 50-step LSTM is costly; with 128 envs on one CPU thread, 256 samples
            made an iteration 1.39 s instead of 1.22 s frozen, 512 made it 1.65 s).
        input_noise: Std of the Gaussian noise added to the histories (as in ``train_estimator``).
        window: Steps of the slide label.
        seed: Seed of the shuffling and the noise.
    """

    def __init__(
        self,
        estimator: TerrainEstimator,
        *,
        dt: float,
        learning_rate: float = 3e-4,
        epochs: int = 1,
        batch_size: int = 512,
        max_samples: int = 256,
        input_noise: float = 0.05,
        window: int = 10,
        seed: int = 0,
    ):
        if learning_rate <= 0 or epochs < 1 or batch_size < 1 or max_samples < 1:
            raise ValueError(
                f"need learning_rate > 0, epochs >= 1, batch_size >= 1, max_samples >= 1; got "
                f"{learning_rate}, {epochs}, {batch_size}, {max_samples}"
            )
        self.estimator, self.dt, self.window = estimator, float(dt), int(window)
        self.epochs, self.batch_size, self.noise = int(epochs), int(batch_size), float(input_noise)
        self.max_samples = int(max_samples)
        self.optim = torch.optim.Adam(estimator.parameters(), lr=learning_rate)
        device = next(estimator.parameters()).device
        self.generator = torch.Generator(device=device).manual_seed(seed)

    def state_dict(self) -> dict:
        """The estimator's weights and the Adam state (saved in the PPO checkpoint)."""
        return {"estimator": self.estimator.state_dict(), "optim": self.optim.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.estimator.load_state_dict(state["estimator"])
        self.optim.load_state_dict(state["optim"])

    def __call__(self, batch) -> dict[str, float]:
        slip, done = batch["next", "foot_slip"], batch["next", "done"][..., 0]  # (N, T, F), (N, T)
        slide, valid = future_slide(slip.transpose(0, 1), done.transpose(0, 1), self.dt, self.window)
        slide, valid = slide.transpose(0, 1), valid.transpose(0, 1)
        rows = valid.nonzero()  # (M, 2): env, step of every labelled sample
        if rows.shape[0] > self.max_samples:
            rows = rows[torch.randperm(rows.shape[0], generator=self.generator, device=rows.device)[: self.max_samples]]
        i, t = rows[:, 0], rows[:, 1]
        hist, mask, cmd = batch["history"][i, t], batch["history_mask"][i, t], batch["command"][i, t]
        mu_true, slide_true = batch["privileged"][i, t, 0:1], slide[i, t].unsqueeze(-1)
        m = hist.shape[0]
        if m == 0:
            return {}
        est = self.estimator
        est.train()
        est.requires_grad_(True)
        sums, steps = torch.zeros(3, device=hist.device), 0  # loss, mu_mse, slide_mse: on the device, one sync
        for _ in range(self.epochs):
            perm = torch.randperm(m, generator=self.generator, device=hist.device)
            for start in range(0, m, self.batch_size):
                idx = perm[start : start + self.batch_size]
                h = hist[idx]
                h = h + self.noise * torch.randn(h.shape, generator=self.generator, device=h.device)
                mu, sl = est(h, mask[idx], cmd[idx])
                loss, parts = estimator_loss(mu, mu_true[idx], sl, slide_true[idx])
                self.optim.zero_grad(set_to_none=True)
                loss.backward()
                self.optim.step()
                sums += torch.stack([loss.detach(), parts["mu_mse"], parts["slide_mse"]])
                steps += 1
        est.requires_grad_(False)
        est.eval()
        loss, mu_mse, slide_mse = (sums / steps).tolist()
        return {
            "estimator_loss": loss,
            "estimator_mu_rmse": mu_mse**0.5,
            "estimator_slide_rmse_cm": slide_mse**0.5,
        }


def make_student_ppo(
    env,
    student: StudentPolicy,
    config: PPOConfig,
    run_dir: Path,
    *,
    critic_state: dict | None = None,
    estimator_lr: float = 0.0,
    estimator_samples: int = 256,
    fixed_fraction: float = 0.0,
    logger: str = "csv",
) -> PPOTrainer:
    """A :class:`PPOTrainer` whose actor starts as ``student``'s MLP and reads :class:`StudentFeatures`.

    Args:
        env: A :class:`~wlocomotion.envs.GaitTrotEnv` with ``student``'s batch (it writes ``"is_init"``).
        student: The distilled student.
        config: PPO settings; ``actor_keys`` is set to ``("student",)``, ``actor_hidden`` to the
            student's, ``init_std`` is the initial exploration std. ``critic_keys`` and
            ``critic_hidden`` must match ``critic_state`` when one is given.
        run_dir: The trainer's run folder.
        critic_state: Optional critic state dict to start from (e.g. the teacher checkpoint's
            ``"critic"``); without it use ``config.critic_warmup`` to fit a fresh critic first.
        estimator_lr: If > 0, refit the estimator on every batch at this learning rate
            (:class:`EstimatorRefit`; the env needs ``history_length > 0``); 0 keeps it frozen.
        estimator_samples: The refit's ``max_samples`` per batch.
        fixed_fraction: Fraction of the envs, a random subset drawn with ``config.seed``, that run with a
            fixed centroid (:class:`StudentFeatures` ``fixed_rows``); needs an adaptive student.
        logger: The trainer's metric logger (``"csv"``, ``"tensorboard"`` or ``"wandb"``).

    Raises:
        ValueError: If the student serves another batch than the env, ``fixed_fraction`` is outside
            [0, 1) or set for a fixed-centroid student, or ``critic_state`` does not fit.
    """
    if student.history.shape[0] != env.num_envs:
        raise ValueError(f"student serves {student.history.shape[0]} robots, the env has {env.num_envs}")
    if not 0.0 <= fixed_fraction < 1.0 or (fixed_fraction > 0 and not student.adaptive):
        raise ValueError(f"fixed_fraction must be in [0, 1) and needs an adaptive student, got {fixed_fraction}")
    fixed_rows = None
    if fixed_fraction > 0:
        rank = torch.randperm(env.num_envs, generator=torch.Generator().manual_seed(config.seed))
        fixed_rows = (rank < round(fixed_fraction * env.num_envs)).to(student.history.device)
    linear = [m for m in student.mlp if isinstance(m, nn.Linear)]
    hidden = tuple(m.out_features for m in linear[:-1])
    config.actor_keys, config.actor_hidden = (STUDENT_KEY,), hidden
    features = TensorDictModule(
        StudentFeatures(student, lambda h: env.commands[:, 4].copy_(h), fixed_rows),
        in_keys=["policy", "is_init"],
        out_keys=[STUDENT_KEY],
    )
    refit = None
    if estimator_lr > 0:
        if not env.cfg.history_length:
            raise ValueError(
                "estimator_lr > 0 refits the estimator on the env's history: the env needs history_length > 0"
            )
        refit = EstimatorRefit(
            student.estimator,
            dt=env.world.control_dt,
            learning_rate=estimator_lr,
            max_samples=estimator_samples,
            seed=config.seed,
        )
    trainer = PPOTrainer(
        env,
        config,
        run_dir,
        preprocess=features,
        extra_sizes={STUDENT_KEY: linear[0].in_features},
        auxiliary=refit,
        logger=logger,
    )
    head = trainer.actor.module[0].module
    head.mlp.load_state_dict(student.mlp.state_dict())
    head.norm.load_state_dict(student.norm.state_dict())
    if critic_state is not None:
        try:
            trainer.critic.load_state_dict(critic_state)
        except RuntimeError as e:
            raise ValueError(
                f"critic_state does not fit the critic ({config.critic_keys}, {config.critic_hidden}): {e}"
            ) from None
    return trainer


@torch.no_grad()
def copy_actor_into_student(trainer: PPOTrainer, student: StudentPolicy) -> None:
    """Write the trainer's mean policy (MLP and normaliser) into ``student``."""
    head = trainer.actor.module[0].module
    student.mlp.load_state_dict(head.mlp.state_dict())
    student.norm.load_state_dict(head.norm.state_dict())
