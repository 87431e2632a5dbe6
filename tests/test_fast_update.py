"""The device-side PPO and TD3 updates equal the eager reference loops.

On the CPU the fast paths run as plain functions (CUDA graphs need CUDA): these tests check the
function that the graphs record — same parameters after the same mini-batch steps, the same
learning-rate sequence, the same sampling distribution.
"""

import contextlib
import math

import pytest
import torch
from conftest import DEVICE

from wlocomotion.envs import SpotDogSlopeEnv, TrotEnv
from wlocomotion.training import PPOConfig, PPOTrainer
from wlocomotion.training.ppo_update import LR_FACTOR, LR_MAX, LR_MIN, adapt_learning_rate
from wlocomotion.training.td3 import TD3Config, TD3Trainer
from wlocomotion.training.td3_update import uniform_indices

SMALL = dict(actor_hidden=(64, 64), critic_hidden=(64, 64), steps_per_env=8, save_interval=1000)
ATOL = 2e-6
"""Parameter tolerance: fused and single-tensor Adam round differently (~1e-8 per step here)."""
TD3_TINY = dict(
    steps_per_env=8,
    init_random_steps=16,
    batch_size=8,
    actor_hidden=(16,),
    critic_hidden=(16,),
    preactivation_penalty=0.01,
    prior_anchor=2.5,
)
"""A TD3 run on one 16-transition batch of 2 envs, mini-batches of 8 (both actor-loss terms on)."""


@contextlib.contextmanager
def no_host_reads():
    """Make every Python-level read of a tensor's value raise: inside a CUDA graph each would be a
    device synchronisation that the capture cannot record (on CUDA, a failed capture)."""
    saved = {name: getattr(torch.Tensor, name) for name in ("__bool__", "item", "tolist", "__float__", "__int__")}

    def refuse(name):
        def read(self, *args, **kwargs):
            raise RuntimeError(f"host read: Tensor.{name}")

        return read

    for name in saved:
        setattr(torch.Tensor, name, refuse(name))
    try:
        yield
    finally:
        for name, fn in saved.items():
            setattr(torch.Tensor, name, fn)


def host_rule(lr: float, kl: float, desired: float) -> float:
    """The eager trainer's rule on Python floats."""
    if kl > 2.0 * desired:
        return max(LR_MIN, lr / LR_FACTOR)
    if kl < 0.5 * desired:
        return min(LR_MAX, lr * LR_FACTOR)
    return lr


def test_device_kl_rule_gives_the_host_rules_learning_rate_sequence():
    g = torch.Generator().manual_seed(0)
    kls = torch.rand(400, generator=g, dtype=torch.float32) * 0.05  # around the thresholds 0.005 and 0.02
    kls[50:120] = 1.0  # long enough to pin the rate at its floor
    kls[200:300] = 0.0  # and at its ceiling
    lr_host, lr_dev = 1e-3, torch.tensor(1e-3, dtype=torch.float64)
    seen = set()
    for kl in kls:
        lr_host = host_rule(lr_host, float(kl), 0.01)
        adapt_learning_rate(lr_dev, kl, 0.01)
        assert float(lr_dev) == lr_host  # bit-identical: both in float64
        seen.add(lr_host)
    assert LR_MIN in seen and LR_MAX in seen and len(seen) > 10


@pytest.fixture(scope="module")
def trot_env():
    return TrotEnv(16, device=DEVICE, seed=0, command_ranges={"vx": (0.0, 1.0), "vy": (0.0, 0.0), "wz": (0.0, 0.0)})


@pytest.mark.parametrize("critic_warmup", [0, 5])
def test_fast_ppo_update_equals_the_eager_update(trot_env, tmp_path, critic_warmup):
    eager = PPOTrainer(trot_env, PPOConfig(fast_update=False, critic_warmup=critic_warmup, **SMALL), tmp_path / "e")
    fast = PPOTrainer(trot_env, PPOConfig(fast_update=True, critic_warmup=critic_warmup, **SMALL), tmp_path / "f")
    for p, q in zip(eager.loss.parameters(), fast.loss.parameters()):
        assert torch.equal(p, q)  # same seed, same initial networks
    collector = eager.make_collector()
    batches = iter(collector)
    for it in range(3):  # 3 iterations × 20 mini-batch steps, the rate adapting after each
        batch = next(batches)
        torch.manual_seed(it)
        m_eager = eager._update(batch.clone())
        torch.manual_seed(it)
        m_fast = fast._update(batch.clone())
        assert fast.lr == eager.lr  # the same rate sequence ends at the same value
        diff = max(float((p - q).detach().abs().max()) for p, q in zip(eager.loss.parameters(), fast.loss.parameters()))
        assert diff < ATOL, (it, diff)
        for k in ("loss_objective", "loss_critic", "kl", "clip_fraction", "entropy"):
            assert m_fast[k] == pytest.approx(m_eager[k], rel=1e-4, abs=1e-6), k
        eager.iteration += 1
        fast.iteration += 1
    collector.shutdown()
    if critic_warmup:  # the warm-up moves only the critic and keeps the rate
        assert fast.lr == 1e-3
    else:
        assert fast.lr != 1e-3


def test_the_compiled_mini_batch_loss_gives_the_same_update(trot_env, tmp_path):
    """``compile_update``: the loss and KL through ``torch.compile`` (its backward too), the same parameters,
    learning rates and metrics as the uncompiled fast update after 2 iterations × 20 mini-batch steps."""
    plain, compiled = (
        PPOTrainer(trot_env, PPOConfig(compile_update=c, **SMALL), tmp_path / str(c)) for c in (False, True)
    )
    collector = plain.make_collector()
    batches = iter(collector)
    for it in range(2):
        batch = next(batches)
        torch.manual_seed(it)
        m_plain = plain._update(batch.clone())
        torch.manual_seed(it)
        m_compiled = compiled._update(batch.clone())
        assert compiled.lr == plain.lr
        diff = max(
            float((p - q).detach().abs().max()) for p, q in zip(plain.loss.parameters(), compiled.loss.parameters())
        )
        assert diff < ATOL, (it, diff)
        for k in ("loss_objective", "loss_critic", "kl", "clip_fraction", "entropy"):
            assert m_compiled[k] == pytest.approx(m_plain[k], rel=1e-4, abs=1e-6), k
    collector.shutdown()
    assert compiled._updates[False].compiled and not plain._updates[False].compiled


def test_the_recorded_functions_read_nothing_back_to_the_host(trot_env, tmp_path):
    from torchrl.objectives import ClipPPOLoss

    from wlocomotion.training.ppo_update import PPOUpdate

    trainer = PPOTrainer(trot_env, PPOConfig(**SMALL), tmp_path / "p")
    collector = trainer.make_collector()
    batch = next(iter(collector))
    collector.shutdown()
    with torch.no_grad():
        trainer.gae(batch)
    flat = batch.select(*trainer._loss_keys()).reshape(-1)
    update = PPOUpdate(
        trainer.loss,
        trainer.actor,
        trainer.optim,
        trainer._lr,
        epochs=2,
        num_minibatches=2,
        desired_kl=0.01,
        max_grad_norm=1.0,
        capture=False,
    )
    perms = update.permutations(flat.shape[0], flat.device)
    with no_host_reads():
        metrics = update(flat, perms)
    assert torch.isfinite(torch.stack(list(metrics.values()))).all()
    # the check catches what it is for: TorchRL's own loss reads its entropy's finiteness on the host
    plain = ClipPPOLoss(trainer.actor, trainer.critic, entropy_coeff=0.01)
    with no_host_reads(), pytest.raises(RuntimeError, match="host read"):
        plain(flat[:8])
    # TD3: one chunk of updates, sampling on the device
    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    td3 = TD3Trainer(
        env,
        TD3Config(
            steps_per_env=8,
            batch_size=8,
            actor_hidden=(16,),
            critic_hidden=(16,),
            preactivation_penalty=0.01,
            prior_anchor=2.5,
            updates_per_graph=4,
        ),
        tmp_path / "t",
    )
    collector = td3.make_collector()
    td3.store(next(iter(collector)))
    collector.shutdown()
    td3._update_fast(0)  # builds the chunk function
    td3._size.fill_(len(td3.buffer))
    with no_host_reads():
        out = td3._chunk._run(td3._size)
    assert float(out["loss_qvalue"]) > 0


def test_uniform_indices_draw_the_replay_samplers_distribution():
    """The index sampler against TorchRL's ``RandomSampler`` rule (``torch.randint(0, len)``), seeded:
    both uniform over the filled part, never past it; counts within chi-square bounds."""
    size, draws, bins = 1000, 200_000, 20
    g = torch.Generator().manual_seed(0)
    new = uniform_indices(torch.tensor(size), draws, generator=g)
    old = torch.randint(0, size, (draws,), generator=g)
    assert new.dtype == torch.long and int(new.min()) == 0 and int(new.max()) == size - 1
    expected = draws / bins
    for idx in (new, old):
        counts = torch.bincount(idx // (size // bins), minlength=bins).double()
        chi2 = float(((counts - expected) ** 2 / expected).sum())
        assert chi2 < 43.8, chi2  # 99.9 % quantile of chi-square with 19 degrees of freedom
    # the two samplers agree in mean and spread (uniform on 0..999: mean 499.5, std 288.7)
    for idx in (new, old):
        assert float(idx.double().mean()) == pytest.approx(499.5, abs=2.0)
        assert float(idx.double().std()) == pytest.approx(math.sqrt((size**2 - 1) / 12), rel=0.01)
    # a buffer of one transition: always index 0
    assert torch.equal(uniform_indices(torch.tensor(1), 64), torch.zeros(64, dtype=torch.long))


def _trained(p: torch.Tensor) -> bool:
    return p.requires_grad


@pytest.mark.parametrize("critic_warmup", [0, 3])
def test_fast_td3_chunk_equals_eager_updates_on_the_same_samples(tmp_path, monkeypatch, critic_warmup):
    """With ``critic_warmup`` the first updates step the critics and the targets only (the actor stays
    where it started), in both paths; the next ones realign to the policy delay and step the actor."""
    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    cfg = dict(TD3_TINY, critic_warmup=critic_warmup, updates_per_step=0.5, updates_per_graph=2)
    eager = TD3Trainer(env, TD3Config(fast_update=False, **cfg), tmp_path / "e")
    fast = TD3Trainer(env, TD3Config(fast_update=True, **cfg), tmp_path / "f")
    collector = eager.make_collector()
    batch = next(iter(collector))
    collector.shutdown()
    eager.store(batch)
    fast.store(batch)
    g = torch.Generator(device=DEVICE).manual_seed(3)
    indices = [torch.randint(0, 16, (8,), generator=g, device=DEVICE) for _ in range(8)]
    draws = iter(indices)
    monkeypatch.setattr(eager.buffer, "sample", lambda: eager.buffer.storage[indices[eager.updates]])
    monkeypatch.setattr("wlocomotion.training.td3_update.uniform_indices", lambda size, n: next(draws))
    actor0 = {k: v.clone() for k, v in fast.actor.state_dict().items()}
    critic0 = [p.detach().clone() for p in filter(_trained, fast._critic_params)]
    # in chunks of 2, without a burn-in: 5 updates (chunk, chunk, remainder), then 3 (realignment at an
    # odd start, chunk); with a burn-in of 3: the burn-in (chunk, remainder), then 5 from an odd start
    for n in (5, 3) if critic_warmup == 0 else (3, 5):
        torch.manual_seed(n)
        m_eager = eager._update_eager(n)
        torch.manual_seed(n)
        m_fast = fast._update_fast(n)
        assert m_fast["loss_qvalue"] == pytest.approx(m_eager["loss_qvalue"], rel=1e-5)
        assert m_fast["loss_actor"] == pytest.approx(m_eager["loss_actor"], rel=1e-5)
        if critic_warmup and eager.updates == critic_warmup:  # after the burn-in: the actor has not moved
            assert m_fast["loss_actor"] == m_eager["loss_actor"] == 0.0
            for trainer in (eager, fast):
                assert all(torch.equal(v, actor0[k]) for k, v in trainer.actor.state_dict().items())
            moved = [
                float((p.detach() - p0).abs().max()) for p, p0 in zip(filter(_trained, fast._critic_params), critic0)
            ]
            assert min(moved) > 1e-6, moved  # 3 Adam steps of lr 1e-4 move every critic tensor ~3e-4
    assert any(not torch.equal(v, actor0[k]) for k, v in fast.actor.state_dict().items())
    assert eager.updates == fast.updates == 8
    for (k, v), w in zip(eager.loss.state_dict().items(), fast.loss.state_dict().values()):
        assert float((v.float() - w.float()).abs().max()) < ATOL, k  # networks, targets (4 soft updates)
    with pytest.raises(ValueError, match="updates_per_graph=3"):
        TD3Trainer(env, TD3Config(updates_per_graph=3), tmp_path / "x")


def test_the_compiled_td3_objectives_give_the_same_updates(tmp_path, monkeypatch):
    """``compile_update``: the critic and actor objectives through ``torch.compile`` (their backward too),
    the same networks, targets and summed losses as the uncompiled chunk after 8 updates on the same
    mini-batches and the same target-smoothing noise (inductor's own random numbers turned off)."""
    monkeypatch.setattr(torch._inductor.config, "fallback_random", True)
    env = SpotDogSlopeEnv(2, device=DEVICE, slope_deg=5.0)
    cfg = dict(TD3_TINY, updates_per_graph=4)
    plain, compiled = (TD3Trainer(env, TD3Config(compile_update=c, **cfg), tmp_path / str(c)) for c in (False, True))
    collector = plain.make_collector()
    batch = next(iter(collector))
    collector.shutdown()
    g = torch.Generator(device=DEVICE).manual_seed(5)
    indices = [torch.randint(0, 16, (8,), generator=g, device=DEVICE) for _ in range(8)]
    draws = iter(indices + indices)
    monkeypatch.setattr("wlocomotion.training.td3_update.uniform_indices", lambda size, n: next(draws))
    sums = []
    for trainer in (plain, compiled):
        trainer.store(batch)
        torch.manual_seed(1)
        sums.append(trainer._update_fast(8))
    assert compiled._chunk.compiled and not plain._chunk.compiled
    for k in ("loss_qvalue", "loss_actor"):
        assert sums[1][k] == pytest.approx(sums[0][k], rel=1e-5), k
    assert sums[0]["loss_actor"] != 0.0  # the actor stepped (4 of the 8 updates)
    for (k, v), w in zip(plain.loss.state_dict().items(), compiled.loss.state_dict().values()):
        assert float((v.float() - w.float()).abs().max()) < ATOL, k


def test_trainer_configs_are_checked_before_anything_is_built(trot_env, tmp_path):
    for bad, match in (
        (dict(save_interval=0), "save_interval = 0"),
        (dict(epochs=-1), "epochs = -1"),
        (dict(learning_rate=float("nan")), "learning_rate = nan"),
        (dict(actor_hidden=(64, 0)), "actor_hidden"),
    ):
        with pytest.raises(ValueError, match=match):
            PPOTrainer(trot_env, PPOConfig(**{**SMALL, **bad}), tmp_path / "bad")
    with pytest.raises(ValueError, match="batch_size = 0"):
        TD3Trainer(trot_env, TD3Config(batch_size=0), tmp_path / "bad")
    assert not (tmp_path / "bad").exists()
    with pytest.raises(ValueError, match="reads the observation key 'observation'; the env has \\['policy'"):
        TD3Trainer(trot_env, TD3Config(), tmp_path / "trot")  # TD3 is SpotDog's: one flat observation
    assert not (tmp_path / "trot").exists()
