"""Terrains for :class:`~wlocomotion.sim.BatchedWorld`: flat ground, per-world slopes, rough heightfields.

Every world gets its *own* ground shape (it is part of the replicated world template), so per-world
friction can be set on both the feet and the ground; MuJoCo combines two geoms' friction with
``max()``, and a shared high-friction ground would silently make foot friction irrelevant.

Frames: the world frame is z-up. A slope of angle α and heading ψ rises along the horizontal unit
vector (cos ψ, sin ψ): ground height ``z = tan α · (x cos ψ + y sin ψ)``; it passes through the world
origin, where the robot starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

__all__ = ["Terrain"]


@dataclass(frozen=True)
class Terrain:
    """A terrain description; build one with :meth:`flat`, :meth:`slope`, :meth:`rough` or :meth:`hill`.

    Attributes:
        kind: ``"flat"``, ``"slope"``, ``"rough"`` or ``"hill"`` (the last two are heightfields).
        slope_deg: Slope angle [deg], a float (shared) or a tuple with one entry per world.
        heading: Uphill direction [rad] in the world x-y plane, float or per-world tuple.
        heights: For heightfields: the ``(rows, cols)`` elevation grid [m]; rows run along y, columns along x.
        size: For heightfields: edge length of the square heightfield [m], centred on the origin.
    """

    kind: str = "flat"
    slope_deg: float | tuple[float, ...] = 0.0
    heading: float | tuple[float, ...] = 0.0
    heights: np.ndarray | None = field(default=None, compare=False)
    size: float = 0.0

    # ------------------------------------------------------------------ constructors
    @staticmethod
    def flat() -> Terrain:
        """Flat ground at z = 0."""
        return Terrain(kind="flat")

    @staticmethod
    def slope(degrees, heading=0.0) -> Terrain:
        """An inclined plane through the origin.

        Args:
            degrees: Slope angle [deg] in [0, 60): one float for all worlds, or a sequence/tensor with
                one value per world.
            heading: Uphill direction [rad] (0 = uphill along +x), float or one value per world.

        Raises:
            ValueError: If an angle is outside [0, 60) degrees or not finite.
        """
        deg = _as_tuple_or_float(degrees, "degrees")
        head = _as_tuple_or_float(heading, "heading")
        for d in deg if isinstance(deg, tuple) else (deg,):
            if not (math.isfinite(d) and 0.0 <= d < 60.0):
                raise ValueError(f"slope degrees must be finite and in [0, 60), got {d}")
        return Terrain(kind="slope", slope_deg=deg, heading=head)

    @staticmethod
    def rough(*, size: float = 8.0, resolution: float = 0.1, amplitude: float = 0.04, seed: int = 0) -> Terrain:
        """A random rough heightfield (smoothed uniform noise), flattened around the origin.

        Args:
            size: Edge length of the square terrain [m].
            resolution: Grid spacing [m].
            amplitude: Peak-to-peak height of the bumps [m].
            seed: Random seed of the height grid (the same grid is used in every world).

        Raises:
            ValueError: On a non-positive size/resolution, a negative amplitude, or fewer than 4 cells.
        """
        if size <= 0 or resolution <= 0 or amplitude < 0:
            raise ValueError(
                f"rough terrain needs size > 0, resolution > 0, amplitude >= 0; got {size}, {resolution}, {amplitude}"
            )
        n = int(round(size / resolution)) + 1
        if n < 4:
            raise ValueError(f"rough terrain with size={size} and resolution={resolution} has only {n} cells per side")
        rng = np.random.default_rng(seed)
        h = rng.uniform(0.0, 1.0, (n, n))
        k = np.ones(3) / 3.0  # 3x3 box blur so that single-cell spikes do not snag the feet
        h = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 0, h)
        h = np.apply_along_axis(lambda r: np.convolve(r, k, mode="same"), 1, h)
        h = (h - h.min()) / max(h.max() - h.min(), 1e-9) * amplitude
        xs = np.linspace(-size / 2, size / 2, n)
        r = np.hypot(*np.meshgrid(xs, xs))
        h = h * np.clip((r - 0.5) / 0.5, 0.0, 1.0)  # flat 0.5 m pad under the spawn point
        return Terrain(kind="rough", heights=h.astype(np.float32), size=float(size))

    @staticmethod
    def hill(
        *, slope_deg: float = 5.0, start: float = 1.0, ramp: float = 2.5, plateau: float = 2.5, resolution: float = 0.05
    ) -> Terrain:
        """A hill course along +x (the thesis' Figure 24 experiment): flat, ascent, flat top, descent, flat.

        The ascent begins ``start`` m ahead of the origin (where the robot starts, facing +x), climbs at
        ``slope_deg`` for ``ramp`` m (horizontal), stays level for ``plateau`` m and descends at the
        same angle for ``ramp`` m. Built as a heightfield, the same in every world and constant along y.

        Raises:
            ValueError: On a slope outside (0, 45) degrees or non-positive lengths.
        """
        if not 0.0 < slope_deg < 45.0:
            raise ValueError(f"hill slope_deg must be in (0, 45), got {slope_deg}")
        if min(ramp, plateau, resolution) <= 0 or start < 0:
            raise ValueError(
                f"hill needs start >= 0 and ramp, plateau, resolution > 0; got {start}, {ramp}, {plateau}, {resolution}"
            )
        end = start + 2 * ramp + plateau
        size = 2.0 * (end + 1.5)
        n = int(round(size / resolution)) + 1
        xs = np.linspace(-size / 2, size / 2, n)
        top = math.tan(math.radians(slope_deg)) * ramp
        profile = np.interp(xs, [start, start + ramp, start + ramp + plateau, end], [0.0, top, top, 0.0])
        return Terrain(kind="hill", heights=np.tile(profile, (n, 1)).astype(np.float32), size=float(size))

    @property
    def is_heightfield(self) -> bool:
        """True for the heightfield terrains (``"rough"``, ``"hill"``)."""
        return self.kind in ("rough", "hill")

    @property
    def course_end_x(self) -> float | None:
        """For a hill course: x [m] where its descent meets the ground again (the column after the last raised
        one of the heightfield, whose columns run along x); None for every other terrain."""
        if self.kind != "hill":
            return None
        profile = self.heights[0]
        last = min(int(np.nonzero(profile > 1e-6)[0][-1]) + 1, profile.shape[0] - 1)
        return float(np.linspace(-self.size / 2, self.size / 2, profile.shape[0])[last])

    # ------------------------------------------------------------------ per-world values
    def per_world(self, num_worlds: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Slope angle [rad] and heading [rad] of every world, each ``(num_worlds,)`` float32 (CPU)."""
        out = []
        for name, value in (("slope degrees", self.slope_deg), ("heading", self.heading)):
            if isinstance(value, tuple):
                if len(value) != num_worlds:
                    raise ValueError(f"terrain {name} has {len(value)} per-world values for {num_worlds} worlds")
                t = torch.tensor(value, dtype=torch.float32)
            else:
                t = torch.full((num_worlds,), float(value), dtype=torch.float32)
            out.append(t)
        return torch.deg2rad(out[0]), out[1]

    def ground_quat_xyzw(self, num_worlds: int) -> torch.Tensor:
        """Orientation of each world's ground plane (its local z is the ground normal), ``(num_worlds, 4)`` xyzw."""
        alpha, psi = self.per_world(num_worlds)
        # rotate by alpha about the horizontal axis (-sin psi, cos psi, 0): +x tilts up when psi = 0
        axis = torch.stack([-torch.sin(psi), torch.cos(psi), torch.zeros_like(psi)], dim=-1)
        half = -alpha / 2  # a positive rotation about that axis would tilt the uphill side down
        return torch.cat([axis * torch.sin(half)[:, None], torch.cos(half)[:, None]], dim=-1)

    def height_at(
        self, xy: torch.Tensor, alpha: torch.Tensor, psi: torch.Tensor, heights: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Ground height [m] under points ``xy`` ``(N, 2)`` given per-world slope ``alpha``, ``psi`` ``(N,)``.

        ``heights`` is :attr:`heights` as a tensor on ``xy``'s device (pass it to avoid a copy per call).
        """
        if self.is_heightfield:
            h = torch.as_tensor(self.heights, device=xy.device) if heights is None else heights
            return self._hfield_height(xy, h)
        return torch.tan(alpha) * (xy[:, 0] * torch.cos(psi) + xy[:, 1] * torch.sin(psi))

    def _hfield_height(self, xy: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        n = h.shape[0]
        u = ((xy + self.size / 2) / self.size * (n - 1)).clamp(0, n - 1 - 1e-4)
        c0, r0 = u[:, 0].floor().long(), u[:, 1].floor().long()
        fx, fy = u[:, 0] - c0, u[:, 1] - r0
        h00, h01 = h[r0, c0], h[r0, c0 + 1]
        h10, h11 = h[r0 + 1, c0], h[r0 + 1, c0 + 1]
        return (h00 * (1 - fx) + h01 * fx) * (1 - fy) + (h10 * (1 - fx) + h11 * fx) * fy


def _as_tuple_or_float(value, name):
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().tolist()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return tuple(float(v) for v in value)
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"terrain {name} must be a number or a sequence of numbers, got {value!r}") from None
