"""Gait similarity: how closely the realised foot contacts follow the commanded gait (the paper's +3.96% / +8.93%).

Usage::

    python recipes/eval_gait.py --runs runs/trot_smooth runs/trot_discrete runs/pronk_smooth runs/pronk_discrete

Each run folder is an exported bundle (``policy.pt`` + ``deploy.json``, as ``recipes/ppo_teacher.py``
writes it; its gait is read from ``deploy.json`` and the schedule it was trained with from
``summary.json``, "?" where that is missing). The metric (:func:`wlocomotion.eval.evaluate.gait_similarity`):
the fraction of (control step, foot) samples, after 1 s of start-up, whose simulator contact flag
equals the commanded contact of the gait clock (stance where the leg phase is in [0, 0.5)), over
``--num-envs`` robots walking at ``--vx`` for ``--seconds`` on flat ground (μ = 1). Writes
``gait_similarity.md`` and ``.csv`` to ``--out`` with, per gait, the change from the smooth to
the discrete schedule in percentage points.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, nargs="+", required=True, help="exported bundles (ppo_teacher run folders)")
    p.add_argument("--vx", type=float, default=1.0, help="forward command [m/s]")
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", type=Path, default=Path("runs/gait_similarity"))
    args = p.parse_args(argv)
    from wlocomotion.training.config import check_args

    check_args(p, args, positive=("seconds",), output="out")

    import torch
    import warp as wp

    wp.config.quiet = True
    from wlocomotion.eval.evaluate import gait_similarity, make_tracking_env
    from wlocomotion.export import load_deployment

    rows = []
    for run in args.runs:
        policy, meta = load_deployment(run)
        policy = policy.to(args.device)
        keys = [o["key"] for o in meta["observation"]]
        gait = meta["gait"]["name"]
        schedule = (
            json.loads((run / "summary.json").read_text()).get("schedule", "?")
            if (run / "summary.json").is_file()
            else "?"
        )
        env = make_tracking_env(args.num_envs, args.vx, device=args.device, gait=gait)
        with torch.no_grad():
            sim = gait_similarity(env, policy, keys, seconds=args.seconds)
        rows.append({"run": str(run), "gait": gait, "schedule": schedule, "similarity": sim})
        print(f"{run}: {gait} / {schedule}: gait similarity {100 * sim:.2f} %")
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "gait_similarity.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"Command: `python recipes/eval_gait.py --runs {' '.join(str(r) for r in args.runs)} --vx {args.vx:g} "
        f"--seconds {args.seconds:g} --num-envs {args.num_envs}`",
        "",
        "| run | gait | schedule | gait similarity [%] |",
        "|---|---|---|---:|",
    ]
    lines += [f"| {r['run']} | {r['gait']} | {r['schedule']} | {100 * r['similarity']:.2f} |" for r in rows]
    groups: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        groups.setdefault((r["gait"], r["schedule"]), []).append(r["similarity"])
    lines += ["", "| gait | schedule | runs | gait similarity [%], mean ± std over runs |", "|---|---|---:|---:|"]
    for (gait, schedule), v in sorted(groups.items()):
        t = torch.tensor(v) * 100
        std = float(t.std()) if len(v) > 1 else 0.0
        lines.append(f"| {gait} | {schedule} | {len(v)} | {float(t.mean()):.2f} ± {std:.2f} |")
    for gait in sorted({g for g, _ in groups}):
        if (gait, "smooth") in groups and (gait, "discrete") in groups:
            diff = 100 * (
                sum(groups[(gait, "smooth")]) / len(groups[(gait, "smooth")])
                - sum(groups[(gait, "discrete")]) / len(groups[(gait, "discrete")])
            )
            lines.append(
                f"\n{gait}: smooth − discrete = {diff:+.2f} percentage points (the paper reports +3.96 % for "
                "trot and +8.93 % for pronk with its continuous schedule)"
            )
    (args.out / "gait_similarity.md").write_text("\n".join(lines) + "\n")
    return rows


if __name__ == "__main__":
    main()
