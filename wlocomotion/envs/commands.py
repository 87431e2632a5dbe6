"""Command sampling for the execution layer (the paper's Table 2).

Each env carries a command vector, in this order (units):

    0 v_x [m/s]   1 v_y [m/s]   2 ω_z [rad/s]   3 f [Hz] stepping frequency
    4 h_com [m]   centre-of-mass height offset from the robot's nominal standing height
    5 h_foot [m]  swing foot clearance

Commands are sampled uniformly from per-entry ranges at reset and resampled every
``resample_interval_s``. Table 2's ranges are the defaults; an entry left out of ``active`` is held at
its ``fixed`` value (e.g. forward-only first training: ``active=("vx",)``).

Table 2 gives h_com ∈ [−0.45, 0.10] m, more than a ~0.27 m tall, 12 kg robot can do (its base
would go through the ground). :func:`robot_height_range` clips it to what the robot can reach:
down to 40 % of the nominal height below nominal at most, and up to the height at which the legs are
still 5 cm short of straight.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

__all__ = ["COMMAND_NAMES", "TABLE2_RANGES", "CommandConfig", "CommandSampler", "robot_height_range"]

COMMAND_NAMES = ("vx", "vy", "wz", "f", "h_com", "h_foot")

TABLE2_RANGES: dict[str, tuple[float, float]] = {
    "vx": (-3.0, 3.0),
    "vy": (-1.0, 1.0),
    "wz": (-1.0, 1.0),
    "f": (1.5, 4.0),
    "h_com": (-0.45, 0.10),
    "h_foot": (0.03, 0.30),
}
"""Table 2 of the paper, (min, max) per command."""


@dataclass
class CommandConfig:
    """Which commands are sampled, from which ranges, and how often."""

    ranges: dict = field(default_factory=lambda: dict(TABLE2_RANGES))
    """(min, max) per command name; defaults to Table 2."""
    active: tuple[str, ...] = COMMAND_NAMES
    """Commands that are sampled; the others stay at their ``fixed`` value."""
    fixed: dict = field(
        default_factory=lambda: {"vx": 0.0, "vy": 0.0, "wz": 0.0, "f": 2.0, "h_com": 0.0, "h_foot": 0.08}
    )
    """Value of each inactive command."""
    resample_interval_s: float = 10.0
    """Resampling period [s] (every env independently, counted from its last reset)."""


def robot_height_range(nominal_height: float, leg_length: float, requested: tuple[float, float]) -> tuple[float, float]:
    """Clip a requested h_com range [m] (offsets from nominal) to what the robot can reach.

    Args:
        nominal_height: Standing base height [m].
        leg_length: Thigh + calf length [m] (fully straight leg, hip to foot centre).
        requested: (min, max) offsets [m].
    """
    low = max(requested[0], -0.4 * nominal_height)
    high = min(requested[1], leg_length - 0.05 - nominal_height)
    if low > high:
        raise ValueError(f"h_com range {requested} leaves nothing the robot can reach ({low:.3f} > {high:.3f})")
    return low, high


class CommandSampler:
    """Per-env commands ``(N, 6)`` in :data:`COMMAND_NAMES` order, resampled on an interval.

    Args:
        num_envs: N.
        config: What to sample.
        control_dt: Control period [s] (to count the resampling interval in steps).
        generator: Torch random generator (its device is the sampler's device).
    """

    def __init__(self, num_envs: int, config: CommandConfig, *, control_dt: float, generator: torch.Generator):
        unknown = set(config.active) - set(COMMAND_NAMES)
        if unknown:
            raise ValueError(f"unknown command(s) {sorted(unknown)}; known: {COMMAND_NAMES}")
        for name in COMMAND_NAMES:
            lo, hi = config.ranges[name]
            if not lo <= hi:
                raise ValueError(f"command range of {name!r} is empty: {(lo, hi)}")
        dev = generator.device
        self.generator = generator
        active = torch.tensor([n in config.active for n in COMMAND_NAMES], device=dev)
        low = torch.tensor([config.ranges[n][0] for n in COMMAND_NAMES], device=dev)
        high = torch.tensor([config.ranges[n][1] for n in COMMAND_NAMES], device=dev)
        fixed = torch.tensor([config.fixed[n] for n in COMMAND_NAMES], device=dev)
        self.low = torch.where(active, low, fixed)
        self.high = torch.where(active, high, fixed)
        self.interval_steps = max(1, round(config.resample_interval_s / control_dt))
        self.commands = torch.zeros(num_envs, len(COMMAND_NAMES), device=dev)
        """``(N, 6)`` current commands."""
        self.steps_since = torch.zeros(num_envs, dtype=torch.long, device=dev)

    def resample(self, mask: torch.Tensor, uniform: torch.Tensor | None = None) -> None:
        """Draw new commands for the envs in ``mask`` ``(N,)`` (in place; no host sync).

        ``uniform`` ``(N, 6)`` are pre-drawn U(0, 1) numbers (for CUDA-graph replay); drawn here if ``None``.
        """
        u = uniform if uniform is not None else self.draw()
        self.commands.copy_(torch.where(mask[:, None], self.low + u * (self.high - self.low), self.commands))
        self.steps_since.masked_fill_(mask, 0)

    def draw(self) -> torch.Tensor:
        """``(N, 6)`` fresh U(0, 1) numbers from the sampler's generator."""
        return torch.rand(self.commands.shape, generator=self.generator, device=self.commands.device)

    def step(self, uniform: torch.Tensor | None = None) -> None:
        """Count one control step and resample the envs whose interval has elapsed (see :meth:`resample`)."""
        self.steps_since += 1
        self.resample(self.steps_since >= self.interval_steps, uniform)

    def __getitem__(self, name: str) -> torch.Tensor:
        """``(N,)`` view of one command by name."""
        return self.commands[:, COMMAND_NAMES.index(name)]
