"""Throughput of the learning loops, the eager reference path against the fast path, side by side.

For the PPO teacher (GaitTrotEnv, the recipe's settings: 4096 envs × 24 steps on CUDA, Table 3's
update) and for TD3 (SpotDogSlopeEnv on 9°, the recipe's settings: 256 envs × 8 steps, mini-batch 256,
0.25 updates per transition) it times every iteration split into collection and update, each closed
by a device synchronisation, after warm-up iterations (which include the CUDA-graph capture), and
reports the median iteration:

* ``collect ms`` / ``update ms`` — the collector's batch / the update (PPO: GAE + 5 epochs × 4
  mini-batches; TD3: the batch's critic, actor and target updates);
* ``env-steps/s`` — batch size / (collect + update), end to end;
* ``updates/s`` — gradient steps per second of update time (PPO: mini-batch steps; TD3: critic updates);
* ``peak MiB`` — peak CUDA memory allocated during the path (CUDA only).

Each path runs on a fresh env of the same settings, one after the other, in one process, so the ratio
compares like with like on one card. ``eager`` is the code before: ``fast_update=False`` (the
per-mini-batch loop with host reads, one ``ReplayBuffer.sample`` per TD3 update) and the env step's
torch work recorded uncompiled (``compile_step=False``); ``fast`` is the default (device-side updates, CUDA graphs
on CUDA); ``fast_masked_reset`` is the fast path with the env's masked reset on every step
(``LocomotionEnv.masked_reset``) instead of TorchRL's ``maybe_reset``, which reads ``done.any()`` back to the host
every step; ``fast_tf32`` is the fast path with TF32 matrix products (the teacher recipe's default on CUDA), and
``fast_masked_reset_tf32`` both; the ``_compiled`` paths add the compiled losses (``compile_update``: PPO's
mini-batch loss and KL, TD3's critic and actor objectives). ``--profile [PATH]`` adds a
``torch.profiler`` summary of that path's timed iterations (``fast`` when no path is given; its host time by
region too: TorchRL's labels ``Collector.policy``, ``EnvBase.step``, ... and ``bench.collect``/``bench.update``).

``--no-sim`` times the updates alone: the batches are random observations of the envs' shapes
(:data:`SYNTHETIC`) with the policy's own actions, made on the device, so neither Warp nor Newton is
needed; ``collect ms`` is then 0 and ``env-steps/s`` is batch / update time, the ceiling the update
puts on the loop.

Usage::

    python benchmarks/bench_train.py --device cpu --num-envs 64 --td3-envs 16 --iterations 3
    python benchmarks/bench_train.py --device cuda --out docs/results/bench_train_h100.md --profile
    python benchmarks/bench_train.py --device cuda --no-sim --out docs/results/bench_update_h100.md
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import tempfile
import time
import traceback
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

PATHS = (
    "eager",
    "fast",
    "fast_masked_reset",
    "fast_tf32",
    "fast_masked_reset_tf32",
    "fast_masked_reset_compiled",
    "fast_masked_reset_tf32_compiled",
)

SYNTHETIC = {
    "ppo": ({"policy": 57, "privileged": 22}, 12, 4.0),
    "td3": ({"observation": 11}, 12, 1.0),
}
"""Per loop: observation groups and their sizes, action size and action bound of its env (GaitTrotEnv,
SpotDogSlopeEnv on 9°); ``tests/test_bench_tools.py`` checks them against the envs."""


class SpecEnv:
    """What the trainers read from an env (specs, device, size) with no simulator behind it (``--no-sim``)."""

    def __init__(self, algo: str, num_envs: int, device: str):
        import torch
        from torchrl.data import Bounded, Composite, Unbounded

        groups, act, bound = SYNTHETIC[algo]
        self.device, self.num_envs, self.batch_size = torch.device(device), num_envs, torch.Size([num_envs])
        self.observation_spec = Composite(
            {k: Unbounded((num_envs, d), device=device) for k, d in groups.items()}, shape=(num_envs,), device=device
        )
        self.action_spec_unbatched = Bounded(-bound, bound, (act,), device=device)
        self.action_spec = self.action_spec_unbatched.expand(num_envs, act)


class SyntheticBatches:
    """Stands in for the collector: ``(num_envs, steps)`` batches of standard-normal observations, the
    policy's actions (with ``loc``/``scale``/log-probability for PPO), rewards ~ N(0, 1) and 0.1 % done."""

    def __init__(self, env: SpecEnv, steps: int, policy):
        self.env, self.steps, self.policy = env, steps, policy

    def __iter__(self):
        return self

    def __next__(self):
        import torch
        from tensordict import TensorDict

        env, dev = self.env, self.env.device
        shape = (env.num_envs, self.steps)
        obs = {k: torch.randn(*shape, s.shape[-1], device=dev) for k, s in env.observation_spec.items()}
        done = torch.rand(*shape, 1, device=dev) < 1e-3
        nxt = {k: torch.randn_like(v) for k, v in obs.items()}
        nxt.update(reward=torch.randn(*shape, 1, device=dev), done=done, terminated=done.clone())
        nxt["truncated"] = torch.zeros_like(done)
        batch = TensorDict({**obs, "next": TensorDict(nxt, batch_size=shape)}, batch_size=shape, device=dev)
        with torch.no_grad():
            if self.policy is None:
                batch["action"] = env.action_spec_unbatched.rand(shape)
            else:
                self.policy(batch)
        return batch

    def shutdown(self) -> None:
        pass


def _sync(device) -> None:
    import torch

    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_loop(trainer, collector, update, warmup: int, iterations: int, profile=None, synthetic=False) -> dict:
    """Median collection and update seconds over ``iterations`` after ``warmup`` iterations
    (collection counts 0 s for ``synthetic`` batches: they stand in for the simulator, not time it)."""
    import torch

    dev = trainer.env.device
    it = iter(collector)
    collect, learn = [], []
    for i in range(warmup + iterations):
        if i == warmup and profile is not None:
            profile.__enter__()
        _sync(dev)
        t0 = time.perf_counter()
        with torch.profiler.record_function("bench.collect"):
            batch = next(it)
            _sync(dev)
        t1 = time.perf_counter()
        with torch.profiler.record_function("bench.update"):
            update(batch)
            _sync(dev)
        t2 = time.perf_counter()
        if i >= warmup:
            collect.append(0.0 if synthetic else t1 - t0)
            learn.append(t2 - t1)
    if profile is not None:
        profile.__exit__(None, None, None)
    collector.shutdown()
    peak = torch.cuda.max_memory_allocated(dev) / 2**20 if dev.type == "cuda" else float("nan")
    return {"collect_s": statistics.median(collect), "update_s": statistics.median(learn), "peak_mib": peak}


def bench_ppo(env, path: str, steps_per_env: int, warmup: int, iterations: int, profile=None) -> dict:
    from wlocomotion.training import PPOConfig, PPOTrainer

    cfg = PPOConfig(
        steps_per_env=steps_per_env,
        fast_update=path != "eager",
        compile_update=path.endswith("_compiled"),
        save_interval=10**9,
    )
    trainer = PPOTrainer(env, cfg, Path(tempfile.mkdtemp(prefix="bench_ppo_")))
    synthetic = isinstance(env, SpecEnv)
    collector = SyntheticBatches(env, steps_per_env, trainer.actor) if synthetic else trainer.make_collector()
    out = _time_loop(trainer, collector, trainer._update, warmup, iterations, profile, synthetic)
    out["frames"] = env.num_envs * steps_per_env
    out["updates"] = cfg.epochs * cfg.num_minibatches
    return out


def bench_td3(
    env, path: str, steps_per_env: int, warmup: int, iterations: int, profile=None, batch_size: int = 256
) -> dict:
    from wlocomotion.training.td3 import TD3Config, TD3Trainer

    frames = env.num_envs * steps_per_env
    cfg = TD3Config(
        steps_per_env=steps_per_env,
        init_random_steps=frames,
        batch_size=batch_size,
        fast_update=path != "eager",
        compile_update=path.endswith("_compiled"),
        save_interval=10**9,
    )
    trainer = TD3Trainer(env, cfg, Path(tempfile.mkdtemp(prefix="bench_td3_")))
    counts = []

    def update(batch):
        trainer.env_steps += frames
        trainer.store(batch)
        before = trainer.updates
        trainer._update()
        counts.append(trainer.updates - before)

    synthetic = isinstance(env, SpecEnv)
    collector = SyntheticBatches(env, steps_per_env, None) if synthetic else trainer.make_collector()
    out = _time_loop(trainer, collector, update, warmup, iterations, profile, synthetic)
    out["frames"] = frames
    out["updates"] = statistics.median(counts[warmup:])
    return out


def _row(algo: str, path: str, r: dict) -> dict:
    total = r["collect_s"] + r["update_s"]
    return {
        "algo": algo,
        "path": path,
        "collect_ms": 1e3 * r["collect_s"],
        "update_ms": 1e3 * r["update_s"],
        "sps": r["frames"] / total,
        "ups": r["updates"] / r["update_s"],
        "peak_mib": r["peak_mib"],
        "frames": r["frames"],
        "updates": r["updates"],
    }


def _mib(value: float) -> str:
    return "–" if math.isnan(value) else f"{value:,.0f}"


def table(rows: list[dict], device: str, settings: str) -> str:
    import torch

    try:
        import warp as wp

        versions = f"torch {torch.__version__}, warp {wp.__version__}"
    except ImportError:  # --no-sim runs where no simulator is installed
        versions = f"torch {torch.__version__}, no warp"
    name = torch.cuda.get_device_name() if device.startswith("cuda") else platform.processor() or platform.machine()
    lines = [
        f"device: {device} ({name}), {versions}; {settings}",
        "",
        "| loop | path | batch | collect ms | update ms | env-steps/s | updates/iter | updates/s | peak MiB | speed-up |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    base = {}
    for r in rows:
        base.setdefault(r["algo"], r)
        ref = base[r["algo"]]
        lines.append(
            f"| {r['algo']} | {r['path']} | {r['frames']:,} | {r['collect_ms']:.1f} | {r['update_ms']:.1f} | "
            f"{r['sps']:,.0f} | {r['updates']:.0f} | {r['ups']:,.0f} | {_mib(r['peak_mib'])} | "
            f"{r['sps'] / ref['sps']:.2f}× steps, {r['ups'] / ref['ups']:.2f}× updates |"
        )
    return "\n".join(lines)


def _profiler(device):
    import torch

    acts = [torch.profiler.ProfilerActivity.CPU] + (
        [torch.profiler.ProfilerActivity.CUDA] if device.type == "cuda" else []
    )
    return torch.profiler.profile(activities=acts)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--algos", nargs="+", default=["ppo", "td3"], choices=("ppo", "td3"))
    p.add_argument(
        "--paths",
        nargs="+",
        default=["eager", "fast"],
        choices=PATHS,
        help="fast_tf32: the fast path with TF32 matrix products (CUDA; float32 storage, 10-bit mantissa products); "
        "fast_masked_reset: the fast path with the env's masked reset on every step instead of TorchRL's maybe_reset; "
        "fast_masked_reset_tf32: both; _compiled: and the losses torch.compile'd (PPO's mini-batch loss, TD3's "
        "critic and actor objectives)",
    )
    p.add_argument("--num-envs", type=int, default=None, help="PPO envs (default: 4096 on CUDA, 64 on CPU)")
    p.add_argument("--steps-per-env", type=int, default=24, help="PPO steps per env per iteration (Table 3: 24)")
    p.add_argument("--td3-envs", type=int, default=None, help="TD3 envs (default: 256 on CUDA, 16 on CPU)")
    p.add_argument("--td3-steps-per-env", type=int, default=8)
    p.add_argument(
        "--td3-batch-size", type=int, default=256, help="TD3 mini-batch (Table 2: 256; the cuda recipe: 1024)"
    )
    p.add_argument("--warmup", type=int, default=3, help="untimed iterations first (compile, graph capture)")
    p.add_argument("--iterations", type=int, default=10, help="timed iterations per path (the median is reported)")
    p.add_argument(
        "--profile",
        nargs="?",
        const="fast",
        default=None,
        choices=PATHS,
        help="print a torch.profiler summary of this path's timed iterations (default when given alone: fast)",
    )
    p.add_argument("--out", type=Path, default=None, help="also write the markdown table (and profile) here")
    p.add_argument(
        "--no-sim",
        action="store_true",
        help="time the updates alone on synthetic batches of the envs' shapes (no Warp/Newton needed)",
    )
    args = p.parse_args(argv)
    for name in ("num_envs", "td3_envs", "steps_per_env", "td3_steps_per_env", "td3_batch_size", "iterations"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            p.error(f"--{name.replace('_', '-')} must be positive, got {value}")
    if args.profile is not None and args.profile not in args.paths:
        p.error(f"--profile {args.profile}: not one of --paths {' '.join(args.paths)}")
    if args.warmup < 1:
        p.error(f"--warmup must be >= 1 (the first iterations record the CUDA graphs), got {args.warmup}")

    if args.profile:  # TorchRL's own record_function labels (Collector.policy, EnvBase.step, ...) in the profile
        os.environ.setdefault("TORCHRL_PROFILING", "1")
    import torch

    if not args.no_sim:
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING  # Warp 1.19: quiet does nothing, this silences the module loads
        from wlocomotion.envs import GaitTrotEnv, SpotDogSlopeEnv

    cuda = args.device.startswith("cuda")
    dev = torch.device(args.device)
    rows, profiles = [], []
    n_ppo = args.num_envs or (4096 if cuda else 64)
    n_td3 = args.td3_envs or (256 if cuda else 16)
    for algo in args.algos:
        fn, steps = (bench_ppo, args.steps_per_env) if algo == "ppo" else (bench_td3, args.td3_steps_per_env)
        for path in args.paths:
            if args.no_sim:
                env = SpecEnv(algo, n_ppo if algo == "ppo" else n_td3, args.device)
            else:
                env = (
                    GaitTrotEnv(n_ppo, device=args.device, seed=0)
                    if algo == "ppo"
                    else SpotDogSlopeEnv(n_td3, device=args.device, seed=0, slope_deg=9.0)
                )
                env.compile_step = path != "eager"  # the eager path is the code before: env step uncompiled too
                env.masked_reset = path.startswith("fast_masked_reset")
            if cuda:
                torch.cuda.reset_peak_memory_stats(dev)
            prof = _profiler(dev) if path == args.profile else None
            torch.backends.cuda.matmul.allow_tf32 = "_tf32" in path
            try:
                extra = {"batch_size": args.td3_batch_size} if algo == "td3" else {}
                rows.append(_row(algo, path, fn(env, path, steps, args.warmup, args.iterations, prof, **extra)))
            except Exception:  # report the failure and go on with the other paths
                traceback.print_exc()
                print(f"{algo} {path}: FAILED", file=sys.stderr)
                continue
            finally:
                torch.backends.cuda.matmul.allow_tf32 = False
                del env
            r = rows[-1]
            print(
                f"{algo} {path}: collect {r['collect_ms']:.1f} ms, update {r['update_ms']:.1f} ms, "
                f"{r['sps']:,.0f} env-steps/s, {r['ups']:,.0f} updates/s",
                file=sys.stderr,
            )
            if prof is not None:
                key = "self_cuda_time_total" if cuda else "self_cpu_time_total"
                profiles.append(
                    f"### {algo} {path}: torch.profiler, {args.iterations} iterations\n\n```\n"
                    f"{prof.key_averages().table(sort_by=key, row_limit=25)}\n```"
                )
                # where the host's time goes: the labelled regions and the calls that wait for the GPU
                profiles.append(
                    f"### {algo} {path}: host time (CPU total with children), {args.iterations} iterations"
                    f"\n\n```\n{prof.key_averages().table(sort_by='cpu_time_total', row_limit=40)}\n```"
                )
    settings = ("update only, synthetic batches (no simulator); " if args.no_sim else "") + (
        f"PPO {n_ppo} envs × {args.steps_per_env} steps, TD3 {n_td3} envs × {args.td3_steps_per_env} steps, "
        f"mini-batch {args.td3_batch_size}; "
        f"median of {args.iterations} iterations after {args.warmup} warm-up"
    )
    text = table(rows, args.device, settings)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n" + "".join("\n" + s + "\n" for s in profiles))


if __name__ == "__main__":
    main()
