"""Optimizers of the trainers."""

from __future__ import annotations

import torch

__all__ = ["make_adam"]


def make_adam(params, lr: float, device: torch.device | str) -> torch.optim.Adam:
    """Adam on the fused kernel with a 0-dim tensor learning rate, capturable on CUDA (so that its
    step can be recorded in a CUDA graph, and a rate updated in place on the device takes effect)."""
    capturable = torch.device(device).type == "cuda"
    return torch.optim.Adam(params, lr=torch.tensor(float(lr), device=device), fused=True, capturable=capturable)
