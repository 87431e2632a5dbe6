"""Optimizers of the trainers."""

from __future__ import annotations

import torch

__all__ = ["gradient_step", "make_adam"]


def make_adam(params, lr: float, device: torch.device | str) -> torch.optim.Adam:
    """Adam on the fused kernel with a 0-dim tensor learning rate, capturable on CUDA (so that its
    step can be recorded in a CUDA graph, and a rate updated in place on the device takes effect)."""
    capturable = torch.device(device).type == "cuda"
    return torch.optim.Adam(params, lr=torch.tensor(float(lr), device=device), fused=True, capturable=capturable)


def gradient_step(optim: torch.optim.Optimizer, loss: torch.Tensor, params=None, all_reduce_grads=None) -> None:
    """One optimiser step on ``loss``: clear the gradients, backpropagate, average them over the data-parallel
    ranks with ``all_reduce_grads(params)`` where given, step. No host read (it runs inside recorded graphs)."""
    optim.zero_grad(set_to_none=True)
    loss.backward()
    if all_reduce_grads is not None:
        all_reduce_grads(params)
    optim.step()
