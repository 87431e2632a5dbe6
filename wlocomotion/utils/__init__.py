"""Helpers shared by several layers (no simulator, no TorchRL): :mod:`.distributed` (data-parallel collectives),
:mod:`.capture` (no garbage collection while a CUDA graph records), :mod:`.figures` (small PNGs)."""
