"""``gc_paused``: garbage made before a CUDA-graph capture is collected before it, none is collected during it
(a finalizer that destroys an old graph inside a capture breaks the capture), and the collector comes back."""

import contextlib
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


def test_only_the_recording_call_collects(monkeypatch):
    """A collection costs tens of ms in a process that holds a simulator and compiled kernels: it must happen
    once, before the capture, and never on the replays (or, without CUDA, on the pass-through calls)."""
    collections, gc_on = [], []
    monkeypatch.setattr(gc, "collect", lambda *args: collections.append(args) or 0)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    x = torch.zeros(3, device=device)

    def step(x):
        gc_on.append(gc.isenabled())
        return x + 1

    with pytest.warns(UserWarning, match="without CUDA") if device == "cpu" else contextlib.nullcontext():
        module = GCSafeCudaGraphModule(step, warmup=2, device=device)
    outs = [module(x + i) for i in range(6)]
    assert [out.tolist() for out in outs] == [[i + 1.0] * 3 for i in range(6)]
    if device == "cpu":
        assert collections == [] and gc_on == [True] * 6
    else:  # one eager warm-up call, then the recording call (one eager run, one captured), then replays
        assert len(collections) == 1 and gc_on == [True, False, False]
    assert gc.isenabled()
