"""``gc_paused``: garbage made before a CUDA-graph capture is collected before it, none is collected during it
(a finalizer that destroys an old graph inside a capture breaks the capture), and the collector comes back."""

import gc
import weakref

import pytest
import torch

from wlocomotion.utils.capture import GCSafeCudaGraphModule, gc_paused


class _Cycle:
    def __init__(self):
        self.me = self  # only the cyclic collector frees it


def test_garbage_from_before_goes_first_and_none_is_collected_inside():
    old = weakref.ref(_Cycle())  # unreachable at once, alive until a collection
    assert old() is not None
    with gc_paused():
        assert old() is None  # collected on entry
        assert not gc.isenabled()
        inside = weakref.ref(_Cycle())
        threshold = gc.get_threshold()[0]
        for _ in range(10 * threshold):  # allocations that would trigger several automatic collections
            _Cycle()
        assert inside() is not None
    assert gc.isenabled()
    gc.collect()
    assert inside() is None


def test_the_collector_stays_off_if_it_was_off_and_comes_back_after_an_error():
    gc.disable()
    try:
        with gc_paused(collect=False):
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()
    try:
        with gc_paused():
            raise ValueError("inside")
    except ValueError:
        pass
    assert gc.isenabled()


@pytest.mark.skipif(torch.cuda.is_available(), reason="the pass-through of a machine without CUDA")
def test_the_module_passes_through_without_cuda():
    calls = []
    with pytest.warns(UserWarning, match="without CUDA"):
        module = GCSafeCudaGraphModule(lambda x: calls.append(x) or x * 2, warmup=2)
    assert [module(i) for i in range(4)] == [0, 2, 4, 6]
    assert calls == [0, 1, 2, 3] and gc.isenabled()
