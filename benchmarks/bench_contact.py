"""What MuJoCo-Warp's contact settings do to foot slip at equal friction, and what they cost.

For each variant (a :class:`~wlocomotion.sim.contact.ContactModel`, and the physics step):

* ``box``: a box released on a 20° slope (:func:`~wlocomotion.sim.contact.box_on_slope`): its creep in
  2 s at μ = 0.5 [mm] and the error of its sliding acceleration at μ = 0.2 against g (sin θ − μ cos θ) [%];
* ``slip``: the committed student (``docs/results/models/trot_student``) with a fixed centroid on
  μ = 1 at 1.5 m/s, and with its adapter on μ = 0.05, observation noise on (the Table 4 cells):
  per-stance net displacement and path length of the contact point [cm], path split into transients,
  creep and jitter (:mod:`wlocomotion.eval.foot_slip`), speed [m/s] and falls;
* ``cost``: ``BatchedWorld.step`` world-steps/s of standing robots (one world-step = one 100 Hz control
  step), and its ratio to the first variant. On the CPU the rate is per second of this process's CPU time
  (Warp's CPU kernels run on one thread), so that other work on a shared machine does not enter it.

Usage::

    python benchmarks/bench_contact.py --out docs/results/contact_cpu.md
    python benchmarks/bench_contact.py --variants pyramidal elliptic --device cuda --num-worlds 4096
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("WARP_CACHE_PATH", str(ROOT / ".warp_cache"))
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
import warp as wp  # noqa: E402

wp.config.quiet = True

from wlocomotion.sim.contact import CONTACT_PRESETS, ContactModel, add_preset, box_on_slope  # noqa: E402

STUDENT = ROOT / "docs/results/models/trot_student"
SLOPE_DEG = 20.0
VARIANTS = {  # name: (contact model, physics step [s], substeps per 10 ms control step)
    "pyramidal (preset pyramidal, the default)": (CONTACT_PRESETS["pyramidal"], 0.005, 2),
    "pyramidal, noslip 10": (ContactModel(noslip_iterations=10), 0.005, 2),
    "pyramidal, solref 0.01": (ContactModel(solref=(0.01, 1.0)), 0.005, 2),
    "pyramidal, solimp 0.95-0.99": (ContactModel(solimp=(0.95, 0.99, 0.001, 0.5, 2.0)), 0.005, 2),
    "pyramidal, 50 iterations": (ContactModel(iterations=50, ls_iterations=50), 0.005, 2),
    "pyramidal, 2.5 ms x 4": (CONTACT_PRESETS["pyramidal"], 0.0025, 4),
    "elliptic, impratio 1": (ContactModel(cone="elliptic"), 0.005, 2),
    "elliptic, impratio 10": (ContactModel(cone="elliptic", impratio=10.0), 0.005, 2),
    "elliptic, impratio 100": (ContactModel(cone="elliptic", impratio=100.0), 0.005, 2),
    "elliptic, impratio 1, noslip 10": (ContactModel(cone="elliptic", noslip_iterations=10), 0.005, 2),
    "elliptic, impratio 10, solref 0.01 (preset elliptic)": (CONTACT_PRESETS["elliptic"], 0.005, 2),
    "elliptic, impratio 10, solimp width 23 mm": (
        ContactModel(cone="elliptic", impratio=10.0, solimp=(0.9, 0.95, 0.023, 0.5, 2.0)),
        0.005,
        2,
    ),
}
"""The variants measured by default."""


def box(contact: ContactModel, sim_dt: float) -> dict:
    """Creep [mm] at μ = 0.5 and the sliding-acceleration error [%] at μ = 0.2 on the 20° slope."""
    theta = math.radians(SLOPE_DEG)
    creep = box_on_slope(contact, mu=0.5, slope_deg=SLOPE_DEG, seconds=2.0, sim_dt=sim_dt)
    slide = box_on_slope(contact, mu=0.2, slope_deg=SLOPE_DEG, seconds=2.0, sim_dt=sim_dt).double()
    t = torch.arange(slide.numel(), dtype=torch.float64) * sim_dt
    late = t >= 0.5  # after the release transient
    fit = torch.stack([torch.ones_like(t[late]), t[late], 0.5 * t[late] ** 2], 1)
    accel = float(torch.linalg.lstsq(fit, slide[late, None]).solution[2])
    expected = 9.81 * (math.sin(theta) - 0.2 * math.cos(theta))
    return {"creep_mm": float(creep[-1]) * 1e3, "accel_error_pct": 100 * (accel - expected) / expected}


def slip(contact: ContactModel, sim_dt: float, substeps: int, *, num_envs: int, seconds: float, device: str) -> dict:
    """The student's Table 4 cells under ``contact``: fixed on μ = 1 and adaptive on μ = 0.05, 1.5 m/s."""
    from wlocomotion.eval.evaluate import evaluate_friction, make_tracking_env
    from wlocomotion.modules.student import load_student

    name = next(n for n, v in VARIANTS.items() if v[0] == contact)
    add_preset(name, contact)  # env configs select a contact model by preset name
    out = {}
    for mode, mu in (("fixed", 1.0), ("adaptive", 0.05)):
        env = make_tracking_env(
            num_envs, 1.5, device=device, friction=mu, obs_noise=1.0, contact=name, sim_dt=sim_dt, substeps=substeps
        )
        student = load_student(STUDENT, num_envs, device)
        student.adaptive = mode == "adaptive"
        student.reset(torch.ones(num_envs, dtype=torch.bool, device=device))
        with torch.no_grad():
            out[mode] = evaluate_friction(
                env,
                lambda td, s=student: (s(td["policy"]), s.height_command() if s.adaptive else None),
                vx=1.5,
                seconds=seconds,
                reset=student.reset,
            )
    return out


def costs(variants: dict, *, num_worlds: int, steps: int, device: str, repeats: int = 5) -> dict[str, float]:
    """``BatchedWorld.step`` world-steps/s of standing robots under each variant: the best of ``repeats`` runs,
    interleaved over the variants so that a slow spell of a shared machine hits them alike."""
    from wlocomotion.robots import load_robot
    from wlocomotion.sim import BatchedWorld

    robot, worlds = load_robot("trot12"), {}
    for name, (contact, sim_dt, substeps) in variants.items():
        worlds[name] = w = BatchedWorld(
            robot, num_worlds, device=device, sim_dt=sim_dt, substeps=substeps, contact=contact
        )
        for _ in range(10):
            w.step(w.default_joint_pos.expand(num_worlds, -1))
    best = dict.fromkeys(worlds, 0.0)
    for _ in range(repeats):
        for name, w in worlds.items():
            targets = w.default_joint_pos.expand(num_worlds, -1)
            cuda = w.device.type == "cuda"
            clock = time.perf_counter if cuda else time.process_time
            if cuda:
                torch.cuda.synchronize(w.device)
            t0 = clock()
            for _ in range(steps):
                w.step(targets)
            if cuda:
                torch.cuda.synchronize(w.device)
            best[name] = max(best[name], num_worlds * steps / (clock() - t0))
    return best


def table(rows: list[dict], args) -> str:
    name = (
        torch.cuda.get_device_name() if args.device.startswith("cuda") else platform.processor() or platform.machine()
    )
    lines = [
        f"device: {args.device} ({name}), warp {wp.__version__}; slip: {args.num_envs} envs x {args.seconds:g} s, "
        f"the first 2 s excluded, per stance [cm]; cost: {args.num_worlds} standing worlds, world-steps/s"
        + (" of process CPU time" if not args.device.startswith("cuda") else ""),
        "",
        "| variant | box creep, μ 0.5 [mm] | box accel. error, μ 0.2 | μ 1 fixed: net / path [cm] "
        "| transients / creep / jitter [cm] | speed [m/s], falls | μ 0.05 adaptive: net / path [cm] "
        "| speed [m/s], falls | world-steps/s | cost ratio |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    base = rows[0]["steps_per_s"]
    for r in rows:
        f, a = r["fixed"], r["adaptive"]
        lines.append(
            f"| {r['variant']} | {r['creep_mm']:.3f} | {r['accel_error_pct']:+.1f} % "
            f"| {f['slip_net_cm']:.3f} / {f['slip_path_cm']:.3f} "
            f"| {f['slip_edges_cm']:.3f} / {f['slip_creep_cm']:.3f} / {f['slip_jitter_cm']:.3f} "
            f"| {f['mean_speed']:.3f}, {f['falls']} | {a['slip_net_cm']:.3f} / {a['slip_path_cm']:.3f} "
            f"| {a['mean_speed']:.3f}, {a['falls']} | {r['steps_per_s']:,.0f} | {r['steps_per_s'] / base:.2f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS), metavar="NAME")
    p.add_argument("--device", default="cpu")
    p.add_argument("--num-envs", type=int, default=8, help="envs of each slip cell")
    p.add_argument("--seconds", type=float, default=6.0, help="length of each slip cell [s] (2 s excluded)")
    p.add_argument("--num-worlds", type=int, default=256, help="worlds of the cost measurement")
    p.add_argument("--steps", type=int, default=100, help="timed control steps of the cost measurement")
    p.add_argument("--out", type=Path, default=None, help="also write the markdown table here")
    args = p.parse_args(argv)
    if args.num_envs < 1 or args.num_worlds < 1 or args.steps < 1 or not args.seconds > 2.0:
        p.error(
            f"need --num-envs, --num-worlds, --steps >= 1 and --seconds > 2, got "
            f"{args.num_envs}, {args.num_worlds}, {args.steps}, {args.seconds}"
        )
    rows = []
    try:
        from tqdm import tqdm
    except ImportError:  # tqdm comes with torchrl; without it, no bar
        tqdm = None
    names = tqdm(args.variants, desc="slip") if tqdm else args.variants
    for name in names:
        contact, sim_dt, substeps = VARIANTS[name]
        row = {"variant": name, **box(contact, sim_dt)}
        row.update(slip(contact, sim_dt, substeps, num_envs=args.num_envs, seconds=args.seconds, device=args.device))
        rows.append(row)
        f = row["fixed"]
        print(
            f"{name}: box {row['creep_mm']:.3f} mm, {row['accel_error_pct']:+.1f} %; fixed mu=1 net "
            f"{f['slip_net_cm']:.3f} path {f['slip_path_cm']:.3f} cm, {f['mean_speed']:.3f} m/s",
            file=sys.stderr,
        )
    rates = costs(
        {n: VARIANTS[n] for n in args.variants}, num_worlds=args.num_worlds, steps=args.steps, device=args.device
    )
    for row in rows:
        row["steps_per_s"] = rates[row["variant"]]
    text = table(rows, args)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return rows


if __name__ == "__main__":
    main()
