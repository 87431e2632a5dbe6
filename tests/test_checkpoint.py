"""Checkpoints are written all or nothing, and a resumed run's metric CSVs stay contiguous."""

import errno
from pathlib import Path

import pytest
import torch

from wlocomotion.training.checkpoint import Checkpointing, atomic_save, resume
from wlocomotion.training.logging import truncate_metrics


class _Holder(Checkpointing):
    def __init__(self, run_dir: Path):
        self.run_dir, self.is_main, self.iteration = Path(run_dir), True, 0
        self.weights = torch.zeros(64)

    def state_dict(self) -> dict:
        return {"weights": self.weights.clone(), "iteration": self.iteration}


def _fail_half_way(obj, f, *args, **kwargs):
    """torch.save on a disk that fills up: some bytes reach the file, then ENOSPC."""
    f.write(b"PK\x03\x04" + b"\0" * 4096)
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_save_that_fails_half_way_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    holder = _Holder(tmp_path)
    holder.weights, holder.iteration = torch.arange(64.0), 7
    path = holder.save()
    good = path.read_bytes()
    holder.weights, holder.iteration = torch.full((64,), -1.0), 8
    monkeypatch.setattr(torch, "save", _fail_half_way)
    with pytest.raises(OSError) as failed:
        holder.save()
    assert failed.value.errno == errno.ENOSPC
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]  # no temporary file left
    assert path.read_bytes() == good
    ckpt = torch.load(path, weights_only=True)
    assert ckpt["iteration"] == 7 and torch.equal(ckpt["weights"], torch.arange(64.0))


def test_an_interrupted_save_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    atomic_save({"iteration": 3}, tmp_path / "checkpoint.pt")

    def interrupted(obj, f, *args, **kwargs):
        f.write(b"partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_save({"iteration": 4}, tmp_path / "checkpoint.pt")
    monkeypatch.undo()
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True) == {"iteration": 3}


def test_a_successful_save_replaces_the_checkpoint(tmp_path):
    holder = _Holder(tmp_path)
    holder.save()
    holder.iteration = 5
    holder.save()
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["iteration"] == 5
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]


def test_truncate_metrics_keeps_the_rows_up_to_the_step(tmp_path):
    scalars = tmp_path / "ppo" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "reward.csv").write_text("".join(f"{i},{0.1 * i}\n" for i in range(1, 8)) + "8,0.")  # a cut-off row
    (scalars / "eval").mkdir()  # metric names with a slash are folders
    (scalars / "eval" / "falls.csv").write_text("5,0.0\n")
    (scalars / "kl.csv").write_text("1,0.01\n2,0.02\n")
    assert truncate_metrics(tmp_path / "ppo", 4) == 4
    assert (scalars / "reward.csv").read_text() == "".join(f"{i},{0.1 * i}\n" for i in range(1, 5))
    assert (scalars / "kl.csv").read_text() == "1,0.01\n2,0.02\n"
    assert sorted(p.name for p in scalars.iterdir()) == ["eval", "kl.csv", "reward.csv"]


def _steps(csv: Path) -> list[int]:
    return [int(float(line.split(",")[0])) for line in csv.read_text().splitlines()]


def test_resume_after_a_kill_between_saves_gives_contiguous_metric_logs(tmp_path):
    from wlocomotion.envs import TrotEnv
    from wlocomotion.training import PPOConfig, PPOTrainer

    env = TrotEnv(4, seed=0)
    cfg = dict(steps_per_env=4, epochs=1, num_minibatches=1, actor_hidden=(16,), critic_hidden=(16,), save_interval=2)
    first = PPOTrainer(env, PPOConfig(iterations=5, **cfg), tmp_path)

    # a kill after iteration 5, before the save at the end: the last checkpoint is iteration 4's
    def save_every_other(path=None, trainer=first):
        return Checkpointing.save(trainer, path) if trainer.iteration % 2 == 0 else None

    first.save = save_every_other
    first.train()
    csvs = sorted((tmp_path / "ppo" / "scalars").rglob("*.csv"))
    assert len(csvs) >= 5 and all(_steps(c) == [1, 2, 3, 4, 5] for c in csvs)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["iteration"] == 4
    del first

    second = PPOTrainer(env, PPOConfig(iterations=7, **cfg), tmp_path)
    resume(second, tmp_path)
    assert second.iteration == 4
    history = second.train()
    assert [h["iteration"] for h in history] == list(range(1, 8))
    for c in sorted((tmp_path / "ppo" / "scalars").rglob("*.csv")):
        assert _steps(c) == list(range(1, 8)), c.name
    rewards = [
        float(line.split(",")[1]) for line in (tmp_path / "ppo" / "scalars" / "reward.csv").read_text().splitlines()
    ]
    assert rewards == pytest.approx([h["reward"] for h in history])  # the log is the checkpoint's history


def test_resume_truncates_by_env_steps_for_a_trainer_without_iterations(tmp_path):
    from torchrl.record.loggers import CSVLogger

    class EnvStepTrainer(Checkpointing):  # like TD3Trainer: logs at step = env steps, no iteration counter
        def __init__(self):
            self.run_dir, self.is_main, self.env_steps = tmp_path, True, 0
            self.logger = CSVLogger(exp_name="td3", log_dir=str(tmp_path))

        def state_dict(self):
            return {"env_steps": self.env_steps}

        def load(self, path):
            self.env_steps = torch.load(path, weights_only=True)["env_steps"]

    killed = EnvStepTrainer()
    for batch in range(1, 4):
        killed.env_steps = 16 * batch
        killed.logger.log_scalar("reward", 0.5, step=killed.env_steps)
        if batch == 2:
            killed.save()
    resumed = EnvStepTrainer()
    resume(resumed, tmp_path)
    assert resumed.env_steps == 32 and _steps(tmp_path / "td3" / "scalars" / "reward.csv") == [16, 32]
