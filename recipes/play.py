"""Roll out an exported policy in GaitTrotEnv: watch it in a Newton viewer, save an mp4 and attitude/speed plots.

Usage::

    python recipes/play.py --deploy runs/ppo_teacher --vx 1.5 --seconds 5            # play.mp4 + play.png
    python recipes/play.py --deploy docs/results/models/trot_teacher --viewer viser   # open http://localhost:8080
    python recipes/play.py --deploy docs/results/models/trot_teacher --viewer gl      # a window (needs a display)

Reads ``policy.pt`` + ``deploy.json`` from ``--deploy`` (checked by ``load_deployment``) and steps one
env with the policy's deterministic action for ``--seconds``. ``--viewer`` shows the simulation through
one of Newton's viewers (:mod:`newton.viewer`): ``null`` (headless, nothing shown; the default), ``gl``
(an OpenGL window), ``viser`` (a web page served on ``--viewer-port``), ``rerun`` (the Rerun viewer,
also recorded to ``play.rrd``) or ``usd`` (a ``play.usd`` file). An interactive viewer (gl, viser,
rerun) runs in real time and, after the recorded ``--seconds``, keeps the robot walking until it is
closed (Ctrl-C for viser and rerun). Unless ``--no-video``, every ``--frame-every``-th step is rendered
with MuJoCo's offscreen renderer on the same MJCF (MUJOCO_GL=egl on a headless machine) into
``play.mp4`` (imageio's ffmpeg). Roll, pitch, yaw and forward speed against the command go to
``play.png``. Everything is written to ``--out`` (default ``runs/play/<bundle folder name>/``; the
bundle folder itself is never written to unless given as ``--out``).
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from wlocomotion.training.run_dir import UsageError

_FLOOR = (
    '<texture name="wl_grid" type="2d" builtin="checker" rgb1=".25 .27 .3" rgb2=".35 .37 .4" width="256" height="256"/>'
    '<material name="wl_grid" texture="wl_grid" texrepeat="8 8"/>'
)
_VIEWER_NEEDS = {"gl": ("pyglet", "pyglet"), "viser": ("viser", "viser"), "rerun": ("rerun", "rerun-sdk")}
_VIEWER_NEEDS["usd"] = ("pxr", "usd-core")


@dataclass
class Options:
    """Roll out an exported policy: a Newton viewer, an mp4 and attitude/speed plots."""

    deploy: Path
    """Folder with ``policy.pt`` and ``deploy.json``."""
    vx: float = 1.0
    """Forward speed command [m/s]."""
    seconds: float = 5.0
    """Length of the recorded rollout [s]."""
    friction: float = 1.0
    """Foot/ground friction coefficient."""
    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda`` or ``cuda:N``."""
    viewer: Literal["null", "gl", "viser", "rerun", "usd"] = "null"
    """Newton viewer: ``null`` (headless), ``gl`` (window), ``viser`` (web page), ``rerun``, ``usd`` (file)."""
    viewer_host: str = "127.0.0.1"
    """Address the viser page is served on (``0.0.0.0``: every interface of this machine)."""
    viewer_port: int = 8080
    """Port of the viser page (the Rerun web viewer: this + 1010)."""
    video: bool = True
    """Render ``play.mp4`` (MuJoCo offscreen, needs EGL or OSMesa on a headless machine)."""
    frame_every: int = 4
    """Render every n-th control step (100 Hz) into the video."""
    out: Path | None = None
    """Output folder (default: ``runs/play/<deploy folder name>``)."""

    def check(self) -> None:
        if not (self.deploy / "deploy.json").is_file():
            raise UsageError(f"--deploy {self.deploy}: no deploy.json (an exported bundle folder)")
        self.out = self.out or Path("runs/play") / self.deploy.resolve().name
        if self.viewer in _VIEWER_NEEDS:
            module, package = _VIEWER_NEEDS[self.viewer]
            if importlib.util.find_spec(module) is None:
                raise UsageError(
                    f"--viewer {self.viewer}: needs the {package} package (pip install 'wlocomotion[viewer]')"
                )
        if self.viewer == "gl" and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise UsageError("--viewer gl: no display here (DISPLAY is unset); use --viewer viser for a web page")


class MujocoRenderer:
    """Mirror the Newton state of env 0 into native MuJoCo (same MJCF) and render it offscreen."""

    def __init__(self, robot, width: int = 480, height: int = 368):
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

    def close(self) -> None:
        self.renderer.close()


def make_viewer(kind: str, out: Path, *, frames: int, host: str, port: int, fps: float):
    """The Newton viewer ``kind`` (see ``--viewer``)."""
    import newton.viewer as nv

    if kind == "null":
        return nv.ViewerNull(num_frames=frames)
    if kind == "gl":
        return nv.ViewerGL()
    if kind == "viser":
        return nv.ViewerViser(host=host, port=port, label="wlocomotion play")
    if kind == "rerun":
        return nv.ViewerRerun(web_port=port + 1010, record_to_rrd=str(out / "play.rrd"))
    return nv.ViewerUSD(output_path=str(out / "play.usd"), fps=round(fps), num_frames=frames)


def main(argv=None) -> Path:
    from wlocomotion.tasks.cli import parse_options, quiet_warp

    args = parse_options(
        Options,
        argv,
        prog=Path(__file__).name,
        description=__doc__.splitlines()[0],
        positive=("seconds", "frame_every", "viewer_port"),
        outputs=("out",),
    )
    import torch
    from tqdm import tqdm

    quiet_warp()
    from wlocomotion.envs import GaitTrotEnv, GaitTrotEnvConfig
    from wlocomotion.envs.gait_trot import default_commands
    from wlocomotion.export import load_deployment
    from wlocomotion.sim.kinematics import quat_to_euler_xyz

    policy, meta = load_deployment(args.deploy)
    policy = policy.to(args.device)
    commands = default_commands()
    commands.ranges.update(vx=(args.vx, args.vx), vy=(0.0, 0.0), wz=(0.0, 0.0))
    commands.resample_interval_s = 1e9
    env = GaitTrotEnv(
        1,
        device=args.device,
        seed=0,
        config=GaitTrotEnvConfig(
            robot=meta["robot"], commands=commands, friction=args.friction, reset_yaw_range=0.0, reset_joint_noise=0.0
        ),
    )
    if list(env.robot.joint_names) != meta["joint_names"]:
        raise SystemExit(f"joint order of {args.deploy} does not match robot {meta['robot']}")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    dt, steps = 1.0 / meta["control_rate_hz"], round(args.seconds * meta["control_rate_hz"])
    live = args.viewer in ("gl", "viser", "rerun")
    viewer = make_viewer(
        args.viewer, out, frames=steps, host=args.viewer_host, port=args.viewer_port, fps=meta["control_rate_hz"]
    )
    viewer.set_model(env.world.model)
    renderer = MujocoRenderer(env.robot) if args.video else None
    keys = [o["key"] for o in meta["observation"]]
    state = {"td": env.reset(), "t": 0.0}

    def step():
        """One control step of the policy, shown in the viewer; returns the step's TensorDict."""
        with torch.no_grad():
            action = policy(torch.cat([state["td"][k] for k in keys], dim=-1))
        stepped, state["td"] = env.step_and_maybe_reset(state["td"].set("action", action))
        state["t"] += dt
        viewer.begin_frame(state["t"])
        viewer.log_state(env.world.state_0)
        viewer.end_frame()
        return stepped

    frames, rpy, speed, falls = [], [], [], 0
    try:
        for i in tqdm(range(steps), desc="play", unit="step"):
            t_wall = time.perf_counter()
            stepped = step()
            falls += int(stepped["next", "terminated"].sum())
            rpy.append(quat_to_euler_xyz(env.world.base_quat[0]).cpu())
            speed.append(float(stepped["next", "privileged"][0, 13]))
            if renderer is not None and i % args.frame_every == 0:
                frames.append(renderer.frame(env.world))
            if live:  # real time
                time.sleep(max(0.0, dt - (time.perf_counter() - t_wall)))
        wrote = [out / "play.png"]
        if renderer is not None:
            renderer.close()
            wrote.insert(0, _save_mp4(frames, out / "play.mp4", fps=meta["control_rate_hz"] / args.frame_every))
        _plot(out / "play.png", torch.stack(rpy), torch.tensor(speed), args.vx, dt)
        print(f"mean forward speed {sum(speed) / len(speed):.3f} m/s (command {args.vx}), falls {falls}")
        print("wrote " + " and ".join(str(p) for p in wrote))
        if live:
            where = f" at http://{args.viewer_host}:{args.viewer_port}" if args.viewer == "viser" else ""
            print(f"the {args.viewer} viewer{where} keeps playing; close it or press Ctrl-C to stop", flush=True)
            while viewer.is_running():
                t_wall = time.perf_counter()
                if not viewer.is_paused():
                    step()
                time.sleep(max(0.0, dt - (time.perf_counter() - t_wall)))
    except KeyboardInterrupt:
        print("stopped")
    finally:
        viewer.close()
    return out


def _save_mp4(frames, path: Path, fps: float) -> Path:
    """An H.264 mp4 of ``frames`` ((H, W, 3) uint8 each) through imageio's ffmpeg."""
    import imageio.v3 as iio

    iio.imwrite(path, frames, fps=fps, codec="libx264", plugin="FFMPEG")
    return path


def _plot(path: Path, rpy, speed, vx_cmd: float, dt: float) -> None:
    import matplotlib
    import torch

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wlocomotion.utils.figures import save_figure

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
    save_figure(fig, path, dpi=100)


if __name__ == "__main__":
    main()
