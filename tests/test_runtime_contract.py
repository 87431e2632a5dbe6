"""The deployment contract: every corrupt bundle class is refused at load, before the first command,
with a message naming the file and the field, exit status 2 from the command line.

Each case copies ``docs/results/models/trot_blind_cpu`` (a robot-runnable bundle), breaks one thing
and runs the command line against a pseudo-terminal whose master side counts the bytes written to
it: 0 bytes, whatever the case.
"""

import hashlib
import json
import math
import os
import shutil
import tty
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from wlocomotion.runtime.cli import run_cli
from wlocomotion.runtime.control.contract import BundleError, check_policy, validate_deployment
from wlocomotion.runtime.control.controller import Controller
from wlocomotion.runtime.control.deployment import DEFAULT_IMU_SCALE, load_bundle, mid_travel_calibration
from wlocomotion.runtime.io.loopback import LoopbackRobot

REPO = Path(__file__).resolve().parent.parent
BLIND = REPO / "docs/results/models/trot_blind_cpu"
META = json.loads((BLIND / "deploy.json").read_text())
DROP = object()


def _set(meta: dict, path: str, value) -> dict:
    meta = json.loads(json.dumps(meta))
    keys = path.split(".")
    node = meta
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = int(keys[-1]) if isinstance(node, list) else keys[-1]
    if value is DROP:
        del node[last]
    else:
        node[last] = value
    return meta


def _shrunk_layout(meta):
    """The layout without its last field (45 inputs): the policy's first layer takes 57."""
    group = dict(meta["observation"][0])
    group["fields"], group["size"] = group["fields"][:-1], 45
    return {**meta, "observation": [group]}


CASES = {  # name: (change of deploy.json, text the refusal must contain)
    "action_scale NaN": (lambda m: _set(m, "action_scale", math.nan), "'action_scale' = nan"),
    "action_scale Inf": (lambda m: _set(m, "action_scale", math.inf), "'action_scale' = inf"),
    "action_scale negative": (lambda m: _set(m, "action_scale", -0.25), "'action_scale' = -0.25"),
    "action_scale 1e6": (
        lambda m: _set(m, "action_scale", 1e6),
        "'action_scale' = 1000000.0: must be a finite number in (0, 1]",
    ),
    "action_clip negative": (lambda m: _set(m, "action_clip", -4.0), "'action_clip' = -4.0"),
    "joint_lower -Inf": (lambda m: _set(m, "joint_lower.3", -math.inf), "'joint_lower[3]' = -inf"),
    "joint_upper +Inf": (lambda m: _set(m, "joint_upper.0", math.inf), "'joint_upper[0]' = inf"),
    "limits crossed": (lambda m: _set(m, "joint_lower.2", 0.0), "'joint_lower[2]' = 0.0 is not below 'joint_upper[2]'"),
    "default pose outside": (
        lambda m: _set(m, "default_joint_pos.1", 5.0),
        "'default_joint_pos[1]' = 5.0 is outside the joint limits [-0.686, 4.501]",
    ),
    "default pose NaN": (lambda m: _set(m, "default_joint_pos.0", math.nan), "'default_joint_pos[0]' = nan"),
    "kp NaN": (lambda m: _set(m, "kp", math.nan), "'kp' = nan"),
    "kp negative": (lambda m: _set(m, "kp", -20.0), "'kp' = -20.0: must be a finite gain in (0, 10000]"),
    "kd NaN": (lambda m: _set(m, "kd", math.nan), "'kd' = nan"),
    "kd negative": (lambda m: _set(m, "kd", -0.5), "'kd' = -0.5"),
    "control rate 0": (lambda m: _set(m, "control_rate_hz", 0), "'control_rate_hz' = 0"),
    "control rate string": (lambda m: _set(m, "control_rate_hz", "100"), "'control_rate_hz' = '100'"),
    "missing policy_sha256": (lambda m: _set(m, "policy_sha256", DROP), "'policy_sha256' = None"),
    "missing joint_names": (lambda m: _set(m, "joint_names", DROP), "'joint_names' = None"),
    "missing action_scale": (lambda m: _set(m, "action_scale", DROP), "'action_scale' is missing"),
    "missing action_clip": (lambda m: _set(m, "action_clip", DROP), "'action_clip' is missing"),
    "missing control_rate_hz": (lambda m: _set(m, "control_rate_hz", DROP), "'control_rate_hz' is missing"),
    "missing joint_upper": (lambda m: _set(m, "joint_upper", DROP), "'joint_upper' is missing"),
    "action_dim differs": (lambda m: _set(m, "action_dim", 8), "'action_dim' = 8"),
    "duplicate joint": (lambda m: _set(m, "joint_names.1", "LF_HAA"), "'joint_names'"),
    "format 1": (lambda m: _set(m, "format", 1), "'format' = 1"),
    "field start string": (
        lambda m: _set(m, "observation.0.fields.2.start", "24"),
        "'observation[0].fields[2].start' = '24'",
    ),
    "gait rate differs": (lambda m: _set(m, "gait.update_rate_hz", 50.0), "'observation': gait.update_rate_hz=50.0"),
    "layout smaller than the policy input": (
        _shrunk_layout,
        "the policy fails on a (1, 45) observation, the size "
        "deploy.json's 'observation' declares (RuntimeError: "
        "The size of tensor a (45) must match",
    ),
}


@pytest.fixture
def pty_port():
    """A pty slave for the command line; yields (port, bytes written to it so far)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)

    def written() -> int:
        total = 0
        while True:
            try:
                chunk = os.read(master, 4096)
            except (BlockingIOError, OSError):
                return total
            if not chunk:
                return total
            total += len(chunk)

    yield os.ttyname(slave), written
    os.close(master)
    os.close(slave)


def _bundle(tmp_path: Path, meta=None, *, raw: str | None = None) -> Path:
    out = tmp_path / "bundle"
    out.mkdir()
    shutil.copy(BLIND / "policy.pt", out / "policy.pt")
    (out / "deploy.json").write_text(raw if raw is not None else json.dumps(meta))
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_corrupt_bundle_is_refused_before_the_first_command(case, tmp_path, pty_port, capsys):
    change, expected = CASES[case]
    folder = _bundle(tmp_path, change(META))
    port, written = pty_port
    status = run_cli(["--deploy", str(folder), "--port", port, "--seconds", "1"])
    err = capsys.readouterr().err
    assert status == 2
    named = "policy.pt" if case.startswith("layout") else "deploy.json"  # the dry call names both files
    assert err.startswith(f"error: {folder / named}: "), err
    assert expected in err, err
    assert written() == 0  # not a byte reached the port


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        ("[1, 2, 3]", "deploy.json: holds a JSON list, expected an object"),
        ('{"format": 2, ', "deploy.json: not valid JSON (Expecting property name"),
        ("", "deploy.json: not valid JSON"),
    ],
)
def test_deploy_json_that_is_no_object_is_refused_naming_it(raw, expected, tmp_path, pty_port, capsys):
    folder = _bundle(tmp_path, raw=raw)
    port, written = pty_port
    assert run_cli(["--deploy", str(folder), "--port", port]) == 2
    assert expected in capsys.readouterr().err and written() == 0


def test_truncated_or_swapped_policy_is_refused(tmp_path, pty_port, capsys):
    folder = _bundle(tmp_path, META)
    data = (BLIND / "policy.pt").read_bytes()
    (folder / "policy.pt").write_bytes(data[: len(data) // 2])
    port, written = pty_port
    assert run_cli(["--deploy", str(folder), "--port", port]) == 2  # the hash no longer matches
    assert f"{folder / 'policy.pt'}: does not match 'policy_sha256'" in capsys.readouterr().err
    meta = {**META, "policy_sha256": hashlib.sha256(data[: len(data) // 2]).hexdigest()}
    (folder / "deploy.json").write_text(json.dumps(meta))  # a truncated file with a matching hash
    assert run_cli(["--deploy", str(folder), "--port", port]) == 2
    err = capsys.readouterr().err
    assert f"{folder / 'policy.pt'}: cannot be loaded as TorchScript (" in err, err
    assert written() == 0


class WrongShape(nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(obs.shape[0], 6)


class Float64(nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(obs.shape[0], 12, dtype=torch.float64)


class NanOnRandom(nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(obs.shape[0], 12) / obs.abs().sum()  # 0/0 = NaN for the zero observation


@pytest.mark.parametrize(
    ("policy", "expected"),
    [
        (WrongShape(), "returns torch.float32 (1, 6) for a (1, 57) observation, expected torch.float32 (1, 12)"),
        (Float64(), "returns torch.float64 (1, 12)"),
        (NanOnRandom(), "returns non-finite actions"),
    ],
)
def test_dry_call_checks_output_shape_dtype_and_finiteness(policy, expected, tmp_path, pty_port, capsys):
    folder = tmp_path / "b"
    folder.mkdir()
    torch.jit.script(policy).save(str(folder / "policy.pt"))
    meta = {**META, "policy_sha256": hashlib.sha256((folder / "policy.pt").read_bytes()).hexdigest()}
    (folder / "deploy.json").write_text(json.dumps(meta))
    port, written = pty_port
    assert run_cli(["--deploy", str(folder), "--port", port]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {folder / 'policy.pt'}: the policy") and expected in err, err
    assert written() == 0


def test_controller_checks_the_contract_of_a_dict_too():
    """Library use: ``Controller`` validates the meta it is given and dry-calls the policy."""
    policy, meta = load_bundle(BLIND)
    cal = mid_travel_calibration(meta["joint_names"])
    robot = LoopbackRobot(cal, DEFAULT_IMU_SCALE, np.asarray(meta["default_joint_pos"]))
    for change, expected in (CASES["action_scale NaN"], CASES["joint_lower -Inf"], CASES["kd negative"]):
        with pytest.raises(BundleError, match="^deploy.json: " + expected.replace("[", r"\[").replace("]", r"\]")):
            Controller(robot, policy, change(meta), calibration=cal)
    assert robot.commands == []
    with pytest.raises(BundleError, match=r"policy fails on a \(1, 45\) observation"):
        check_policy(policy, meta, 45)
    info = validate_deployment(meta)
    assert info["obs_dim"] == 57 and info["action_dim"] == 12
    np.testing.assert_allclose(info["joint_lower"], meta["joint_lower"])


def test_every_committed_robot_bundle_passes(tmp_path):
    """The contract is not stricter than the exporter: every action bundle in docs/ loads."""
    loaded = []
    for deploy in sorted((REPO / "docs/results/models").glob("*/deploy.json")):
        meta = json.loads(deploy.read_text())
        if (meta.get("output") or {}).get("kind", "action") != "action":
            continue
        fields = [f["name"] for g in meta["observation"] for f in g.get("fields", [])]
        if any(
            name
            not in (
                "joint_pos_rel",
                "joint_vel",
                "base_ang_vel",
                "projected_gravity",
                "command_vel",
                "gait_params",
                "gait_phase",
                "gait_clock",
                "last_action",
            )
            for name in fields
        ):
            continue  # privileged (teacher) bundles are refused, by design
        policy, loaded_meta = load_bundle(deploy.parent)
        assert loaded_meta == meta
        loaded.append(deploy.parent.name)
    assert loaded == ["trot_blind_cpu", "trot_student"]  # the blind policy and the student (policy + estimator)
