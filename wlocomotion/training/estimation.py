"""Supervised training of the terrain estimator from simulator rollouts (the paper's decision layer).

Labels, defined once and used by the training and by the metrics:

* ``μ_true`` — the world's friction coefficient (``"privileged"[:, 0]``).
* ``d_true(t)`` — **foot slide over the next decision interval**: the mean over the four feet of the
  horizontal distance each foot travels while in contact during the next ``window`` control steps
  (10 steps = 0.1 s, one 10 Hz decision period), ``Σ_{k=t}^{t+window−1} mean_feet(slip_k) · Δt`` [m],
  with ``slip_k`` the slip speed of each foot after step k (``BatchedWorld.foot_slip_speed``: the
  tangential speed of the foot's contact point while in contact, so rolling of the spherical foot
  does not count as sliding).
  Samples whose window crosses an episode end, or runs past the rollout, have no label.

:func:`collect_estimator_data` rolls a driving policy (e.g. the exported teacher) out in a
:class:`~wlocomotion.envs.GaitTrotEnv` with ``history_length > 0`` — with the friction of every env
resampled uniformly in ``friction_range`` every ``friction_interval`` steps (``(1.0, 1.0)``: the
paper's μ = 1 data) — and returns labelled samples; :func:`train_estimator` fits the estimator with
Adam on the α/β loss, adding Gaussian noise to the histories (the paper's generalisation trick).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tqdm import tqdm

from ..modules.estimator import TerrainEstimator, estimator_loss

__all__ = ["future_slide", "collect_estimator_data", "train_estimator", "evaluate_estimator", "EstimatorTrainConfig"]


def future_slide(
    slip: torch.Tensor, done: torch.Tensor, dt: float, window: int = 10
) -> tuple[torch.Tensor, torch.Tensor]:
    """``d_true`` of every step of a rollout (module docstring).

    Args:
        slip: ``(T, N, F)`` horizontal foot speeds while in contact *after* each step [m/s].
        done: ``(T, N)`` bool, True where the step ended the episode.
        dt: Control period [s].
        window: Steps per decision interval.

    Returns:
        ``(d_true (T, N) [m], valid (T, N) bool)``.
    """
    if slip.dim() != 3 or done.shape != slip.shape[:2]:
        raise ValueError(f"slip must be (T, N, F) and done (T, N); got {tuple(slip.shape)} and {tuple(done.shape)}")
    T = slip.shape[0]
    per_step = slip.mean(-1) * dt  # (T, N)
    zeros = torch.zeros(window, *per_step.shape[1:], dtype=per_step.dtype, device=per_step.device)
    c = torch.cat([torch.zeros_like(per_step[:1]), per_step.cumsum(0), zeros], 0)  # prefix sums, padded
    t = torch.arange(T, device=slip.device)
    d = c[(t + window).clamp(max=T)] - c[t]
    # an episode end inside [t, t + window - 2] cuts the window (ending exactly at its last step is fine)
    ends = torch.cat([torch.zeros_like(done[:1], dtype=torch.long), done.long().cumsum(0)], 0)
    crossed = (ends[(t + window - 1).clamp(max=T)] - ends[t]) > 0
    valid = ((t + window) <= T)[:, None] & ~crossed
    return d, valid


@torch.no_grad()
def collect_estimator_data(
    env,
    policy: Callable[[torch.Tensor], torch.Tensor],
    keys: list[str],
    steps: int,
    *,
    friction_range: tuple[float, float] = (1.0, 1.0),
    friction_interval: int = 200,
    window: int = 10,
    seed: int = 0,
    record_every: int = 1,
    progress: bool = True,
    reset: Callable[[torch.Tensor], None] | None = None,
    height_command: Callable[[], torch.Tensor] | None = None,
) -> dict[str, torch.Tensor]:
    """Roll ``policy`` out for ``steps`` control steps and return the labelled estimator samples.

    Args:
        env: A ``GaitTrotEnv`` with ``history_length > 0``.
        policy: Maps the concatenated ``keys`` groups to actions (e.g. a loaded ``policy.pt``).
        keys: Observation groups the policy reads, in order.
        steps: Control steps to simulate (each yields ``num_envs`` samples, minus unlabelled ones).
        friction_range: Uniform range of the per-env friction, resampled every ``friction_interval`` steps.
        window: Steps of the slide label (10 = 0.1 s at 100 Hz).
        seed: Seed of the friction draws.
        record_every: Keep the samples of every n-th step only (10 = the 10 Hz decision rate; a
            (50, 37) history is 7.4 kB, so thousands of worlds need this to fit in memory).
        reset: For a stateful ``policy`` (a :class:`~wlocomotion.modules.student.StudentPolicy`): called after
            every step with the ``(N,)`` bool rows the env has just reset.
        height_command: For an adaptive student: ``() -> (N,)`` h_com command [m] written into the env's
            command before every step (``StudentPolicy.height_command``), so the data is of the gait the
            student runs with its adapter.

    Returns:
        ``{"history" (M, L, 37), "history_mask" (M, L), "command" (M, 3), "mu" (M, 1), "slide" (M, 1)}`` on the CPU.
    """
    if not env.cfg.history_length:
        raise ValueError("collect_estimator_data needs an env with history_length > 0")
    lo, hi = friction_range
    if not 0.0 <= lo <= hi:
        raise ValueError(f"friction_range must satisfy 0 <= low <= high, got {friction_range}")
    if record_every < 1:
        raise ValueError(f"record_every must be >= 1, got {record_every}")
    g = torch.Generator(device="cpu").manual_seed(seed)
    n = env.num_envs
    td = env.reset()
    rec = {k: [] for k in ("history", "history_mask", "command", "mu", "slip", "done")}
    for i in tqdm(range(steps), desc="estimator data", unit="step", disable=not progress):
        if i % friction_interval == 0:
            env.world.set_friction((lo + (hi - lo) * torch.rand(n, generator=g)).to(env.device))
        if i % record_every == 0:
            rec["history"].append(td["history"].cpu())
            rec["history_mask"].append(td["history_mask"].cpu())
            rec["command"].append(td["command"].cpu())
            rec["mu"].append(env.world.friction.cpu().clone())
        action = policy(torch.cat([td[k] for k in keys], dim=-1))
        if height_command is not None:
            env.commands[:, 4] = height_command()
        stepped, td = env.step_and_maybe_reset(td.set("action", action))
        if reset is not None:
            reset(stepped["next", "done"].reshape(-1))
        rec["slip"].append(env.world.foot_slip_speed.cpu())
        rec["done"].append(stepped["next", "done"][:, 0].cpu())
    slide, valid = future_slide(torch.stack(rec["slip"]), torch.stack(rec["done"]), env.world.control_dt, window)
    slide, valid = slide[::record_every], valid[::record_every]
    v = valid.reshape(-1)
    out = {k: torch.cat(rec[k])[v] for k in ("history", "history_mask", "command")}
    out["mu"] = torch.cat(rec["mu"]).reshape(-1, 1)[v]
    out["slide"] = slide.reshape(-1, 1)[v]
    return out


@dataclass
class EstimatorTrainConfig:
    """Optimisation settings of :func:`train_estimator`."""

    epochs: int = 20
    """Passes over the data."""
    batch_size: int = 512
    """Samples per Adam step."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    input_noise: float = 0.05
    """Std of the Gaussian noise added to every history entry (in the history's own units)."""
    seed: int = 0
    """Seed of shuffling and noise."""


def train_estimator(
    estimator: TerrainEstimator,
    data: dict[str, torch.Tensor],
    config: EstimatorTrainConfig | None = None,
    *,
    device: str = "cpu",
    progress: bool = True,
) -> list[dict]:
    """Fit ``estimator`` on samples from :func:`collect_estimator_data`; returns per-epoch mean losses."""
    cfg = config or EstimatorTrainConfig()
    g = torch.Generator(device="cpu").manual_seed(cfg.seed)
    estimator.to(device).train()
    opt = torch.optim.Adam(estimator.parameters(), lr=cfg.learning_rate)
    m = data["mu"].shape[0]
    history = []
    for epoch in tqdm(range(cfg.epochs), desc="estimator", unit="epoch", disable=not progress):
        perm = torch.randperm(m, generator=g)
        sums = {"loss": 0.0, "mu_mse": 0.0, "slide_mse": 0.0}
        batches = 0
        for start in range(0, m, cfg.batch_size):
            idx = perm[start : start + cfg.batch_size]
            hist = data["history"][idx]
            hist = (hist + cfg.input_noise * torch.randn(hist.shape, generator=g)).to(device)
            mu, slide = estimator(hist, data["history_mask"][idx].to(device), data["command"][idx].to(device))
            loss, parts = estimator_loss(mu, data["mu"][idx].to(device), slide, data["slide"][idx].to(device))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sums["loss"] += float(loss.detach())
            sums["mu_mse"] += float(parts["mu_mse"])
            sums["slide_mse"] += float(parts["slide_mse"])
            batches += 1
        history.append({"epoch": epoch + 1, **{k: v / max(batches, 1) for k, v in sums.items()}})
    estimator.eval()
    return history


@torch.no_grad()
def evaluate_estimator(
    estimator: TerrainEstimator, data: dict[str, torch.Tensor], *, device: str = "cpu", batch_size: int = 4096
) -> dict[str, float]:
    """Friction RMSE, mean friction estimate, slide RMSE [m] and slide correlation of ``estimator`` on held-out
    samples (in batches of ``batch_size``: 74 k histories at once took 12 GB of memory)."""
    estimator.to(device).eval()
    parts = [
        estimator(*(data[k][i : i + batch_size].to(device) for k in ("history", "history_mask", "command")))
        for i in range(0, data["mu"].shape[0], batch_size)
    ]
    mu, slide = torch.cat([p[0] for p in parts]).cpu(), torch.cat([p[1] for p in parts]).cpu()
    rmse_mu = float(((mu - data["mu"]) ** 2).mean().sqrt())
    rmse_slide = float(((slide - data["slide"]) ** 2).mean().sqrt())
    s, t = slide.flatten(), data["slide"].flatten()
    corr = float(torch.corrcoef(torch.stack([s, t]))[0, 1]) if s.numel() > 1 and float(t.std()) > 0 else float("nan")
    return {
        "mu_rmse": rmse_mu,
        "mu_est_mean": float(mu.mean()),
        "slide_rmse_m": rmse_slide,
        "slide_corr": corr,
        "samples": int(mu.shape[0]),
    }
