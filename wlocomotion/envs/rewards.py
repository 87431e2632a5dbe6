"""Reward terms and their composition.

The paper's execution layer multiplies a positive task reward by the
exponential of a (negative) sum of constraint penalties:

    r_total = r_task · exp(r_aux),    r_task = Σ_i w_i · task_i ≥ 0,    r_aux = −Σ_j w_j · penalty_j ≤ 0,

so penalties scale the task reward down instead of pushing the return negative (no incentive to
end an episode early). Each term below is a small named function returning ``(N,)``; weights live
in the caller's config. :func:`compose` returns the total and every weighted term, for logging.

The single foot-placement penalty ``‖p_foot^c − p_foot^{c,cmd}‖ · I(t = t_contact)`` is charged
only on the control step at which a foot touches down (:func:`touchdown`), never during the stance,
so a transient slip after touchdown is not penalised again and again.
"""

from __future__ import annotations

import torch

__all__ = [
    "compose",
    "touchdown",
    "tracking_lin_vel",
    "tracking_ang_vel",
    "foot_placement_error",
    "squared_norm",
]


def compose(task: dict[str, torch.Tensor], aux: dict[str, torch.Tensor], weights: dict[str, float]):
    """``r_task · exp(r_aux)`` from named terms.

    Args:
        task: Positive task terms ``(N,)`` by name.
        aux: Non-negative penalty magnitudes ``(N,)`` by name (they enter r_aux with a minus sign).
        weights: Weight of every term in ``task`` and ``aux`` (a missing weight is an error).

    Returns:
        ``(total (N,), terms)`` where ``terms`` maps each name to its weighted value ``(N,)`` (task
        terms positive, penalties negative), plus ``"r_task"`` and ``"r_aux"``.
    """
    missing = [k for k in (*task, *aux) if k not in weights]
    if missing:
        raise ValueError(f"reward terms without a weight: {missing}")
    terms = {k: weights[k] * v for k, v in task.items()}
    terms.update({k: -weights[k] * v for k, v in aux.items()})
    r_task = sum(terms[k] for k in task)
    r_aux = sum(terms[k] for k in aux) if aux else torch.zeros_like(r_task)
    terms["r_task"], terms["r_aux"] = r_task, r_aux
    return r_task * torch.exp(r_aux), terms


def touchdown(contact: torch.Tensor, previous_contact: torch.Tensor) -> torch.Tensor:
    """``(N, feet)`` bool: the foot is in contact now and was not at the previous control step."""
    return contact & ~previous_contact


def tracking_lin_vel(velocity_xy: torch.Tensor, command_xy: torch.Tensor, sigma: float = 0.25) -> torch.Tensor:
    """exp(−‖v_xy − v_cmd‖² / σ) ∈ (0, 1]; velocities ``(N, 2)`` [m/s] in the heading frame, σ [m²/s²]."""
    return torch.exp(-((velocity_xy - command_xy) ** 2).sum(-1) / sigma)


def tracking_ang_vel(yaw_rate: torch.Tensor, command: torch.Tensor, sigma: float = 0.25) -> torch.Tensor:
    """exp(−(ω_z − ω_cmd)² / σ) ∈ (0, 1]; ``(N,)`` [rad/s], σ [rad²/s²]."""
    return torch.exp(-((yaw_rate - command) ** 2) / sigma)


def foot_placement_error(foot_xy: torch.Tensor, target_xy: torch.Tensor, touched_down: torch.Tensor) -> torch.Tensor:
    """Σ_feet ‖p_foot − p_cmd‖ · I(touchdown) ``(N,)`` [m].

    Args:
        foot_xy: ``(N, feet, 2)`` foot positions (any frame shared with ``target_xy``) [m].
        target_xy: ``(N, feet, 2)`` commanded touchdown positions [m].
        touched_down: ``(N, feet)`` bool from :func:`touchdown`.
    """
    return (torch.linalg.vector_norm(foot_xy - target_xy, dim=-1) * touched_down).sum(-1)


def squared_norm(x: torch.Tensor) -> torch.Tensor:
    """Σ x² over the last dimension ``(N,)`` (action rate, joint velocities, torques, ...)."""
    return (x**2).sum(-1)
