"""Throughput of the simulation stack, layer by layer, against raw captured Newton stepping.

For each world count it measures world-steps/s (one world-step = one 100 Hz control step of one
world = ``substeps`` physics steps) of:

* ``raw``        the same Newton model and SolverMuJoCo, the substeps captured in one Warp graph;
* ``world``      ``BatchedWorld.step`` (targets copy, graph with contact sensor and NaN guard);
* ``env_inner``  ``TrotEnv._step``: the env's own work (action processing, observations, reward, done
                 flags, output TensorDict) without TorchRL's ``EnvBase.step`` wrapper;
* ``env``        ``TrotEnv.step``, what users call (the wrapper adds key checks and the "next" nesting);
* ``env_eager``  (CUDA) ``TrotEnv.step`` with ``compile_step=False``: the env's torch work recorded as
                 its eager kernels instead of ``torch.compile``'s fused ones (the path before compiling);
* ``collector``  a torchrl ``Collector`` with a zero-action policy over ``TrotEnv`` (incl. partial resets);
* ``reset``      ``TrotEnv.step_and_maybe_reset``: the step and TorchRL's ``maybe_reset`` (a host read of
                 ``done`` every step), what a collector runs per step;
* ``masked``     the same with ``masked_reset`` (a masked reset on every step, no host read; recorded as CUDA
                 graphs on CUDA), and ``collector_masked`` the ``Collector`` over that env.

All robots stand on flat ground with zero action (the reference setting of docs/design.md).

Usage::

    python benchmarks/bench_env.py --device cpu --num-worlds 64 256 1024
    python benchmarks/bench_env.py --device cuda --num-worlds 1024 4096 8192 --out docs/results/bench_gpu.md
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))

import torch  # noqa: E402
import warp as wp  # noqa: E402

wp.config.log_level = wp.LOG_WARNING  # Warp 1.19: quiet does nothing, this silences the module loads

from tensordict.nn import TensorDictModule  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402

from wlocomotion.envs import TrotEnv  # noqa: E402


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


REPEATS = 5
"""Each rate is the best of this many interleaved timed runs (noise only ever slows a run down)."""


def _raw_graph(world):
    """Capture only the physics substeps of ``world``'s own model/solver (no sensor, no guard)."""
    s0, s1 = world.state_0, world.state_1

    def substeps():
        a, b = s0, s1
        for _ in range(world.substeps):
            a.clear_forces()
            world.solver.step(a, b, world.control, None, world.sim_dt)
            a, b = b, a
        if world.substeps % 2:
            s0.assign(a)

    with wp.ScopedDevice(world._wp_device):
        substeps()
        with wp.ScopedCapture() as cap:
            substeps()
    return cap.graph


def bench(num_worlds: int, device: str, steps: int, repeats: int = REPEATS) -> dict:
    env = TrotEnv(num_worlds, device=device, seed=0, episode_length_s=1e6)
    world, dev = env.world, env.device
    targets = world.default_joint_pos.expand(num_worlds, -1).contiguous()
    zero = torch.zeros(num_worlds, 12, device=dev)
    holder = {"td": env.reset().set("action", zero)}
    graph = _raw_graph(world)

    def env_step():
        holder["td"] = env.step(holder["td"])["next"].set("action", zero)

    eager = None
    if dev.type == "cuda":  # the same env with its step's torch work recorded uncompiled
        eager = TrotEnv(num_worlds, device=device, seed=0, episode_length_s=1e6)
        eager.compile_step = False
        holder["eager"] = eager.reset().set("action", zero)

    def eager_step():
        holder["eager"] = eager.step(holder["eager"])["next"].set("action", zero)

    masked = TrotEnv(num_worlds, device=device, seed=0, episode_length_s=1e6)
    masked.masked_reset = True
    holder["masked"] = masked.reset().set("action", zero)

    def with_reset(e, key):
        def step():
            _, root = e.step_and_maybe_reset(holder[key])
            holder[key] = root.set("action", zero)

        return step

    policy = TensorDictModule(lambda obs: torch.zeros(obs.shape[0], 12, device=obs.device), ["policy"], ["action"])
    frames = num_worlds * max(steps // 4, 1)
    collectors = [
        Collector(
            e, policy, frames_per_batch=frames, total_frames=-1, env_device=dev, policy_device=dev, trust_policy=True
        )
        for e in (env, masked)
    ]
    batches, masked_batches = (iter(c) for c in collectors)
    layers = {
        "raw": (lambda: wp.capture_launch(graph), steps, num_worlds),
        "world": (lambda: world.step(targets), steps, num_worlds),
        # the env's work without TorchRL's EnvBase.step wrapper, to attribute the env's overhead
        "env_inner": (lambda: env._step(holder["td"]), steps, num_worlds),
        "env": (env_step, steps, num_worlds),
        **({"env_eager": (eager_step, steps, num_worlds)} if eager is not None else {}),
        "collector": (lambda: next(batches), 1, frames),
        "reset": (with_reset(env, "td"), steps, num_worlds),
        "masked": (with_reset(masked, "masked"), steps, num_worlds),
        "collector_masked": (lambda: next(masked_batches), 1, frames),
    }
    out = {"worlds": num_worlds, **{k: 0.0 for k in layers}}
    for fn, n, _ in layers.values():  # warm-up
        for _ in range(max(1, n // 10)):
            fn()
    for _ in range(repeats):  # interleaved, so slow drifts of the machine hit every layer alike
        for k, (fn, n, per) in layers.items():
            _sync(dev)
            t0 = time.perf_counter()
            for _ in range(n):
                fn()
            _sync(dev)
            out[k] = max(out[k], per * n / (time.perf_counter() - t0))
    for c in collectors:
        c.shutdown()
    return out


COLUMNS = {
    "raw": "raw Newton",
    "world": "BatchedWorld.step",
    "env_inner": "TrotEnv._step",
    "env": "TrotEnv.step",
    "env_eager": "TrotEnv.step uncompiled",
    "collector": "Collector",
    "reset": "step + TorchRL reset",
    "masked": "step + masked reset",
    "collector_masked": "Collector, masked reset",
}
RATIOS = {
    "world": "world/raw",
    "env": "env/raw",
    "env_eager": "uncompiled/raw",
    "collector": "collector/raw",
    "reset": "reset/raw",
    "masked": "masked/raw",
    "collector_masked": "collector masked/raw",
}


def table(rows: list[dict], device: str) -> str:
    """The markdown table of ``rows`` (:func:`bench`'s results): each layer's world-steps/s and its ratio to raw."""
    name = torch.cuda.get_device_name() if device.startswith("cuda") else platform.processor() or platform.machine()
    rates = [k for k in COLUMNS if k in rows[0]]
    ratios = [k for k in RATIOS if k in rows[0]]
    lines = [
        f"device: {device} ({name}), torch {torch.__version__}, warp {wp.__version__}; "
        f"world-steps/s (one world-step = one 100 Hz control step = 2 physics steps of 5 ms)",
        "",
        "| worlds | " + " | ".join(COLUMNS[k] for k in rates) + " | " + " | ".join(RATIOS[k] for k in ratios) + " |",
        "|---:|" + "---:|" * (len(rates) + len(ratios)),
    ]
    for r in rows:
        lines.append(
            f"| {r['worlds']} | "
            + " | ".join(f"{r[k]:,.0f}" for k in rates)
            + " | "
            + " | ".join(f"{r[k] / r['raw']:.3f}" for k in ratios)
            + " |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-worlds", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--steps", type=int, default=200, help="timed control steps per layer")
    p.add_argument("--repeats", type=int, default=REPEATS, help="interleaved timed runs per layer (best is kept)")
    p.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    args = p.parse_args(argv)
    rows = []
    for n in args.num_worlds:
        rows.append(bench(n, args.device, args.steps, args.repeats))
        print(
            f"{n} worlds: " + ", ".join(f"{k}={v:,.0f}" for k, v in rows[-1].items() if k != "worlds"), file=sys.stderr
        )
    text = table(rows, args.device)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
