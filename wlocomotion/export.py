"""Export a trained policy as TorchScript plus the ``deploy.json`` contract that travels with it.

``policy.pt`` maps one ``(B, obs_dim)`` tensor — the observation groups concatenated in
``deploy.json``'s order — to the deterministic ``(B, action_dim)`` action (the Gaussian mean). ``deploy.json`` carries what a runtime needs to use it without the simulator:
robot, joint order, default pose, PD gains, action scale and clip, the observation layout (each
group's start and size and, where the env describes them, its named fields with slices and units),
the gait clock a runtime must run (GaitTrotEnv), control rate, and the SHA-256 of the policy file. :func:`load_deployment` checks the pair
and refuses a mismatched or corrupted bundle.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from torch import nn

__all__ = ["export_policy", "export_student", "export_trajectory_policy", "load_deployment", "DEPLOY_FORMAT"]

DEPLOY_FORMAT = 2
"""Version of the ``deploy.json`` schema."""


class _DeterministicPolicy(nn.Module):
    """``GaussianHead`` without the noise: observations → action mean."""

    def __init__(self, head: nn.Module):
        super().__init__()
        self.norm, self.mlp = head.norm, head.mlp

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.norm(obs))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


_ACTION_TARGET = "default_joint_pos + action_scale * clip(action, ±action_clip) [rad]"


def _write_meta(
    out_dir: Path, robot, *, control_rate_hz: float, source_checkpoint, env_info: dict | None, **fields
) -> None:
    """Write ``deploy.json``: the fields every bundle has (robot, joints, gains, limits, rate, hashes,
    versions), then the bundle's own ``fields``, then the env's ``deploy_info()`` extras."""
    meta = {
        "format": DEPLOY_FORMAT,
        "robot": robot.name,
        "joint_names": list(robot.joint_names),
        "default_joint_pos": list(robot.default_joint_pos),
        "kp": robot.kp,
        "kd": robot.kd,
        "joint_lower": list(robot.joint_lower),
        "joint_upper": list(robot.joint_upper),
        "action_dim": robot.num_joints,
        **fields,
        "control_rate_hz": control_rate_hz,
        "policy_sha256": _sha256(out_dir / "policy.pt"),
        "source_checkpoint_sha256": _sha256(Path(source_checkpoint)) if source_checkpoint else None,
        "versions": {"torch": torch.__version__},
    }
    meta.update({k: v for k, v in (env_info or {}).items() if k != "observation_fields"})
    (out_dir / "deploy.json").write_text(json.dumps(meta, indent=2))


def export_policy(
    head: nn.Module,
    out_dir: Path,
    *,
    robot,
    observation: dict[str, int],
    action_scale: float,
    action_clip: float,
    control_rate_hz: float,
    source_checkpoint: Path | None = None,
    env_info: dict | None = None,
) -> Path:
    """Write ``out_dir/policy.pt`` (TorchScript) and ``out_dir/deploy.json``.

    Args:
        head: The actor's ``GaussianHead`` (normaliser + MLP).
        out_dir: Target folder (created).
        robot: The :class:`~wlocomotion.robots.RobotSpec`.
        observation: ``{key: size}`` of the groups the policy reads, in input order.
        action_scale: Joint-target offset per unit action [rad].
        action_clip: Actions are clipped to ±this before scaling.
        control_rate_hz: Policy rate [Hz].
        source_checkpoint: Checkpoint the policy came from (its hash is recorded).
        env_info: The env's ``deploy_info()`` (named observation fields with slices and units, gait
            clock parameters); each group it describes must add up to the size in ``observation``.

    Returns:
        The folder.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    layout, start = [], 0
    for key, size in observation.items():
        layout.append({"key": key, "start": start, "size": int(size)})
        start += int(size)
    fields = (env_info or {}).get("observation_fields", {})
    for entry in layout:
        described = fields.get(entry["key"])
        if described is not None:
            if sum(f["size"] for f in described) != entry["size"]:
                raise ValueError(
                    f"observation fields of {entry['key']!r} cover {sum(f['size'] for f in described)} "
                    f"entries, the group has {entry['size']}"
                )
            entry["fields"] = described
    module = _DeterministicPolicy(head).to("cpu").eval()
    size = sum(int(v) for v in observation.values())
    # A feed-forward network has no data-dependent control flow, so tracing is exact.
    traced = torch.jit.trace(module, torch.zeros(1, size), check_trace=True)
    traced.save(str(out_dir / "policy.pt"))
    _write_meta(
        out_dir,
        robot,
        control_rate_hz=control_rate_hz,
        source_checkpoint=source_checkpoint,
        env_info=env_info,
        action_scale=action_scale,
        action_clip=action_clip,
        output={"kind": "action", "target": _ACTION_TARGET},
        observation=layout,
    )
    return out_dir


def export_trajectory_policy(actor: nn.Module, env, out_dir: Path, *, source_checkpoint: Path | None = None) -> Path:
    """Write a SpotDog bundle: ``policy.pt`` maps the 11-dim observation to the 8 crank-angle targets.

    The TorchScript module (:class:`~wlocomotion.modules.td3.TrajectoryPolicy`, scripted) contains the
    actor, the trot clock, the semi-elliptical generator and the five-bar IK; it holds the gait phase
    (one robot) and has ``reset()``. ``deploy.json``'s ``output`` says the outputs are joint targets.

    Args:
        actor: The trained tanh actor (observation → action in [−1, 1]).
        env: The :class:`~wlocomotion.envs.SpotDogSlopeEnv` it was trained in (trajectory, rates).
        out_dir: Target folder (created).
        source_checkpoint: Checkpoint the actor came from (its hash is recorded).
    """
    import copy
    from dataclasses import asdict

    from .modules.td3 import TrajectoryPolicy

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    obs_dim = env.observation_spec["observation"].shape[-1]
    # torchrl's MLP takes *inputs and does not script; a feed-forward actor traces exactly.
    traced = torch.jit.trace(copy.deepcopy(actor).cpu().eval(), torch.zeros(1, obs_dim), check_trace=True)
    module = TrajectoryPolicy(traced, copy.deepcopy(env.trajectory).cpu(), env.world.control_dt, batch=1)
    torch.jit.script(module).save(str(out_dir / "policy.pt"))
    info = env.deploy_info()
    size = sum(f["size"] for f in info["observation_fields"]["observation"])
    _write_meta(
        out_dir,
        env.robot,
        control_rate_hz=1.0 / env.world.control_dt,
        source_checkpoint=source_checkpoint,
        env_info=info,
        action_scale=None,
        action_clip=None,
        output={"kind": "joint_targets", "unit": "rad", "stateful": "gait phase inside; call reset() at start"},
        observation=[
            {"key": "observation", "start": 0, "size": size, "fields": info["observation_fields"]["observation"]}
        ],
        trajectory=asdict(env.cfg.trajectory),
    )
    return out_dir


def export_student(student: nn.Module, env, out_dir: Path, *, source_checkpoint: Path | None = None) -> Path:
    """Write a student bundle: ``policy.pt`` (scripted :class:`~wlocomotion.modules.student.StudentPolicy`
    for one robot: MLP + history + estimator + centroid adapter, ``reset(mask)``, ``height_command()``)
    reading the 57-dim ``"policy"`` observation, plus ``deploy.json``.

    Args:
        student: The trained student (any batch size; exported for one robot).
        env: The :class:`~wlocomotion.envs.GaitTrotEnv` it was trained in.
        out_dir: Target folder (created).
        source_checkpoint: Checkpoint it came from (its hash is recorded).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    single = student.for_batch(1).cpu().eval()
    torch.jit.script(single).save(str(out_dir / "policy.pt"))
    info = env.deploy_info()
    ad = single.adapter
    _write_meta(
        out_dir,
        env.robot,
        control_rate_hz=1.0 / env.world.control_dt,
        source_checkpoint=source_checkpoint,
        env_info=info,
        action_scale=env.cfg.action_scale,
        action_clip=env.action_clip,
        output={
            "kind": "action",
            "target": _ACTION_TARGET,
            "stateful": "history, estimates, in-flight LSTM state and height command inside; call reset(mask) at start",
            "height_command": "height_command() [m] is the h_com command the robot must run"
            if single.adaptive
            else None,
        },
        observation=[{"key": "policy", "start": 0, "size": 57, "fields": info["observation_fields"]["policy"]}],
        estimator={
            "history_length": int(single.history.shape[1]),
            "decision_every": single.decision_every,
            "adaptive": single.adaptive,
            "lstm_steps_per_call": single.chunk if single.pipelined else 0,
            "adapter": {
                "h_base": ad.h_base,
                "h_min": ad.h_min,
                "h_max": ad.h_max,
                "gain": ad.gain,
                "step_max": ad.step_max,
                "window": ad.window,
                "rule": ad.rule,
                "mu_ref": ad.mu_ref,
            },
        },
    )
    return out_dir


def load_deployment(path: Path):
    """Load ``(policy, meta)`` from an export folder, refusing a mismatched or corrupted bundle.

    Raises:
        ValueError: Missing files, an unknown format, a policy whose hash differs from deploy.json,
            or a layout that disagrees with the joint list.
    """
    path = Path(path)
    policy_file, meta_file = path / "policy.pt", path / "deploy.json"
    for f in (policy_file, meta_file):
        if not f.is_file():
            raise ValueError(f"deployment {path}: missing {f.name}")
    meta = json.loads(meta_file.read_text())
    if meta.get("format") != DEPLOY_FORMAT:
        raise ValueError(f"deployment {path}: deploy.json format {meta.get('format')!r}, expected {DEPLOY_FORMAT}")
    if _sha256(policy_file) != meta["policy_sha256"]:
        raise ValueError(
            f"deployment {path}: policy.pt does not match the sha256 in deploy.json (corrupted or swapped)"
        )
    if len(meta["joint_names"]) != meta["action_dim"] or len(meta["default_joint_pos"]) != meta["action_dim"]:
        raise ValueError(f"deployment {path}: joint list and action_dim disagree")
    return torch.jit.load(str(policy_file), map_location="cpu"), meta
