"""Smoke tests of the recipes with tiny budgets (CleanRL style): they run end to end and write their files."""

import json
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "recipes"))


def test_rollout_recipe(tmp_path):
    import rollout

    out = rollout.main(["--num-envs", "2", "--seconds", "0.3", "--run-dir", str(tmp_path)])
    assert (out / "rollout.png").stat().st_size > 10_000
    lines = (out / "rollout.csv").read_text().splitlines()
    assert lines[0].startswith("time_s") and len(lines) == 31


def _renderer_available() -> bool:
    try:
        import os

        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
        mujoco.Renderer(m, 8, 8).close()
        return True
    except Exception:  # no EGL on this machine
        return False


def test_ppo_teacher_then_play(tmp_path):
    import ppo_teacher

    small = ["--eval.seconds", "1.5", "--eval.num-envs", "2"]
    run = ppo_teacher.main(
        [
            "--num-envs",
            "4",
            "--algo.iterations",
            "2",
            "--run-dir",
            str(tmp_path),
            "--algo.actor-hidden",
            "32",
            "32",
            "--algo.critic-hidden",
            "32",
            "32",
            "--env.obs-noise",
            "0.5",
            "--masked-reset",
            *small,
        ]
    )
    for name in ("policy.pt", "deploy.json", "checkpoint.pt", "learning_curves.png", "config.json", "config.yaml"):
        assert (run / name).is_file(), name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["eval"]["baseline_zero_action"]["mean_speed"] < 0.5  # standing still
    assert summary["contact"]["cone"] == "pyramidal"  # the contact model the worlds ran (the default preset)
    assert summary["masked_reset"] is True
    # --resume reloads the saved tree: the env count, the network sizes and the env override of the first run
    resumed = ppo_teacher.main(["--algo.iterations", "3", "--run-dir", str(tmp_path), "--resume"])
    assert (resumed / "ppo" / "scalars" / "reward.csv").read_text().count("\n") == 3
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert saved["run"]["num_envs"] == 4 and saved["env"]["obs_noise"] == 0.5 and saved["algo"]["iterations"] == 3
    assert saved["algo"]["actor_hidden"] == [32, 32] and saved["run"]["resume"] is True
    # warm start on another task: the network sizes come from the source run, the counters start at 0;
    # the metrics go to TensorBoard
    tuned = ppo_teacher.main(
        [
            "--num-envs",
            "4",
            "--algo.iterations",
            "2",
            "--run-dir",
            str(tmp_path / "tuned"),
            "--init-from",
            str(run),
            "--env.friction-range",
            "0.1",
            "0.5",
            "--logger",
            "tensorboard",
            *small,
        ]
    )
    config = json.loads((tuned / "config.json").read_text())
    assert config["actor_hidden"] == [32, 32] and config["critic_hidden"] == [32, 32]
    assert json.loads((tuned / "summary.json").read_text())["iterations"] == 2
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tuned / "ppo"))
    events.Reload()
    rewards = events.Scalars("reward")
    assert [e.step for e in rewards] == [1, 2] and "lin_vel_error" in events.Tags()["scalars"]
    history = json.loads((tuned / "summary.json").read_text())
    assert not (tuned / "ppo" / "scalars").exists() and history["friction_range"] == [0.1, 0.5]
    import eval_tracking

    result = eval_tracking.main(
        ["--deploy", str(run), "--vx", "1.0", "--seconds", "1.2", "--num-envs", "2", "--out", str(tmp_path / "eval")]
    )
    assert 0.0 <= result["speed_error"] < 5.0 and result["falls"] >= 0
    assert (tmp_path / "eval" / "eval_vx1_mu1.json").is_file()
    if not _renderer_available():
        pytest.skip("MuJoCo offscreen rendering (EGL) is not available here")
    import play

    out = play.main(
        [
            "--deploy",
            str(run),
            "--seconds",
            "0.2",
            "--frame-every",
            "5",
            "--viewer",
            "null",
            "--out",
            str(tmp_path / "p"),
        ]
    )
    import imageio.v3 as iio

    video = iio.imread(out / "play.mp4", plugin="FFMPEG")
    assert video.shape == (4, 368, 480, 3) and video.std() > 5  # 20 steps, every 5th: a picture, not a blank
    assert (out / "play.png").is_file()


def test_play_serves_the_viser_viewer(tmp_path):
    """``--viewer viser`` serves the viewer's page over HTTP while it plays; Ctrl-C ends it cleanly."""
    import signal
    import socket
    import subprocess
    import threading
    import time
    import urllib.request

    with socket.socket() as s:  # a free port on this machine
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    argv = ["--deploy", str(ROOT / "docs/results/models/trot_teacher"), "--viewer", "viser", "--viewer-port", str(port)]
    argv += ["--seconds", "0.3", "--no-video", "--out", str(tmp_path)]
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "recipes/play.py"), *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []

    def read():  # the output line by line as it comes, so the test can wait for a message
        for line in proc.stdout:
            lines.append(line)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        page, deadline = None, time.monotonic() + 240
        while page is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as response:
                    page = (response.status, response.read().decode())
            except OSError:
                time.sleep(1.0)
        assert page is not None, "".join(lines) if proc.poll() is not None else "no page"
        assert page[0] == 200 and page[1].lstrip().lower().startswith("<!doctype html>") and "viser" in page[1].lower()
        # the recorded part has ended once the recipe says the viewer keeps playing
        while (
            not any("keeps playing" in line for line in lines) and time.monotonic() < deadline and proc.poll() is None
        ):
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        finally:  # a recipe that ignores Ctrl-C fails the test, and is not left running for the tests after it
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        reader.join(timeout=10)
    output = "".join(lines)
    assert proc.returncode == 0 and "keeps playing" in output and "stopped" in output, output
    assert (tmp_path / "play.png").is_file()


def test_td3_slope_recipe(tmp_path):
    import json

    import td3_slope

    # the same small run, trained, then re-evaluated with --eval-only (a longer hill walk)
    common = (
        "--num-envs 2 --algo.total-steps 96 --algo.init-random-steps 32 --algo.batch-size 16 --algo.actor-hidden 16 "
        "--algo.critic-hidden 16 --eval.seconds 1.5 --task SpotDog-Slope-5 --algo.eval-interval 4 "
        "--eval.periodic-seconds 1.2"
    ).split()
    common += ["--run-dir", str(tmp_path)]
    run = td3_slope.main([*common, "--eval.hill-seconds", "0.5"])
    for name in (
        "policy.pt",
        "deploy.json",
        "checkpoint.pt",
        "rewards.png",
        "episodes.csv",
        "summary.json",
        "hill.png",
        "hill.csv",
        "config.json",
    ):
        assert (run / name).is_file(), name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["env_steps"] == 96 and summary["eval"]["falls"] >= 0 and summary["slope_deg"] == 5.0
    assert summary["hill"]["steps"] > 0
    # batches of 16 steps; learning (4 updates a batch) starts at 32 steps; only batch 4 (64 steps) was evaluated
    assert summary["exported"] == "best evaluated actor, at env step 64 / update 12"
    assert summary["eval_open_loop"]["falls"] >= 0 and "reward_per_step" in summary["eval"]
    # --eval-only re-evaluates the checkpoint without training: same step count, same best actor
    td3_slope.main([*common, "--eval.hill-seconds", "1.0", "--resume", "--eval-only"])
    again = json.loads((run / "summary.json").read_text())
    assert again["env_steps"] == 96 and again["updates"] == summary["updates"]
    assert again["exported"] == summary["exported"] and again["hill"]["steps"] > summary["hill"]["steps"]


def test_td3_slope_hill_trace_walks_through_the_training_generator(tmp_path):
    """The hill trace steps the training env's trajectory generator: the same held action takes longer steps
    through LONG_STEPS (l = 0.18 m at a_l = 1) than through the default generator (0.10 m)."""
    import csv

    import td3_slope
    import torch

    from wlocomotion.envs.spotdog import SpotDogSlopeEnvConfig
    from wlocomotion.gait.trajectory import LONG_STEPS, TrajectoryConfig

    held = torch.tensor([1.0] * 4 + [0.0] * 8)
    x = {}
    for name, trajectory in (("default", TrajectoryConfig()), ("long", TrajectoryConfig(**LONG_STEPS))):
        run = tmp_path / name
        run.mkdir()
        cfg = SpotDogSlopeEnvConfig(trajectory=trajectory, obs_noise_deg=2.0, friction_range=(0.2, 0.3))
        trace = td3_slope._hill_trace(
            lambda obs: held.expand(obs.shape[0], 12), cfg, run, device="cpu", slope_deg=9.0, max_seconds=1.5
        )
        rows = list(csv.DictReader(open(run / "hill.csv")))
        assert len(rows) == trace["steps"] == 75 and not trace["fell"] and not trace["completed"]
        assert float(rows[-1]["t_s"]) == pytest.approx(1.5) and float(rows[-1]["x_m"]) == pytest.approx(
            trace["final_x_m"], abs=1e-4
        )
        assert 0.2 < float(rows[-1]["height_m"]) < 0.35 and abs(float(rows[-1]["yaw_deg"])) < 30
        assert (run / "hill.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        x[name] = trace["final_x_m"]
    assert x["long"] > 1.3 * x["default"] > 0.1


def test_td3_slope_recipe_on_a_mixture_of_slopes(tmp_path, monkeypatch):
    import json

    import td3_slope
    import yaml

    monkeypatch.setenv("WANDB_MODE", "offline")  # W&B without a network
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = td3_slope.main(
        [
            "--num-envs",
            "2",
            "--algo.total-steps",
            "32",
            "--algo.init-random-steps",
            "32",
            "--algo.actor-hidden",
            "16",
            "--algo.critic-hidden",
            "16",
            "--run-dir",
            str(tmp_path),
            "--eval.seconds",
            "1.5",
            "--env.slope-deg",
            "0",
            "9",
            "--eval.no-hill",
            "--logger",
            "wandb",
            *("--preset", "cuda", "--algo.batch-size", "16", "--algo.buffer-size", "1000"),  # the GPU preset, small
            "--algo.no-compile-update",  # compiling costs more than these 16 steps (the objectives: test_fast_update)
        ]
    )
    (wandb_run,) = (tmp_path / "wandb").glob("offline-run-*")  # one W&B run, written offline
    assert [p.stat().st_size > 0 for p in wandb_run.glob("run-*.wandb")] == [True]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["slope_deg"] == [0.0, 9.0] and set(summary["eval_by_slope"]) == {"0", "9"}
    saved = yaml.safe_load((run / "config.yaml").read_text())  # the cuda preset's randomisation, kept
    assert summary["preset"] == "cuda" and summary["task"] == "SpotDog-Slopes-0-5-9"
    assert saved["env"]["motor_strength_range"] == [0.9, 1.1] and saved["env"]["obs_noise_deg"] == 1.0
    for s in ("0", "9"):
        assert summary["eval_by_slope"][s]["policy"]["falls"] >= 0
    # the open-loop gait climbs the 9° slope slower than it walks on the flat (spotdog.md's table)
    ol = {s: summary["eval_by_slope"][s]["open_loop"]["forward_speed"] for s in ("0", "9")}
    assert ol["9"] < ol["0"], ol
    # --init-from: a new flat-ground run starts from these networks, their sizes from the saved config
    # (no update yet in 16 steps)
    import torch

    flat = td3_slope.main(
        [
            "--num-envs",
            "2",
            "--algo.total-steps",
            "16",
            "--algo.init-random-steps",
            "32",
            "--run-dir",
            str(tmp_path / "flat"),
            "--eval.seconds",
            "1.5",
            "--task",
            "SpotDog-Flat",
            "--eval.no-hill",
            "--init-from",
            str(run),
        ]
    )
    assert json.loads((flat / "summary.json").read_text())["init_from"] == str(run / "checkpoint.pt")
    assert json.loads((flat / "config.json").read_text())["actor_hidden"] == [16]
    old, new = (torch.load(d / "checkpoint.pt", weights_only=False)["loss"] for d in (run, flat))
    assert old.keys() == new.keys() and all(torch.equal(old[k], new[k]) for k in old)
    with pytest.raises(SystemExit, match="do not fit"):  # a flag given beats the saved sizes
        td3_slope.main(
            [
                "--num-envs",
                "2",
                "--algo.total-steps",
                "16",
                "--algo.actor-hidden",
                "32",
                "--run-dir",
                str(tmp_path / "bad"),
                "--eval.no-hill",
                "--init-from",
                str(run),
            ]
        )


def test_distill_student_recipe(tmp_path):
    import json

    import distill_student

    run = distill_student.main(
        [
            "--num-envs",
            "2",
            "--distill.iterations",
            "2",
            "--distill.steps-per-iteration",
            "12",
            "--estimator-data.steps",
            "24",
            "--estimator.epochs",
            "1",
            "--estimator-data.heldout-friction",
            "0.3",
            "--env.history-length",
            "6",
            "--eval.seconds",
            "1.5",
            "--run-dir",
            str(tmp_path),
        ]
    )
    for name in ("policy.pt", "deploy.json", "estimator.pt", "estimator.json", "summary.json", "learning_curves.png"):
        assert (run / name).is_file(), name
    summary = json.loads((run / "summary.json").read_text())
    assert "0.3" in summary["estimator"]["heldout"] and summary["eval"]["falls"] >= 0
    assert summary["eval_teacher"]["speed_error"] < 0.5  # the baseline of the closing line: the teacher walks
    # warm start from that student, then PPO fine-tuning with the teacher's critic; the estimator is frozen
    # in DAgger (checked with --estimator below) and refitted to the changing gait in PPO
    tuned = distill_student.main(
        [
            "--num-envs",
            "2",
            "--distill.iterations",
            "1",
            "--distill.steps-per-iteration",
            "12",
            "--env.history-length",
            "6",
            "--eval.seconds",
            "1.5",
            "--init-student",
            str(run),
            "--ppo.iterations",
            "2",
            "--finetune.snapshot-interval",
            "1",
            "--masked-reset",
            "--run-dir",
            str(tmp_path / "tuned"),
        ]
    )
    tuned_summary = json.loads((tuned / "summary.json").read_text())
    assert tuned_summary["init_student"] == str(run) and tuned_summary["masked_reset"] is True
    assert tuned_summary["finetune"]["iterations"] == 2 and tuned_summary["finetune"]["env_steps"] == 2 * 2 * 24
    assert tuned_summary["finetune"]["critic_from"].endswith("trot_teacher/checkpoint.pt")
    assert (tuned / "finetune_curves.png").is_file() and (
        tuned / "finetune" / "ppo" / "scalars" / "reward.csv"
    ).is_file()
    import torch

    ft_ckpt = torch.load(tuned / "finetune" / "checkpoint.pt", weights_only=False)
    assert set(ft_ckpt["auxiliary"]) == {"estimator", "optim"}  # the refitted estimator is checkpointed
    assert tuned_summary["finetune"]["estimator_mu_rmse"] > 0
    assert tuned_summary["finetune"]["action_std"] == pytest.approx(0.5, abs=0.05)  # 2 iterations from init-std 0.5

    old, new = (torch.load(d / "student.pt", weights_only=True) for d in (run, tuned))
    assert any(not torch.equal(old[k], new[k]) for k in old if k.startswith("estimator."))
    assert all(
        torch.equal(ft_ckpt["auxiliary"]["estimator"][k[len("estimator.") :]], new[k])
        for k in new
        if k.startswith("estimator.")
    )  # student.pt holds the refitted estimator
    assert any(not torch.equal(old[k], new[k]) for k in old if k.startswith("mlp."))
    # a snapshot after each iteration: the last one is the final student, the first one the student before
    snaps = sorted((tuned / "snapshots").iterdir())
    assert [d.name for d in snaps] == ["000001", "000002"]
    for d in snaps:
        for name in ("student.pt", "deploy.json", "policy.pt", "checkpoint.pt", "summary.json"):
            assert (d / name).is_file(), (d, name)
    first, last = (torch.load(d / "student.pt", weights_only=True) for d in snaps)
    assert all(torch.equal(last[k], new[k]) for k in new)
    assert any(not torch.equal(first[k], new[k]) for k in new if k.startswith("mlp."))
    snap_summary = json.loads((snaps[0] / "summary.json").read_text())["finetune"]
    assert snap_summary["iteration"] == 1 and snap_summary["action_std"] > 0
    from wlocomotion.modules.student import load_student

    assert load_student(snaps[0], 3).mlp[0].weight.shape == load_student(tuned, 3).mlp[0].weight.shape
    # --estimator replaces the warm-started student's estimator; the friction rule goes into deploy.json
    est = {k: v + 0.01 for k, v in torch.load(run / "estimator.pt", weights_only=True).items()}
    torch.save(est, tmp_path / "other_estimator.pt")
    swapped = distill_student.main(
        [
            "--num-envs",
            "2",
            "--distill.iterations",
            "1",
            "--distill.steps-per-iteration",
            "12",
            "--env.history-length",
            "6",
            "--eval.seconds",
            "1.5",
            "--init-student",
            str(run),
            "--estimator",
            str(tmp_path / "other_estimator.pt"),
            "--adapter.rule",
            "friction",
            "--adapter.gain",
            "0.1",
            "--run-dir",
            str(tmp_path / "swapped"),
        ]
    )
    got = torch.load(swapped / "student.pt", weights_only=True)
    assert all(torch.equal(got[f"estimator.{k}"], v) for k, v in est.items())
    adapter = json.loads((swapped / "deploy.json").read_text())["estimator"]["adapter"]
    assert adapter["rule"] == "friction" and adapter["gain"] == 0.1 and adapter["mu_ref"] == 0.5
    import eval_friction

    rows = eval_friction.main(
        [
            "--student",
            str(swapped),
            "--adapter-rule",
            "slide",
            "--adapter-gain",
            "0.05",
            "--frictions",
            "0.05",
            "--speeds",
            "1.5",
            "--num-envs",
            "2",
            "--seconds",
            "2.5",
            "--out",
            str(tmp_path / "t4"),
        ]
    )
    assert [r["adaptive"] for r in rows] == ["adaptive", "fixed"]
    assert "--adapter-rule slide --adapter-gain 0.05" in (tmp_path / "t4" / "table4.md").read_text()
    assert "μ_est" in (tmp_path / "t4" / "table4.md").read_text()
    for r in rows:  # RMSE² = bias² + variance: never below the bias of the mean estimate
        assert 0 <= r["mu_est_std"] and r["mu_rmse"] >= abs(r["mu_est_mean"] - 0.05) - 1e-6, r
    with pytest.raises(SystemExit):  # a plain bundle has no adapter to override
        eval_friction.main(["--policy", str(ROOT / "docs/results/models/trot_teacher"), "--adapter-rule", "friction"])


def test_eval_friction_recipe_on_a_plain_bundle(tmp_path):
    import eval_friction

    rows = eval_friction.main(
        [
            "--policy",
            str(ROOT / "docs/results/models/trot_teacher"),
            "--frictions",
            "1.0",
            "0.05",
            "--speeds",
            "1.5",
            "--num-envs",
            "2",
            "--seconds",
            "2.5",
            "--slip-profile",
            "--out",
            str(tmp_path),
        ]
    )
    assert [r["mu"] for r in rows] == [1.0, 0.05] and all(r["adaptive"] == "fixed" for r in rows)
    assert rows[1]["slide_mean_cm"] > rows[0]["slide_mean_cm"]
    for r in rows:  # the headline is the net displacement; transients, creep and jitter add up to the path
        assert r["slide_mean_cm"] == r["slip_net_cm"] <= r["slip_path_cm"]
        parts = r["slip_edges_cm"] + r["slip_creep_cm"] + r["slip_jitter_cm"]
        assert parts == pytest.approx(r["slip_path_cm"], rel=1e-4)
    table = (tmp_path / "table4.md").read_text().splitlines()
    assert sum(line.startswith("| no |") for line in table) == 2 and (tmp_path / "table4.png").is_file()
    header = [c.strip() for c in table[2].split("|")]
    cells = [c.strip() for c in next(line for line in table if line.startswith("| no | 1 |")).split("|")]
    stance = float(cells[header.index("stance [s]")])  # a trot's stance is 0.15-0.25 s, not a 20-ms tap
    assert stance == pytest.approx(rows[0]["slip_stance_s"], abs=6e-4) and 0.1 < stance < 0.3, stance
    breakdown = (tmp_path / "slip_breakdown.md").read_text().splitlines()
    assert sum(line.startswith("| no |") for line in breakdown) == 2 and (tmp_path / "slip_profile.png").is_file()
    lowered = eval_friction.main(
        [
            "--policy",
            str(ROOT / "docs/results/models/trot_teacher"),
            "--frictions",
            "1.0",
            "--speeds",
            "1.5",
            "--num-envs",
            "2",
            "--seconds",
            "2.5",
            "--h-com",
            "-0.05",
            "--out",
            str(tmp_path / "low"),
        ]
    )
    assert "--h-com -0.05" in (tmp_path / "low" / "table4.md").read_text()
    assert lowered[0]["height_change"] != rows[0]["height_change"]  # the command reached the env
    reseeded = eval_friction.main(
        ["--policy", str(ROOT / "docs/results/models/trot_teacher"), "--frictions", "1.0", "--speeds", "1.5"]
        + ["--num-envs", "2", "--seconds", "2.5", "--seed", "1", "--out", str(tmp_path / "seed1")]
    )
    assert "--seed 1" in (tmp_path / "seed1" / "table4.md").read_text()
    assert reseeded[0]["slide_mean_cm"] != rows[0]["slide_mean_cm"]  # other observation noise, another rollout


def test_eval_gait_recipe_on_the_committed_teacher(tmp_path):
    import eval_gait

    rows = eval_gait.main(
        [
            "--runs",
            str(ROOT / "docs/results/models/trot_teacher"),
            "--vx",
            "1.5",
            "--seconds",
            "2",
            "--num-envs",
            "2",
            "--out",
            str(tmp_path),
        ]
    )
    assert rows[0]["gait"] == "trot" and 0.85 < rows[0]["similarity"] <= 1.0
    assert "gait similarity" in (tmp_path / "gait_similarity.md").read_text()


def test_refit_estimator_recipe_refits_only_the_estimator(tmp_path):
    """The student drives the robots; a copy of its estimator is fitted on that data, the policy is kept."""
    import refit_estimator
    import torch

    bundle = ROOT / "docs/results/models/trot_student"
    out = refit_estimator.main(
        ["--student", str(bundle), "--num-envs", "8", "--seconds", "3", "--heldout-envs", "4"]
        + ["--heldout-seconds", "2", "--epochs", "4", "--out", str(tmp_path / "refit")]
    )
    old = torch.load(bundle / "student.pt", weights_only=True)
    new = torch.load(out / "student.pt", weights_only=True)
    assert new.keys() == old.keys()
    est = [k for k in old if k.startswith("estimator.")]
    assert est and all(torch.equal(new[k], old[k]) for k in old if k not in est)  # the policy and its normaliser
    assert any(not torch.equal(new[k], old[k]) for k in est)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["train_samples"] == 8 * 300 // 5 - 8  # every 5th step; the last window has no label
    curve = summary["curve"]
    assert len(curve) == 4 and curve[-1]["loss"] < curve[0]["loss"], curve
    for when in ("before", "after"):
        assert set(summary["heldout"][when]) == {"0.05", "0.2", "1"}
        assert all(0 < r["mu_rmse"] < 1.5 and r["samples"] > 0 for r in summary["heldout"][when].values())
    assert summary["train_mu_rmse_constant_guess"] == pytest.approx(0.95 / 12**0.5)
    from wlocomotion.modules.student import load_student

    assert load_student(out, 2).adaptive
