"""Data-parallel training over ``torch.distributed`` (launched by ``torchrun``), as rsl_rl and Isaac Lab do.

Every rank steps its own batch of worlds on its own device; the trainers call the helpers below so
that the ranks stay identical: parameters are broadcast from rank 0 at the start, gradients are
averaged with one all-reduce per optimiser step, scalars (KL, metrics, stop flags) are averaged or
max-reduced, and observation-normaliser statistics are merged over all ranks' samples. With one
process (or no process group) every helper is a no-op, so the same code is the single-GPU path.

Launch: ``torchrun --nproc-per-node K recipes/ppo_teacher.py --distributed`` (NCCL on CUDA, with
``NCCL_NVLS_ENABLE=0`` on NVLink machines; gloo on CPU). Multi-node runs use torchrun's rendezvous
arguments (``--nnodes``, ``--rdzv-backend c10d``, ``--rdzv-endpoint HOST:PORT``).
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist

__all__ = [
    "init_from_env",
    "is_distributed",
    "rank",
    "world_size",
    "broadcast_module",
    "all_reduce_grads",
    "mean_tensor",
    "mean_scalars",
    "any_flag",
    "merged_moments",
]


def init_from_env(device: str) -> tuple[str, int, int]:
    """Initialise the process group from torchrun's variables; returns ``(device, rank, world_size)``.

    ``device="cuda"`` becomes ``cuda:<LOCAL_RANK>``; the backend is NCCL on CUDA and gloo on CPU.

    Raises:
        ValueError: If the torchrun variables are missing.
    """
    missing = [k for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK") if k not in os.environ]
    if missing:
        raise ValueError(
            f"--distributed needs torchrun's environment ({', '.join(missing)} unset); "
            "launch with `torchrun --nproc-per-node K ...`"
        )
    local = int(os.environ["LOCAL_RANK"])
    if device.startswith("cuda"):
        device = f"cuda:{local}"
        torch.cuda.set_device(local)
        os.environ.setdefault("NCCL_NVLS_ENABLE", "0")
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    return device, dist.get_rank(), dist.get_world_size()


def is_distributed() -> bool:
    """True inside an initialised process group of more than one rank."""
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def rank() -> int:
    """This process's rank (0 without a process group)."""
    return dist.get_rank() if dist.is_available() and dist.is_initialized() else 0


def world_size() -> int:
    """Number of ranks (1 without a process group)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def broadcast_module(module: torch.nn.Module) -> None:
    """Copy rank 0's parameters and buffers to every rank."""
    if is_distributed():
        for t in list(module.parameters()) + list(module.buffers()):
            dist.broadcast(t.data, src=0)


def all_reduce_grads(params) -> None:
    """Average the gradients of ``params`` over the ranks (one flattened all-reduce)."""
    if not is_distributed():
        return
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= dist.get_world_size()
    offset = 0
    for g in grads:
        g.copy_(flat[offset : offset + g.numel()].view_as(g))
        offset += g.numel()


def mean_scalars(values: dict[str, float], device) -> dict[str, float]:
    """Average a dict of floats over the ranks (same keys on every rank)."""
    if not is_distributed() or not values:
        return values
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t)
    t /= dist.get_world_size()
    return dict(zip(keys, t.tolist()))


def mean_tensor(t: torch.Tensor) -> torch.Tensor:
    """``t`` averaged over the ranks (a new tensor; no host read)."""
    if not is_distributed():
        return t
    out = t.clone()
    dist.all_reduce(out)
    return out / dist.get_world_size()


def any_flag(flag: bool, device) -> bool:
    """True on every rank if ``flag`` is True on any rank."""
    if not is_distributed():
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def merged_moments(x: torch.Tensor) -> tuple[float, torch.Tensor, torch.Tensor]:
    """Sample count, mean and (biased) variance of ``x`` ``(M, D)`` over all ranks' samples."""
    n = float(x.shape[0])
    mean, sq = x.mean(0), (x * x).mean(0)
    if not is_distributed():
        return n, mean, sq - mean * mean
    packed = torch.cat([torch.tensor([n], device=x.device, dtype=x.dtype), mean * n, sq * n])
    dist.all_reduce(packed)
    d = x.shape[1]
    total = float(packed[0])
    mean = packed[1 : 1 + d] / total
    return total, mean, (packed[1 + d :] / total - mean * mean).clamp_min(0.0)
