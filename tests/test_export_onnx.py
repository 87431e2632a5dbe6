"""ONNX export of the stateless policies: onnxruntime against the eager network, and the contract as metadata.

The SpotDog actor (trajectory generator and IK inside, phase as an explicit input) is checked in
``test_spotdog_env.py``, next to its TorchScript check, on the env it is exported from.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from wlocomotion.export import export_onnx, export_policy, load_deployment
from wlocomotion.modules.policies import GaussianHead
from wlocomotion.robots import load_robot

MODELS = Path(__file__).resolve().parent.parent / "docs/results/models"


def _session(path: Path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _metadata(path: Path) -> dict:
    return {p.key: json.loads(p.value) for p in onnx.load(str(path)).metadata_props}


@pytest.mark.parametrize("observation", [{"policy": 57, "privileged": 22}, {"policy": 57}], ids=["teacher", "blind"])
def test_onnx_policy_matches_eager_and_carries_the_contract(observation, tmp_path):
    torch.manual_seed(0)
    size = sum(observation.values())
    head = GaussianHead(size, 12, (64, 32), 1.0)
    head.norm.update(2.0 * torch.randn(4096, size) + torch.linspace(-1, 1, size))  # a non-trivial normaliser
    export_policy(
        head,
        tmp_path,
        robot=load_robot("trot12"),
        observation=observation,
        action_scale=0.25,
        action_clip=4.0,
        control_rate_hz=100.0,
    )
    session = _session(tmp_path / "policy.onnx")
    (inp,), (out,) = session.get_inputs(), session.get_outputs()
    assert (inp.name, inp.shape, out.name, out.shape) == ("observation", ["batch", size], "action", ["batch", 12])
    obs = 3.0 * torch.randn(100, size)
    with torch.no_grad():
        eager = head(obs)[0].numpy()
    onnx_batch = session.run(None, {"observation": obs.numpy()})[0]
    onnx_rows = np.concatenate([session.run(None, {"observation": obs[i : i + 1].numpy()})[0] for i in range(100)])
    gap = max(np.abs(onnx_batch - eager).max(), np.abs(onnx_rows - eager).max())
    print(f"{'+'.join(observation)}: ONNX vs eager, 100 random observations: max |diff| {gap:.2e}")
    assert gap < 1e-5 and np.abs(eager).max() > 0.1  # the actions are not all ~0
    assert _metadata(tmp_path / "policy.onnx") == json.loads((tmp_path / "deploy.json").read_text())


def test_committed_blind_onnx_equals_its_torchscript():
    """``trot_blind_cpu/policy.onnx`` (made by ``export_onnx``) is the TorchScript policy beside it."""
    folder = MODELS / "trot_blind_cpu"
    traced, meta = load_deployment(folder)
    assert _metadata(folder / "policy.onnx") == meta
    obs = 3.0 * torch.randn(100, 57, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        expected = traced(obs).numpy()
    got = _session(folder / "policy.onnx").run(["action"], {"observation": obs.numpy()})[0]
    assert np.abs(got - expected).max() < 1e-5


def test_export_onnx_converts_an_existing_bundle_and_refuses_stateful_ones(tmp_path):
    folder = tmp_path / "teacher"
    shutil.copytree(MODELS / "trot_teacher_cpu", folder)
    traced, meta = load_deployment(folder)
    path = export_onnx(folder)
    assert path == folder / "policy.onnx" and _metadata(path) == meta
    obs = 3.0 * torch.randn(100, 79, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        expected = traced(obs).numpy()
    assert np.abs(_session(path).run(None, {"observation": obs.numpy()})[0] - expected).max() < 1e-5
    with pytest.raises(ValueError, match="with an estimator"):
        export_onnx(MODELS / "trot_student")
    with pytest.raises(ValueError, match="output kind 'joint_targets'.*export_policy"):
        export_onnx(MODELS / "spotdog_td3_residual")
