"""``gc_paused`` and ``GCSafeCudaGraphModule``: no Python garbage collection while a CUDA graph records.

A collection inside a capture can finalize an older Warp ``Graph`` or torch ``CUDAGraph`` (of an env
that was dropped), and their destructors call ``cudaGraphDestroy``, which a stream capture does not
allow: the capture fails (Warp's CUDA error 901, torch's "operation not permitted when stream is
capturing") or, in Warp's case, the destroy is recorded into the new graph and corrupts it. Newton and
mjlab pause the collector around their captures for the same reason; neither exports a helper.
"""

from __future__ import annotations

import contextlib
import gc

from tensordict.nn import CudaGraphModule

__all__ = ["GCSafeCudaGraphModule", "gc_paused"]


@contextlib.contextmanager
def gc_paused(collect: bool = True):
    """Collect once (``collect``), so that what is already garbage goes before the capture, then keep the
    collector off until the block ends; it is turned back on only if it was on before."""
    if collect:
        gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class GCSafeCudaGraphModule(CudaGraphModule):
    """tensordict's ``CudaGraphModule`` with the collector paused (:func:`gc_paused`) during the call that
    records the graph (the one after ``warmup - 1`` eager calls, on CUDA only); the other calls are
    tensordict's own, so a replay never pays for a collection."""

    def __init__(self, module, warmup: int = 2, **kwargs):
        super().__init__(module, warmup=warmup, **kwargs)
        self._records_on_call = warmup - 1  # tensordict records when its counter reaches warmup - 1

    def __call__(self, *args, **kwargs):
        if self._has_cuda and self.counter == self._records_on_call:
            with gc_paused():
                return super().__call__(*args, **kwargs)
        return super().__call__(*args, **kwargs)
