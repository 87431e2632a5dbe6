"""Helpers shared by several layers (no simulator, no TorchRL): :mod:`.distributed` (data-parallel collectives)."""
