"""Student distillation (DAgger) and the student bundle: export parity over a trace with a reset."""

import pytest
import torch
from conftest import DEVICE

from wlocomotion.envs import GaitTrotEnv
from wlocomotion.modules.adapter import CentroidAdapter
from wlocomotion.modules.estimator import TerrainEstimator
from wlocomotion.modules.student import StudentPolicy
from wlocomotion.training.distill import DistillConfig, StudentDistiller


def _student(batch: int, history_length: int = 8) -> StudentPolicy:
    torch.manual_seed(0)
    return StudentPolicy(
        TerrainEstimator(hidden=16, heads=2),
        CentroidAdapter(batch, h_min=-0.05),
        hidden=(32, 32),
        history_length=history_length,
    ).to(DEVICE)


@pytest.mark.skipif(not DEVICE.startswith("cuda"), reason="cuDNN packs an LSTM's weights only on a GPU")
def test_a_copied_student_keeps_its_lstm_weights_packed():
    import warnings

    copy = _student(batch=3, history_length=50).for_batch(2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "RNN module weights are not part of single contiguous chunk of memory"
        out, _ = copy.estimator.lstm(torch.zeros(2, 50, 37, device=DEVICE))
    assert out.shape == (2, 50, 16)


def test_load_weights_skips_the_runtime_state_and_names_what_does_not_fit():
    a, b = _student(batch=3), _student(batch=5)
    with torch.no_grad():
        a.mlp[0].weight.add_(1.0)
    b.load_weights(a.weights())  # another batch size: the per-robot buffers are not copied
    assert torch.equal(a.mlp[0].weight, b.mlp[0].weight) and b.history.shape[0] == 5
    with pytest.raises(ValueError, match="missing.*mlp.0.weight"):
        b.load_weights({k: v for k, v in a.weights().items() if k != "mlp.0.weight"})


def test_dagger_fits_the_teacher(tmp_path):
    env = GaitTrotEnv(4, device=DEVICE, seed=0)
    torch.manual_seed(1)
    w = torch.randn(57 + 22, 12, device=DEVICE) * 0.05

    def teacher(x):  # a fixed, smooth "teacher" (a linear map of policy + privileged)
        return torch.tanh(x @ w)

    student = _student(4)
    d = StudentDistiller(
        env,
        teacher,
        ["policy", "privileged"],
        student,
        DistillConfig(iterations=3, steps_per_iteration=20, epochs=20, batch_size=64, learning_rate=3e-3),
        tmp_path,
    )
    hist = d.train()
    assert [h["beta"] for h in hist] == [1.0, 0.5, 0.25]
    assert hist[-1]["samples"] == 3 * 20 * 4
    assert hist[-1]["action_mse_online"] < hist[0]["action_mse_online"]  # the student learned to imitate
    assert (tmp_path / "distill" / "scalars" / "action_mse_fit.csv").is_file()


@pytest.mark.parametrize("history_length", [8, 50])  # full-window estimator; LSTM pipelined over the steps
def test_student_bundle_matches_eager_over_a_trace_with_reset(tmp_path, history_length):
    from wlocomotion.export import export_student, load_deployment

    env = GaitTrotEnv(1, device=DEVICE, seed=0)
    student = _student(1, history_length)
    student.norm.update(torch.randn(100, 59, device=DEVICE))
    export_student(student, env, tmp_path)
    bundle, meta = load_deployment(tmp_path)
    assert meta["estimator"]["history_length"] == history_length and meta["estimator"]["decision_every"] == 10
    eager = student.for_batch(1).cpu().eval()
    g = torch.Generator().manual_seed(2)
    obs = torch.randn(100, 1, 57, generator=g) * 0.3
    obs[:, :, 34] = 0.0
    one = torch.ones(1, dtype=torch.bool)
    eager.reset(one)
    bundle.reset(one)
    for k in range(100):
        if k == 55:
            eager.reset(one)
            bundle.reset(one)
        with torch.no_grad():
            a, b = eager(obs[k]), bundle(obs[k])
        assert torch.allclose(a, b, atol=1e-5), k
        assert torch.allclose(eager.height_command(), bundle.height_command(), atol=1e-7)


def test_committed_student_trots_on_ice_without_falling():
    """docs/results/models/trot_student (PPO-fine-tuned on one H100; table4.md): 1.5 m/s commanded on
    mu = 0.05 with observation noise. Measured 4 envs x 6 s (from standstill): adaptive 1.414 m/s, 1.80 cm per
    stance, -0.068 m, mu_est 0.074; fixed 1.087 m/s, 3.21 cm."""
    from pathlib import Path

    from wlocomotion.eval.evaluate import evaluate_friction, make_tracking_env
    from wlocomotion.modules.student import load_student

    bundle = Path(__file__).resolve().parent.parent / "docs/results/models/trot_student"
    runs, mu_est = {}, {}
    for adaptive in (True, False):
        env = make_tracking_env(4, 1.5, device=DEVICE, friction=0.05, obs_noise=1.0)
        student = load_student(bundle, 4, DEVICE)
        student.adaptive = adaptive
        student.reset(torch.ones(4, dtype=torch.bool, device=DEVICE))
        estimates = []

        def controller(td, s=student, log=estimates):
            action = s(td["policy"])
            log.append(s.estimate[:, 0].clone())
            return action, s.height_command() if s.adaptive else None

        with torch.no_grad():
            runs[adaptive] = evaluate_friction(env, controller, vx=1.5, seconds=6.0)
        mu_est[adaptive] = float(
            torch.stack(estimates[100:]).mean()
        )  # from 1 s on (the 50-step history fills in 0.5 s)
    on, off = runs[True], runs[False]
    assert on["falls"] == 0 and on["mean_speed"] > 1.3, on
    assert on["height_change"] < -0.05 and on["slide_mean_cm"] < 0.75 * off["slide_mean_cm"], (on, off)
    assert on["mean_speed"] > off["mean_speed"] + 0.15, (on, off)
    assert mu_est[True] < 0.2, mu_est  # the estimator knows it is on ice (true mu 0.05)


def test_committed_teacher_v3_follows_the_height_command():
    """docs/results/models/trot_teacher_v3_cpu: the base follows h_com (teacher v2 did not; table4.md)."""
    from pathlib import Path

    from wlocomotion.eval.evaluate import evaluate_friction, make_tracking_env
    from wlocomotion.export import load_deployment

    policy, meta = load_deployment(Path(__file__).resolve().parent.parent / "docs/results/models/trot_teacher_v3_cpu")
    policy = policy.to(DEVICE)
    keys = [o["key"] for o in meta["observation"]]
    heights = {}
    for h in (0.0, -0.08):
        env = make_tracking_env(4, 1.5, device=DEVICE, friction=1.0)
        command = torch.full((4,), h, device=DEVICE)
        with torch.no_grad():
            r = evaluate_friction(
                env,
                lambda td, command=command: (policy(torch.cat([td[k] for k in keys], -1)), command),
                vx=1.5,
                seconds=4.0,
            )
        assert r["falls"] == 0, (h, r)
        heights[h] = r["height_change"]
    # measured (8 envs, 6 s): -0.008 m at h_com = 0 and -0.076 m at -0.1; within 3 cm of each command here
    assert abs(heights[0.0]) < 0.03 and abs(heights[-0.08] + 0.08) < 0.03, heights
    assert heights[0.0] - heights[-0.08] > 0.05, heights


def test_committed_student_friction_rule_lowers_more_on_ice():
    """docs/results/models/trot_student's adapter (friction rule, c = 0.1 m, mu_ref = 1.25): 4 envs x 5 s at
    1.5 m/s without observation noise, measured -0.068 m on mu = 0.05 and -0.046 m on mu = 1, no falls (the rule
    lowers by c * (1 - mu_est / mu_ref), so it lowers on mu = 1 too, less than on ice)."""
    from pathlib import Path

    from wlocomotion.eval.evaluate import evaluate_friction, make_tracking_env
    from wlocomotion.modules.student import load_student

    bundle = Path(__file__).resolve().parent.parent / "docs/results/models/trot_student"
    heights = {}
    for mu in (0.05, 1.0):
        env = make_tracking_env(4, 1.5, device=DEVICE, friction=mu)
        student = load_student(bundle, 4, DEVICE)
        assert student.adapter.rule == "friction" and student.adaptive
        student.reset(torch.ones(4, dtype=torch.bool, device=DEVICE))
        with torch.no_grad():
            r = evaluate_friction(
                env, lambda td, student=student: (student(td["policy"]), student.height_command()), vx=1.5, seconds=5.0
            )
        assert r["falls"] == 0, (mu, r)
        heights[mu] = r["height_change"]
    assert -0.08 < heights[0.05] < -0.055 and -0.06 < heights[1.0] < -0.03, heights
    assert heights[0.05] < heights[1.0] - 0.01, heights


def test_tracking_envs_are_copies_without_observation_noise_and_samples_with_it():
    from wlocomotion.eval.evaluate import make_tracking_env

    for noise, same in ((0.0, True), (1.0, False)):
        env = make_tracking_env(2, 1.0, device=DEVICE, obs_noise=noise)
        td = env.reset()
        for _ in range(3):
            td = env.step(td.set("action", torch.zeros(2, 12, device=DEVICE)))["next"]
        assert torch.equal(td["policy"][0], td["policy"][1]) == same
