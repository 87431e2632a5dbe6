"""Roll out an exported policy in GaitTrotEnv and save a video and attitude/speed plots.

Usage::

    python recipes/play.py --deploy runs/ppo_teacher --vx 1.5 --seconds 5

Reads ``policy.pt`` + ``deploy.json`` from ``--deploy`` (checked by ``load_deployment``), steps one
env with the policy's deterministic action, renders every ``--frame-every``-th step with MuJoCo's
offscreen renderer on the same MJCF (MUJOCO_GL=egl on a headless machine) into ``play.gif``, and
plots roll/pitch/yaw and forward speed against the command into ``play.png``, both in ``--out``
(default ``runs/play/<bundle folder name>/``; the bundle folder itself is never written to unless
given as ``--out``).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

_FLOOR = (
    '<texture name="wl_grid" type="2d" builtin="checker" rgb1=".25 .27 .3" rgb2=".35 .37 .4" width="256" height="256"/>'
    '<material name="wl_grid" texture="wl_grid" texrepeat="8 8"/>'
)


class MujocoRenderer:
    """Mirror the Newton state of env 0 into native MuJoCo (same MJCF) and render it offscreen."""

    def __init__(self, robot, width: int = 480, height: int = 360):
        import mujoco

        xml = robot.mjcf_xml.replace(
            "<worldbody>",
            '<worldbody><light pos="0 0 3" dir="0 0 -1"/>'
            '<geom name="wl_floor" type="plane" size="0 0 1" material="wl_grid"/>',
            1,
        )
        xml = xml.replace(
            "</mujoco>",
            f'<asset>{_FLOOR}</asset><visual><headlight ambient=".45 .45 .45" diffuse=".7 .7 .7"/></visual></mujoco>',
        )
        self.mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.qadr = [
            self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)]
            for j in robot.joint_names
        ]
        self.renderer = mujoco.Renderer(self.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.camera.trackbodyid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, robot.base_body)
        self.camera.distance, self.camera.elevation, self.camera.azimuth = 1.6, -20.0, 120.0

    def frame(self, world):
        """RGB ``(H, W, 3)`` uint8 image of world 0."""
        pos, quat = world.base_pos[0].cpu(), world.base_quat[0].cpu()
        self.data.qpos[0:3] = pos.numpy()
        self.data.qpos[3:7] = [quat[3], quat[0], quat[1], quat[2]]  # Newton xyzw -> MuJoCo wxyz
        self.data.qpos[self.qadr] = world.joint_pos[0].cpu().numpy()
        self.mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, self.camera)
        return self.renderer.render()


def main(argv=None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--deploy", type=Path, required=True, help="folder with policy.pt and deploy.json")
    p.add_argument("--vx", type=float, default=1.0, help="forward speed command [m/s]")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--friction", type=float, default=1.0)
    p.add_argument("--frame-every", type=int, default=4, help="render every n-th control step (100 Hz)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/play/<deploy folder name>)")
    args = p.parse_args(argv)
    from wlocomotion.training.config import check_args

    if not (args.deploy / "deploy.json").is_file():
        p.error(f"--deploy {args.deploy}: no deploy.json (an exported bundle folder)")
    args.out = args.out or Path("runs/play") / args.deploy.resolve().name
    check_args(p, args, positive=("seconds", "frame_every"), output="out")

    import torch
    import warp as wp
    from tqdm import tqdm

    wp.config.quiet = True
    from wlocomotion.envs import GaitTrotEnv, GaitTrotEnvConfig
    from wlocomotion.envs.gait_trot import default_commands
    from wlocomotion.export import load_deployment
    from wlocomotion.sim.kinematics import quat_to_euler_xyz

    policy, meta = load_deployment(args.deploy)
    commands = default_commands()
    commands.ranges.update(vx=(args.vx, args.vx), vy=(0.0, 0.0), wz=(0.0, 0.0))
    commands.resample_interval_s = 1e9
    env = GaitTrotEnv(
        1,
        seed=0,
        config=GaitTrotEnvConfig(
            robot=meta["robot"], commands=commands, friction=args.friction, reset_yaw_range=0.0, reset_joint_noise=0.0
        ),
    )
    if list(env.robot.joint_names) != meta["joint_names"]:
        raise SystemExit(f"joint order of {args.deploy} does not match robot {meta['robot']}")
    renderer = MujocoRenderer(env.robot)
    keys = [o["key"] for o in meta["observation"]]
    td = env.reset()
    frames, rpy, speed, falls = [], [], [], 0
    steps = round(args.seconds * meta["control_rate_hz"])
    for i in tqdm(range(steps), desc="play", unit="step"):
        with torch.no_grad():
            action = policy(torch.cat([td[k] for k in keys], dim=-1))
        stepped, td = env.step_and_maybe_reset(td.set("action", action))
        falls += int(stepped["next", "terminated"].sum())
        rpy.append(quat_to_euler_xyz(env.world.base_quat[0]).cpu())
        speed.append(float(stepped["next", "privileged"][0, 13]))
        if i % args.frame_every == 0:
            frames.append(renderer.frame(env.world))
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    _save_gif(frames, out / "play.gif", fps=meta["control_rate_hz"] / args.frame_every)
    _plot(out / "play.png", torch.stack(rpy), torch.tensor(speed), args.vx, 1.0 / meta["control_rate_hz"])
    print(f"mean forward speed {sum(speed) / len(speed):.3f} m/s (command {args.vx}), falls {falls}")
    print(f"wrote {out / 'play.gif'} and {out / 'play.png'}")
    return out


def _save_gif(frames, path: Path, fps: float) -> None:
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)


def _plot(path: Path, rpy, speed, vx_cmd: float, dt: float) -> None:
    import matplotlib
    import torch

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = torch.arange(len(speed)) * dt
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax[0].plot(t, torch.rad2deg(rpy[:, k]), label=name)
    ax[0].set_ylabel("attitude [deg]")
    ax[0].legend(ncol=3)
    ax[1].plot(t, speed, label="forward speed (base frame)")
    ax[1].axhline(vx_cmd, color="k", lw=0.8, label="command")
    ax[1].set_ylabel("speed [m/s]")
    ax[1].set_xlabel("time [s]")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    main()
