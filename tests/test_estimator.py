"""Decision layer: LSTM-attention terrain estimator, its loss, the centroid adapter and the env's history buffer."""

import pytest
import torch
from conftest import DEVICE

from wlocomotion.modules.adapter import CentroidAdapter
from wlocomotion.modules.estimator import ALPHA, BETA, TerrainEstimator, estimator_loss, make_estimator_module


@pytest.fixture(scope="module")
def estimator():
    torch.manual_seed(0)
    return TerrainEstimator().eval()


def test_shapes_and_tensordict_keys(estimator):
    from tensordict import TensorDict

    b = 6
    td = TensorDict(
        {
            "history": torch.randn(b, 50, 37),
            "history_mask": torch.ones(b, 50, dtype=torch.bool),
            "command": torch.randn(b, 3),
        },
        batch_size=[b],
    )
    out = make_estimator_module(estimator)(td)
    assert out["mu_est"].shape == (b, 1) and out["slide_est"].shape == (b, 1)
    assert bool((out["mu_est"] > 0).all()) and bool((out["slide_est"] >= 0).all())
    assert sum(p.numel() for n, p in estimator.named_parameters() if n.startswith("lstm")) == 4 * 128 * (37 + 128 + 2)


def test_masked_history_entries_do_not_matter(estimator):
    """Entries from before the episode start (mask False) cannot change the estimate."""
    g = torch.Generator().manual_seed(1)
    hist = torch.randn(4, 50, 37, generator=g)
    mask = torch.ones(4, 50, dtype=torch.bool)
    mask[:, :30] = False  # only the last 20 steps were recorded in this episode
    cmd = torch.randn(4, 3, generator=g)
    other = hist.clone()
    other[:, :30] = torch.randn(4, 30, 37, generator=g) * 100
    with torch.no_grad():
        a, b = estimator(hist, mask, cmd), estimator(other, mask, cmd)
        c = estimator(other, torch.ones_like(mask), cmd)
    assert torch.allclose(a[0], b[0], atol=1e-6) and torch.allclose(a[1], b[1], atol=1e-8)
    assert not torch.allclose(a[0], c[0], atol=1e-4)  # ... while valid entries do


def test_estimator_scripts_and_matches_eager(estimator):
    scripted = torch.jit.script(estimator)
    hist, mask, cmd = torch.randn(3, 50, 37), torch.rand(3, 50) > 0.3, torch.randn(3, 3)
    mask[:, -1] = True
    with torch.no_grad():
        for x, y in zip(estimator(hist, mask, cmd), scripted(hist, mask, cmd)):
            assert torch.allclose(x, y, atol=1e-6)


def test_loss_weights():
    mu_e, mu_t = torch.tensor([[0.5], [1.0]]), torch.tensor([[0.3], [1.0]])
    d_e, d_t = torch.tensor([[0.02], [0.01]]), torch.tensor([[0.01], [0.01]])
    loss, parts = estimator_loss(mu_e, mu_t, d_e, d_t)
    mu_mse = (0.2**2 + 0.0) / 2
    slide_mse = (1.0**2 + 0.0) / 2  # 1 cm error in cm units
    assert (ALPHA, BETA) == (0.2, 0.8)
    assert float(loss) == pytest.approx(0.2 * mu_mse + 0.8 * slide_mse, rel=1e-6)
    assert float(parts["mu_mse"]) == pytest.approx(mu_mse) and float(parts["slide_mse"]) == pytest.approx(slide_mse)


def test_adapter_clip_rate_limit_and_reset():
    ad = CentroidAdapter(2, h_base=0.0, h_min=-0.06, h_max=0.0, gain=0.05, rate_max=0.1, dt=0.1, window=50)
    steady = torch.tensor([0.003, 0.003])
    for _ in range(10):  # constant slide: no deviation from the average, no change
        h = ad(steady)
    assert torch.allclose(h, torch.zeros(2), atol=1e-7)
    prev = h.clone()
    hs = []
    for _ in range(30):  # robot 0 suddenly slides 10x more: lower the COM, at most 1 cm per decision step
        h = ad(torch.tensor([0.03, 0.003]))
        assert float((h - prev).abs().max()) <= 0.1 * 0.1 + 1e-7
        prev = h.clone()
        hs.append(float(h[0]))
    assert hs[0] == pytest.approx(-0.01, abs=1e-6)  # rate-limited first step
    assert min(hs) >= -0.06 - 1e-7 and min(hs) == pytest.approx(-0.06, abs=1e-6)  # clipped at h_min
    assert abs(float(h[1])) < 1e-7
    ad.reset(torch.tensor([True, False]))
    assert float(ad.h_cmd[0]) == 0.0 and int(ad.count[0]) == 0 and int(ad.count[1]) == 40
    scripted = torch.jit.script(CentroidAdapter(1))
    assert scripted(torch.tensor([0.01])).shape == (1,)
    with pytest.raises(ValueError, match="h_min"):
        CentroidAdapter(1, h_base=0.1, h_max=0.0)


def test_adapter_friction_rule_lowers_on_low_friction_only():
    ad = CentroidAdapter(3, h_min=-0.1, h_max=0.0, gain=0.1, rate_max=0.1, dt=0.1, rule="friction", mu_ref=0.5)
    mu = torch.tensor([1.0, 0.25, 0.05])
    for _ in range(20):  # slides vary wildly; the friction rule ignores them
        h = ad(torch.rand(3) * 0.05, None, mu)
    # Δh = 0.1 * clip(1 - mu / 0.5, 0, 1): 0, 0.05, 0.09 m
    assert torch.allclose(h, torch.tensor([0.0, -0.05, -0.09]), atol=1e-6)
    assert int(ad.count[0]) == 20  # the slide history is still kept
    with pytest.raises(ValueError, match="needs mu"):
        ad(torch.zeros(3))
    with pytest.raises(ValueError, match="'speed'"):
        CentroidAdapter(1, rule="speed")
    scripted = torch.jit.script(CentroidAdapter(2, h_min=-0.1, gain=0.1, rule="friction"))
    assert torch.allclose(
        scripted(torch.zeros(2), None, torch.tensor([0.0, 1.0])), torch.tensor([-0.01, 0.0])
    )  # rate limit


def test_env_history_buffer_resets_per_env():
    from torchrl.envs.utils import check_env_specs

    from wlocomotion.envs import GaitTrotEnv

    env = GaitTrotEnv(3, device=DEVICE, history_length=6, obs_noise=1.0)
    td = env.reset()
    assert td["history"].shape == (3, 6, 37) and td["history_mask"].sum().item() == 3  # only the reset state
    for _ in range(4):
        td = env.step(td.set("action", torch.zeros(3, 12, device=DEVICE)))["next"]
        assert torch.allclose(td["history"][:, -1], td["policy"][:, 0:37])  # newest entry = this step's s_t
        assert torch.equal(td["foot_slip"], env.world.foot_slip_speed)  # the slide label's source
    assert td["history_mask"].sum(-1).tolist() == [5, 5, 5]
    kept = td["history"][1:].clone()
    out = env.reset(td.set("_reset", torch.tensor([[True], [False], [False]], device=DEVICE)))
    assert out["history_mask"].sum(-1).tolist() == [1, 5, 5]
    assert torch.equal(out["history"][1:], kept)  # the other envs' histories are untouched
    assert torch.count_nonzero(out["history"][0, :-1]) == 0
    check_env_specs(env)


def test_future_slide_label_definition():
    from wlocomotion.training.estimation import future_slide

    T, N, dt, W = 8, 2, 0.01, 3
    slip = torch.zeros(T, N, 4)
    slip[:, 0, 0] = 4.0  # env 0: one foot slides at 4 m/s -> mean over feet 1 m/s -> 1 cm per step
    slip[2, 1, :] = 2.0  # env 1: all feet slide at step 2 only
    done = torch.zeros(T, N, dtype=torch.bool)
    done[4, 1] = True  # env 1's episode ends at step 4
    d, valid = future_slide(slip, done, dt, W)
    assert torch.allclose(d[:, 0][valid[:, 0]], torch.full((T - W + 1,), 3 * 0.01))
    assert valid[:, 0].tolist() == [True] * (T - W + 1) + [False] * (W - 1)
    # env 1: windows [0,2], [1,3], [2,4] are valid (the episode may end at a window's last step), [3,5] is not
    assert valid[:, 1].tolist()[:4] == [True, True, True, False]
    assert d[0, 1] == pytest.approx(2.0 * dt) and d[2, 1] == pytest.approx(2.0 * dt)


def test_collect_and_train_estimator_tiny(tmp_path):
    from wlocomotion.envs import GaitTrotEnv
    from wlocomotion.training.estimation import (
        EstimatorTrainConfig,
        collect_estimator_data,
        evaluate_estimator,
        train_estimator,
    )

    env = GaitTrotEnv(2, device=DEVICE, history_length=8)
    data = collect_estimator_data(
        env,
        lambda obs: torch.zeros(obs.shape[0], 12, device=obs.device),
        ["policy"],
        30,
        friction_range=(0.1, 0.9),
        friction_interval=10,
        progress=False,
    )
    assert data["history"].shape[1:] == (8, 37) and data["mu"].shape[0] == 2 * (30 - 10 + 1)
    assert float(data["mu"].min()) >= 0.1 and float(data["mu"].max()) <= 0.9
    est = TerrainEstimator(hidden=16, heads=2)
    before = evaluate_estimator(est, data)["mu_rmse"]
    hist = train_estimator(
        est, data, EstimatorTrainConfig(epochs=15, batch_size=16, learning_rate=3e-3), progress=False
    )
    assert hist[-1]["loss"] < hist[0]["loss"]
    assert evaluate_estimator(est, data)["mu_rmse"] < before


def test_estimator_data_record_every_keeps_every_nth_step():
    from wlocomotion.envs import GaitTrotEnv
    from wlocomotion.training.estimation import collect_estimator_data

    def zero(obs):
        return torch.zeros(obs.shape[0], 12, device=obs.device)

    full, sub = (
        collect_estimator_data(
            GaitTrotEnv(2, device=DEVICE, history_length=8, seed=3),
            zero,
            ["policy"],
            30,
            friction_range=(0.3, 0.3),
            record_every=r,
            progress=False,
        )
        for r in (1, 5)
    )
    rows = torch.arange(30 - 10 + 1).reshape(-1, 1) * 2 + torch.arange(2)  # (step, env) rows of the full data
    keep = rows[::5].flatten()
    assert sub["history"].shape[0] == keep.numel() == 2 * 5
    for k in ("history", "slide", "mu"):
        assert torch.allclose(sub[k], full[k][keep]), k
    with pytest.raises(ValueError, match="record_every"):
        collect_estimator_data(GaitTrotEnv(1, device=DEVICE, history_length=8), zero, ["policy"], 5, record_every=0)


@pytest.mark.parametrize("history_length", [50, 20])
def test_pipelined_student_lstm_equals_the_full_window_estimator(estimator, history_length):
    """The student runs the LSTM 5 entries per control step; every 10 Hz estimate must equal the estimator
    run on the whole window, including rows reset mid-window and a partial reset."""
    from wlocomotion.modules.student import StudentPolicy

    b, L = 3, history_length
    student = StudentPolicy(estimator, CentroidAdapter(b), history_length=L).eval()
    assert student.pipelined and student.chunk == L // 10
    g = torch.Generator().manual_seed(5)
    history = torch.zeros(b, L, 37)
    count = torch.zeros(b, dtype=torch.long)
    steps = torch.zeros(b, dtype=torch.long)
    checked = 0
    for k in range(130):
        if k in (37, 81):  # partial resets: row 1, then rows 0 and 2
            mask = torch.tensor([False, True, False]) if k == 37 else torch.tensor([True, False, True])
            student.reset(mask)
            history[mask] = 0.0
            count[mask] = 0
            steps[mask] = 0
        obs = torch.randn(b, 57, generator=g) * 0.5
        history = torch.cat([history[:, 1:], obs[:, None, :37]], dim=1)
        count = (count + 1).clamp(max=L)
        decide = steps % 10 == 0
        with torch.no_grad():
            student.observe(obs)
            valid = torch.arange(L)[None] >= (L - count)[:, None]
            mu, slide = estimator(history, valid, obs[:, 30:33])
        steps += 1
        for r in torch.nonzero(decide).flatten().tolist():
            assert torch.allclose(student.estimate[r, 0], mu[r, 0], atol=1e-5), (k, r)
            assert torch.allclose(student.estimate[r, 1], slide[r, 0], atol=1e-7), (k, r)
            checked += 1
    assert checked >= 35


def test_student_falls_back_to_the_full_window_when_not_divisible(estimator):
    from wlocomotion.modules.student import StudentPolicy

    assert not StudentPolicy(estimator, CentroidAdapter(1), history_length=8).pipelined
