"""Throughput of the simulation stack, layer by layer, against raw captured Newton stepping.

For each world count it measures world-steps/s (one world-step = one 100 Hz control step of one
world = ``substeps`` physics steps) of:

* ``raw``        the same Newton model and SolverMuJoCo, the substeps captured in one Warp graph;
* ``world``      ``BatchedWorld.step`` (targets copy, graph with contact sensor and NaN guard);
* ``env_inner``  ``TrotEnv._step``: the env's own work (action processing, observations, reward, done
                 flags, output TensorDict) without TorchRL's ``EnvBase.step`` wrapper;
* ``env``        ``TrotEnv.step``, what users call (the wrapper adds key checks and the "next" nesting);
* ``collector``  a torchrl ``Collector`` with a zero-action policy over ``TrotEnv`` (incl. partial resets).

All robots stand on flat ground with zero action (the reference setting of shared/DESIGN.md).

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

wp.config.quiet = True

from tensordict import TensorDict  # noqa: E402
from tensordict.nn import TensorDictModule  # noqa: E402
from torchrl.collectors import Collector  # noqa: E402

from wlocomotion.envs import TrotEnv  # noqa: E402


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


REPEATS = 3
"""Each rate is the best of this many timed runs (the machine's noise only ever slows a run down)."""


def _rate(fn, n_worlds: int, steps: int, device: torch.device, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    best = 0.0
    for _ in range(REPEATS):
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        _sync(device)
        best = max(best, n_worlds * steps / (time.perf_counter() - t0))
    return best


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


def bench(num_worlds: int, device: str, steps: int) -> dict:
    env = TrotEnv(num_worlds, device=device, seed=0, episode_length_s=1e6)
    world, dev = env.world, env.device
    targets = world.default_joint_pos.expand(num_worlds, -1).contiguous()
    td = env.reset()
    zero = torch.zeros(num_worlds, 12, device=dev)
    warm = max(5, steps // 10)
    out = {"worlds": num_worlds}
    graph = _raw_graph(world)
    out["raw"] = _rate(lambda: wp.capture_launch(graph), num_worlds, steps, dev, warm)
    out["world"] = _rate(lambda: world.step(targets), num_worlds, steps, dev, warm)
    holder = {"td": td.set("action", zero)}

    def env_step():
        holder["td"] = env.step(holder["td"])["next"].set("action", zero)

    out["env"] = _rate(env_step, num_worlds, steps, dev, warm)
    # the same work without TorchRL's EnvBase.step wrapper, to attribute the env's overhead
    out["env_inner"] = _rate(lambda: env._step(holder["td"]), num_worlds, steps, dev, warm)
    policy = TensorDictModule(lambda obs: torch.zeros(obs.shape[0], 12, device=obs.device), ["policy"], ["action"])
    frames = num_worlds * max(steps // 4, 1)
    collector = Collector(env, policy, frames_per_batch=frames, total_frames=-1, env_device=dev, policy_device=dev)
    it = iter(collector)
    next(it)  # warm-up batch
    out["collector"] = _rate(lambda: next(it), frames, 1, dev, 0)
    collector.shutdown()
    return out


def table(rows: list[dict], device: str) -> str:
    name = torch.cuda.get_device_name() if device.startswith("cuda") else platform.processor() or platform.machine()
    lines = [
        f"device: {device} ({name}), torch {torch.__version__}, warp {wp.__version__}; "
        f"world-steps/s (one world-step = one 100 Hz control step = 2 physics steps of 5 ms)",
        "",
        "| worlds | raw Newton | BatchedWorld.step | TrotEnv._step | TrotEnv.step | Collector | world/raw | env/raw | collector/raw |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['worlds']} | {r['raw']:,.0f} | {r['world']:,.0f} | {r['env_inner']:,.0f} | {r['env']:,.0f} | {r['collector']:,.0f} "
            f"| {r['world'] / r['raw']:.3f} | {r['env'] / r['raw']:.3f} | {r['collector'] / r['raw']:.3f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-worlds", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--steps", type=int, default=200, help="timed control steps per layer")
    p.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    args = p.parse_args(argv)
    rows = []
    for n in args.num_worlds:
        rows.append(bench(n, args.device, args.steps))
        print(f"{n} worlds: " + ", ".join(f"{k}={v:,.0f}" for k, v in rows[-1].items() if k != "worlds"), file=sys.stderr)
    text = table(rows, args.device)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
