"""PPO fine-tuning of a distilled student (the paper's optional step after DAgger).

DAgger copies the teacher's actions; where the teacher relies on what the student cannot sense (body
velocity on ice), the copy falls short. Fine-tuning optimises the student on the task reward itself:

* :class:`StudentFeatures` runs the student's frozen decision layer (history, estimator, centroid
  adapter: :meth:`StudentPolicy.observe`) inside the collector, before the actor, and writes its MLP
  input under ``"student"``. It clears the rows that TorchRL's ``InitTracker`` marks ``"is_init"`` (the
  first step of an episode) and, with an adaptive student, sends the adapter's height command to the env,
  as the robot would run it.
* The actor is a Gaussian over the student's MLP (:class:`~wlocomotion.modules.policies.GaussianHead`,
  initialised with the student's MLP and normaliser); the critic may read privileged observations (an
  asymmetric critic: it is not deployed), e.g. the teacher's critic as a warm start.
* :func:`copy_actor_into_student` writes the fine-tuned mean policy back into the student, which is then
  exported like a distilled one.

The estimator stays frozen: PPO trains only what the MLP does with its outputs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import InitTracker, TransformedEnv

from ..modules.student import StudentPolicy
from .ppo import PPOConfig, PPOTrainer

__all__ = ["StudentFeatures", "make_student_ppo", "copy_actor_into_student"]

STUDENT_KEY = "student"


class StudentFeatures(nn.Module):
    """One control step of the student's decision layer: ``(policy, is_init) -> student features``.

    Args:
        student: The student (one row per env); its state advances by one step per call.
        send_height: Called with ``(N,)`` the adapter's h_com command [m] after every step of an
            adaptive student (e.g. ``lambda h: env.commands[:, 4].copy_(h)``).
    """

    def __init__(self, student: StudentPolicy, send_height: Callable[[torch.Tensor], None] | None = None):
        super().__init__()
        self.student, self.send_height = student, send_height

    @torch.no_grad()
    def forward(self, policy: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        """Args: ``policy`` ``(N, 57)``, ``is_init`` ``(N, 1)`` bool. Returns ``(N, 59)``."""
        fresh = is_init.reshape(-1)
        if bool(fresh.any()):
            self.student.reset(fresh)
        x = self.student.observe(policy)
        if self.student.adaptive and self.send_height is not None:
            self.send_height(self.student.height_command())
        return x


def make_student_ppo(env, student: StudentPolicy, config: PPOConfig, run_dir: Path, *,
                     critic_state: dict | None = None) -> PPOTrainer:
    """A :class:`PPOTrainer` whose actor starts as ``student``'s MLP and reads :class:`StudentFeatures`.

    Args:
        env: A :class:`~wlocomotion.envs.GaitTrotEnv` with ``student``'s batch (it is wrapped in an
            ``InitTracker``).
        student: The distilled student.
        config: PPO settings; ``actor_keys`` is set to ``("student",)``, ``actor_hidden`` to the
            student's, ``init_std`` is the initial exploration std. ``critic_keys`` and
            ``critic_hidden`` must match ``critic_state`` when one is given.
        run_dir: The trainer's run folder.
        critic_state: Optional critic state dict to start from (e.g. the teacher checkpoint's
            ``"critic"``); without it use ``config.critic_warmup`` to fit a fresh critic first.

    Raises:
        ValueError: If the student serves another batch than the env, or ``critic_state`` does not fit.
    """
    if student.history.shape[0] != env.num_envs:
        raise ValueError(f"student serves {student.history.shape[0]} robots, the env has {env.num_envs}")
    linear = [m for m in student.mlp if isinstance(m, nn.Linear)]
    hidden = tuple(m.out_features for m in linear[:-1])
    config.actor_keys, config.actor_hidden = (STUDENT_KEY,), hidden
    base = env
    wrapped = TransformedEnv(env, InitTracker())
    features = TensorDictModule(StudentFeatures(student, lambda h: base.commands[:, 4].copy_(h)),
                                in_keys=["policy", "is_init"], out_keys=[STUDENT_KEY])
    trainer = PPOTrainer(wrapped, config, run_dir, preprocess=features,
                         extra_sizes={STUDENT_KEY: linear[0].in_features})
    head = trainer.actor.module[0].module
    head.mlp.load_state_dict(student.mlp.state_dict())
    head.norm.load_state_dict(student.norm.state_dict())
    if critic_state is not None:
        try:
            trainer.critic.load_state_dict(critic_state)
        except RuntimeError as e:
            raise ValueError(f"critic_state does not fit the critic ({config.critic_keys}, "
                             f"{config.critic_hidden}): {e}") from None
    return trainer


@torch.no_grad()
def copy_actor_into_student(trainer: PPOTrainer, student: StudentPolicy) -> None:
    """Write the trainer's mean policy (MLP and normaliser) into ``student``."""
    head = trainer.actor.module[0].module
    student.mlp.load_state_dict(head.mlp.state_dict())
    student.norm.load_state_dict(head.norm.state_dict())
