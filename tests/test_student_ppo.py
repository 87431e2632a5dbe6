"""PPO fine-tuning of a distilled student: the decision layer in the collector, the warm start, the copy back."""

import pytest
import torch
from conftest import DEVICE

from wlocomotion.envs import GaitTrotEnv
from wlocomotion.modules.adapter import CentroidAdapter
from wlocomotion.modules.estimator import TerrainEstimator
from wlocomotion.modules.student import StudentPolicy
from wlocomotion.training import PPOConfig
from wlocomotion.training.estimation import future_slide
from wlocomotion.training.student_ppo import EstimatorRefit, StudentFeatures, copy_actor_into_student, make_student_ppo


def _student(batch: int, mu_ref: float = 0.5) -> StudentPolicy:
    torch.manual_seed(0)
    adapter = CentroidAdapter(batch, h_min=-0.1, gain=0.1, rule="friction", mu_ref=mu_ref)
    return StudentPolicy(TerrainEstimator(hidden=16, heads=2), adapter, hidden=(32, 32), history_length=10).to(DEVICE)


def test_features_reset_only_the_rows_marked_is_init_and_send_the_height_command():
    student, sent = _student(3), []
    features = StudentFeatures(student, sent.append)
    obs = torch.randn(3, 57, device=DEVICE)
    for _ in range(4):
        features(obs, torch.zeros(3, 1, dtype=torch.bool, device=DEVICE))
    assert student.count.tolist() == [4, 4, 4]
    x = features(obs, torch.tensor([[False], [True], [False]], device=DEVICE))
    assert student.count.tolist() == [5, 1, 5] and student.steps.tolist() == [5, 1, 5]
    assert x.shape == (3, 59) and len(sent) == 5
    assert torch.equal(sent[-1], student.height_command())
    assert torch.equal(x[:, 34], student.height_command())  # the MLP sees the adapter's h_com, not the env's


def test_fixed_rows_keep_the_centroid_at_h_base_while_the_others_follow_the_adapter():
    student, sent = _student(4, mu_ref=10.0), []  # mu_est < 10: the adapter lowers every row
    fixed = torch.tensor([False, True, False, True], device=DEVICE)
    features = StudentFeatures(student, sent.append, fixed)
    obs, fresh = torch.randn(4, 57, device=DEVICE), torch.zeros(4, 1, dtype=torch.bool, device=DEVICE)
    for _ in range(25):  # three decisions of 10 steps: the adapter lowers by at most 0.01 m per decision
        x = features(obs, fresh)
    h = student.height_command()
    assert bool((h < -0.015).all()), h  # the adapter itself lowers every row
    assert x[:, 34].tolist() == pytest.approx([h[0].item(), 0.0, h[2].item(), 0.0])
    assert torch.equal(sent[-1], x[:, 34])  # the env is sent what the MLP sees
    with pytest.raises(ValueError, match=r"fixed_rows must have shape \(4,\), got \(3,\)"):
        StudentFeatures(student, None, fixed[:3])


def test_fine_tuning_starts_from_the_student_and_writes_back(tmp_path):
    n = 4
    env = GaitTrotEnv(n, device=DEVICE, seed=0, friction_range=(0.05, 1.0))
    student = _student(n)
    with torch.no_grad():
        student.norm.mean.normal_()  # a non-trivial normaliser must travel too
        student.norm.var.uniform_(0.5, 2.0)
    before = {k: v.clone() for k, v in student.weights().items()}
    cfg = PPOConfig(iterations=3, steps_per_env=8, critic_hidden=(32,), init_std=0.3, critic_warmup=2, seed=0)
    trainer = make_student_ppo(env, student, cfg, tmp_path)
    head = trainer.actor.module[0].module
    x = torch.randn(5, 59, device=DEVICE)
    assert torch.allclose(head(x)[0], student.act(x), atol=1e-6)  # the Gaussian's mean is the student
    assert torch.allclose(head.log_std.exp(), torch.full((12,), 0.3, device=DEVICE))
    critic0 = [p.clone() for p in trainer.critic.parameters()]
    trainer.train(2)  # the critic warm-up: the actor must not move
    assert all(torch.equal(v, before[f"mlp.{k}"]) for k, v in head.mlp.state_dict().items())
    assert any(not torch.equal(a, b) for a, b in zip(trainer.critic.parameters(), critic0))
    assert env.commands[:, 4].tolist() == pytest.approx(student.height_command().tolist())
    trainer.train(3)  # one PPO step on the actor
    assert not torch.equal(head.mlp[0].weight, before["mlp.0.weight"])
    copy_actor_into_student(trainer, student)
    assert torch.allclose(head(x)[0], student.act(x), atol=1e-6)
    assert all(torch.equal(v, before[k]) for k, v in student.weights().items() if k.startswith("estimator."))


def test_make_student_ppo_rejects_a_student_of_another_batch_and_a_critic_that_does_not_fit(tmp_path):
    env = GaitTrotEnv(2, device=DEVICE, seed=0)
    with pytest.raises(ValueError, match="serves 3 robots, the env has 2"):
        make_student_ppo(env, _student(3), PPOConfig(), tmp_path)
    with pytest.raises(ValueError, match="critic_state does not fit"):
        make_student_ppo(
            env,
            _student(2),
            PPOConfig(critic_hidden=(32,)),
            tmp_path,
            critic_state={"module.mlp.0.weight": torch.zeros(7, 7)},
        )
    with pytest.raises(ValueError, match="fixed_fraction must be in"):
        make_student_ppo(env, _student(2), PPOConfig(), tmp_path, fixed_fraction=1.0)
    blind = _student(2)
    blind.adaptive = False
    with pytest.raises(ValueError, match="needs an adaptive student, got 0.5"):
        make_student_ppo(env, blind, PPOConfig(), tmp_path, fixed_fraction=0.5)


def test_fine_tuning_with_a_fixed_fraction_holds_those_envs_at_h_com_0(tmp_path):
    n = 4
    env = GaitTrotEnv(n, device=DEVICE, seed=0, friction_range=(0.05, 1.0))
    student = _student(n, mu_ref=10.0)
    cfg = PPOConfig(iterations=2, steps_per_env=16, critic_hidden=(32,), critic_warmup=2, seed=0)
    trainer = make_student_ppo(env, student, cfg, tmp_path, fixed_fraction=0.5)
    trainer.train(2)
    h, sent = student.height_command(), env.commands[:, 4]
    fixed = sent == 0.0
    assert int(fixed.sum()) == 2 and bool((h < -0.01).all()), (h, sent)  # half the envs: a fixed centroid
    assert sent[~fixed].tolist() == pytest.approx(h[~fixed].tolist())


def _batch(n: int = 3, t: int = 16, L: int = 10):
    """A PPO-like batch (N, T) with a friction that the history reveals: the states scale with μ."""
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    mu = torch.rand(n, 1, 1, generator=g) * 0.9 + 0.05
    hist = torch.randn(n, t, L, 37, generator=g) * 0.1 + mu[..., None]
    done = torch.zeros(n, t, 1, dtype=torch.bool)
    done[1, 5] = True  # env 1's episode ends after step 5
    slip = torch.rand(n, t, 4, generator=g) * (1.0 - mu)
    return TensorDict(
        {
            "history": hist,
            "history_mask": torch.ones(n, t, L, dtype=torch.bool),
            "command": torch.zeros(n, t, 3),
            "privileged": torch.cat([mu.expand(n, t, 1), torch.zeros(n, t, 21)], -1),
            "next": {"foot_slip": slip, "done": done},
        },
        batch_size=[n, t],
    ).to(DEVICE)


def test_estimator_refit_uses_the_slide_label_and_learns_the_friction(monkeypatch):
    import wlocomotion.training.student_ppo as sp

    batch = _batch()
    torch.manual_seed(0)
    est = TerrainEstimator(hidden=16, heads=2).to(DEVICE).requires_grad_(False)
    seen, real_loss = [], sp.estimator_loss

    def spy(mu, mu_true, sl, sl_true):
        seen.append(sl_true.clone())
        return real_loss(mu, mu_true, sl, sl_true)

    refit = EstimatorRefit(est, dt=0.01, learning_rate=3e-3, batch_size=1000, input_noise=0.0)
    monkeypatch.setattr(sp, "estimator_loss", spy)
    first = refit(batch)
    monkeypatch.undo()
    d, valid = future_slide(
        batch["next", "foot_slip"].transpose(0, 1), batch["next", "done"][..., 0].transpose(0, 1), 0.01
    )
    assert seen[0].shape[0] == int(valid.sum()) == 3 * 7 - 6  # 16 - 10 + 1 steps per env; 6 of env 1 cross its end
    assert torch.allclose(seen[0].sort(0).values.flatten(), d.T[valid.T].sort().values)
    for _ in range(150):
        last = refit(batch)
    assert last["estimator_mu_rmse"] < 0.3 * first["estimator_mu_rmse"]
    assert not any(p.requires_grad for p in est.parameters()) and not est.training  # frozen between refits
    fresh = TerrainEstimator(hidden=16, heads=2).to(DEVICE)
    again = EstimatorRefit(fresh, dt=0.01)
    again.load_state_dict(refit.state_dict())  # what a PPO checkpoint holds (PPOTrainer saves it)
    assert all(torch.equal(a, b) for a, b in zip(fresh.state_dict().values(), est.state_dict().values()))
    small = EstimatorRefit(est, dt=0.01, max_samples=4)
    assert small(batch)["estimator_loss"] > 0  # a random subset of 4 labelled samples
    with pytest.raises(ValueError, match="max_samples >= 1"):
        EstimatorRefit(est, dt=0.01, max_samples=0)
