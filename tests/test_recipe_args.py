"""The recipes refuse bad flags before any work (a usage error: exit code 2, the flag and value named, nothing
written), refuse to overwrite an existing run unless told to, and write evaluations outside the bundle; their
config trees (tyro): presets, overrides, named tasks, --help."""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TEACHER = ROOT / "docs/results/models/trot_teacher"
STUDENT = ROOT / "docs/results/models/trot_student"
sys.path.insert(0, str(ROOT / "recipes"))

BAD_FLAGS = [  # (recipe, argv, what the message says)
    *[(r, ["--num-envs", "0"], "--num-envs 0: must be > 0") for r in ("ppo_teacher", "td3_slope", "distill_student")],
    *[(r, ["--device", "cuda:99"], "--device cuda:99: ") for r in ("ppo_teacher", "td3_slope", "distill_student")],
    ("ppo_teacher", ["--algo.iterations", "0"], "--algo.iterations 0: must be > 0"),
    ("ppo_teacher", ["--algo.save-interval", "0"], "--algo.save-interval 0: must be > 0"),
    ("ppo_teacher", ["--algo.steps-per-env", "0"], "--algo.steps-per-env 0: must be > 0"),
    ("ppo_teacher", ["--env.friction-range", "1", "0"], "--env.friction-range 1 0: need 0 <= LO <= HI"),
    ("ppo_teacher", ["--env.friction-range", "-0.1", "1"], "--env.friction-range -0.1 1: need 0 <= LO <= HI"),
    ("ppo_teacher", ["--algo.learning-rate", "nan"], "--algo.learning-rate nan: must be finite"),
    ("ppo_teacher", ["--env.obs-noise", "-1"], "--env.obs-noise -1: must be >= 0"),
    ("ppo_teacher", ["--device", "gpu"], "--device gpu: expected cpu, cuda or cuda:N"),
    ("ppo_teacher", ["--task", "SpotDog-Slope-5"], "--task SpotDog-Slope-5 is trained by recipes/td3_slope.py"),
    ("ppo_teacher", ["--task", "Trot12-Nothing"], "--task Trot12-Nothing: no such task; known: Trot12-Gait-Flat"),
    ("td3_slope", ["--algo.total-steps", "0"], "--algo.total-steps 0: must be > 0"),
    ("td3_slope", ["--algo.save-interval", "0"], "--algo.save-interval 0: must be > 0"),
    ("td3_slope", ["--algo.steps-per-env", "0"], "--algo.steps-per-env 0: must be > 0"),
    ("td3_slope", ["--eval.seconds", "1"], "--eval.seconds 1: must exceed the 1 s settling time"),
    ("td3_slope", ["--eval-only"], "--eval-only needs --resume"),
    ("distill_student", ["--distill.steps-per-iteration", "0"], "--distill.steps-per-iteration 0: must be > 0"),
    ("distill_student", ["--env.friction-range", "1", "0"], "--env.friction-range 1 0: need 0 <= LO <= HI"),
    (
        "distill_student",
        ["--env.friction-range", "0", "1", "--env.friction-distribution", "log_uniform"],
        "--env.friction-range 0 1: a log_uniform friction distribution needs LO > 0",
    ),
    ("distill_student", ["--teacher", "no/such/bundle"], "--teacher no/such/bundle: no deploy.json"),
    ("distill_student", ["--ppo.learning-rate", "-1"], "--ppo.learning-rate -1: must be >= 0"),
    ("distill_student", ["--finetune.fixed-fraction", "1"], "--finetune.fixed-fraction 1: must be in [0, 1)"),
    ("distill_student", ["--finetune.snapshot-interval", "-1"], "--finetune.snapshot-interval -1: must be >= 0"),
    (
        "distill_student",
        ["--finetune.fixed-fraction", "0.25", "--adapter.no-adaptive"],
        "--finetune.fixed-fraction 0.25: needs an adaptive student",
    ),
    ("eval_tracking", ["--deploy", str(TEACHER), "--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("eval_tracking", ["--deploy", str(TEACHER), "--device", "cuda:99"], "--device cuda:99: "),
    ("eval_tracking", ["--deploy", "no/such/bundle"], "--deploy no/such/bundle: no deploy.json"),
    ("play", ["--deploy", str(TEACHER), "--seconds", "0"], "--seconds 0: must be > 0"),
    ("eval_friction", ["--policy", str(TEACHER), "--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("eval_friction", ["--policy", str(TEACHER), "--frictions", "0.5", "-1"], "--frictions 0.5 -1: must be >= 0"),
    ("eval_friction", ["--policy", str(TEACHER), "--seconds", "1.5"], "--seconds 1.5: must exceed the 2 s start-up"),
    ("eval_gait", ["--runs", str(TEACHER), "--device", "cuda:99"], "--device cuda:99: "),
    ("sim2sim", ["--deploy", str(TEACHER), "--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("sim2sim", ["--deploy", str(TEACHER), "--seconds", "1"], "--seconds 1: must exceed --settle 1"),
    ("rollout", ["--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("refit_estimator", ["--student", str(STUDENT), "--epochs", "0"], "--epochs 0: must be > 0"),
    ("refit_estimator", ["--student", str(TEACHER)], f"--student {TEACHER}: no student.pt"),
    (
        "refit_estimator",
        ["--student", str(STUDENT), "--friction-range", "0", "1"],
        "--friction-range 0 1: need 0 < low",
    ),
]
RECIPES = ("ppo_teacher", "td3_slope", "distill_student", "eval_tracking", "play", "eval_friction", "eval_gait")
RECIPES += ("sim2sim", "rollout", "refit_estimator")
NEEDS = {  # what each recipe needs besides its output folder
    "eval_tracking": ["--deploy", str(TEACHER)],
    "play": ["--deploy", str(TEACHER)],
    "sim2sim": ["--deploy", str(TEACHER)],
    "eval_friction": ["--policy", str(TEACHER)],
    "eval_gait": ["--runs", str(TEACHER)],
    "refit_estimator": ["--student", str(STUDENT)],
}
TRAINING = ("ppo_teacher", "td3_slope", "distill_student")
OUTPUT_FLAG = {
    "ppo_teacher": "--run-dir",
    "td3_slope": "--run-dir",
    "distill_student": "--run-dir",
    "rollout": "--run-dir",
    "eval_tracking": "--out",
    "play": "--out",
    "eval_friction": "--out",
    "eval_gait": "--out",
    "sim2sim": "--out",
    "refit_estimator": "--out",
}


def _refused(recipe: str, argv: list[str], capsys, *, usage: bool = True) -> str:
    """Run ``recipe.main(argv)``, check the usage error (code 2, usage line, no traceback); return stderr.
    ``usage=False``: an error of the parser itself (tyro's box, no usage line)."""
    module = __import__(recipe)
    with pytest.raises(SystemExit) as exit_:
        module.main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert err.startswith("usage: ") == usage and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("recipe, argv, message", BAD_FLAGS, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_flag_is_refused_before_anything_is_written(recipe, argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the default output folders are relative: they would appear here
    out = tmp_path / "out"
    err = _refused(recipe, argv + [OUTPUT_FLAG[recipe], str(out)], capsys)
    assert message in err, err
    assert list(tmp_path.iterdir()) == []  # no run folder, no default folder


@pytest.mark.parametrize("recipe", [r for r in RECIPES if r != "sim2sim"])  # sim2sim: CPU only, no --device
def test_cuda_on_a_machine_without_it_fails_the_same_way_in_every_recipe(recipe, capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    argv = NEEDS.get(recipe, []) + ["--device", "cuda", OUTPUT_FLAG[recipe], str(tmp_path / "run")]
    err = _refused(recipe, argv, capsys)
    assert err.splitlines()[-1] == (
        f"{recipe}.py: error: --device cuda: CUDA is not available on this machine (no NVIDIA GPU or driver found); "
        "use --device cpu"
    )
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "recipe, argv, message",
    [
        ("td3_slope", ["--slope", "5"], "Unrecognized options: --slope, 5|Perhaps you meant: --env.slope-deg"),
        ("ppo_teacher", ["--iterations", "3"], "Unrecognized options: --iterations, 3"),
        ("eval_tracking", ["--deploy", str(TEACHER), "--sec", "2"], "Unrecognized options: --sec, 2"),
        ("ppo_teacher", ["--env.sim-dt", "nan"], "GaitTrotEnvConfig.sim_dt = nan: must be a finite number > 0"),
        ("td3_slope", ["--num-envs", "two"], "invalid literal for int() with base 10: 'two'"),
    ],
)
def test_the_parser_refuses_unknown_and_abbreviated_flags_and_bad_types(
    recipe, argv, message, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    err = _refused(recipe, argv, capsys, usage=False)
    assert all(part in " ".join(err.split()) for part in message.split("|")), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("recipe", [*TRAINING, "rollout", "eval_tracking"])
def test_an_output_folder_that_is_a_file_or_below_one_is_refused(recipe, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    extra = ["--deploy", str(TEACHER)] if recipe == "eval_tracking" else []
    flag = OUTPUT_FLAG[recipe]
    err = _refused(recipe, extra + [flag, str(afile)], capsys)
    assert f"{flag} {afile}: is a file, not a folder" in err
    err = _refused(recipe, extra + [flag, str(afile / "run")], capsys)
    assert f"{flag} {afile / 'run'}: {afile} is a file, not a folder" in err
    assert [p.name for p in tmp_path.iterdir()] == ["afile"] and afile.read_text() == "not a folder"


def _unwritable() -> Path | None:
    """A folder this process cannot create files in (also as root: /sys), or None."""
    for candidate in (Path("/sys"), Path("/proc")):
        try:
            with tempfile.TemporaryFile(dir=candidate):
                pass
        except OSError:
            return candidate
    return None


@pytest.mark.parametrize("recipe", TRAINING)
def test_an_unwritable_run_dir_is_refused(recipe, capsys):
    place = _unwritable()
    if place is None:
        pytest.skip("no unwritable folder here")
    err = _refused(recipe, ["--run-dir", str(place / "wl_run")], capsys)
    assert f"--run-dir {place / 'wl_run'}: cannot write there" in err


@pytest.mark.parametrize("recipe", [*TRAINING, "eval_tracking", "play"])
def test_the_check_runs_before_torch_and_the_simulator_are_imported(recipe, tmp_path):
    """What keeps a refusal fast (well under 2 s): the recipe has not imported torch, warp or newton yet."""
    extra = NEEDS.get(recipe, [])
    code = (
        "import runpy, sys\n"
        f"sys.argv = [{recipe!r}, *{extra!r}, '--num-envs' if {recipe!r} != 'play' else '--seconds', '0', "
        f"{OUTPUT_FLAG[recipe]!r}, {str(tmp_path / 'out')!r}]\n"
        "try:\n"
        f"    runpy.run_path({str(ROOT / 'recipes' / (recipe + '.py'))!r}, run_name='__main__')\n"
        "except SystemExit as e:\n"
        "    print('exit', e.code, [m for m in ('torch', 'torchrl', 'warp', 'newton', 'mujoco') if m in sys.modules])\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert result.stdout.strip() == "exit 2 []", result.stdout + result.stderr
    assert [p.name for p in tmp_path.iterdir()] == []


def test_the_command_line_exit_code_is_2_without_a_traceback(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / "ppo_teacher.py"),
            "--num-envs",
            "0",
            "--run-dir",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stderr.splitlines()[-1] == "ppo_teacher.py: error: --num-envs 0: must be > 0"
    assert not (tmp_path / "run").exists()


def test_list_tasks_prints_the_recipes_tasks_without_importing_torch(tmp_path):
    code = (
        "import runpy, sys\n"
        "sys.argv = ['td3_slope', '--list-tasks']\n"
        "try:\n"
        f"    runpy.run_path({str(ROOT / 'recipes' / 'td3_slope.py')!r}, run_name='__main__')\n"
        "except SystemExit as e:\n"
        "    print('exit', e.code, [m for m in ('torch', 'warp', 'newton') if m in sys.modules])\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    lines = result.stdout.strip().splitlines()
    assert lines[-1] == "exit 0 []", result.stdout + result.stderr
    assert [line.split()[0] for line in lines[:-1]] == [
        "SpotDog-Slope-9",
        "SpotDog-Slope-5",
        "SpotDog-Flat",
        "SpotDog-Slopes-0-5-9",
        "SpotDog-Slope-9-Table2",
    ]


# ---------------------------------------------------------------------------------------------- existing runs
def _old_run(run_dir: Path) -> dict[Path, str]:
    files = {
        run_dir / "checkpoint.pt": "old checkpoint",
        run_dir / "ppo" / "scalars" / "reward.csv": "1,0.5\n2,0.6\n",
        run_dir / "config.json": "{}",
    }
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return files


@pytest.mark.parametrize("recipe", TRAINING)
def test_a_run_dir_holding_a_run_is_refused_without_resume_or_overwrite(recipe, tmp_path, capsys):
    files = _old_run(tmp_path)
    err = _refused(recipe, ["--run-dir", str(tmp_path)], capsys)
    assert f"--run-dir {tmp_path} already holds a run (checkpoint.pt, ppo/scalars/reward.csv)" in err
    assert "--overwrite" in err
    assert all(path.read_text() == text for path, text in files.items())  # untouched


def test_resume_and_overwrite_exclude_each_other_and_resume_needs_a_checkpoint(tmp_path, capsys):
    _old_run(tmp_path / "old")
    err = _refused("ppo_teacher", ["--run-dir", str(tmp_path / "old"), "--resume", "--overwrite"], capsys)
    assert "give one of them" in err
    err = _refused("td3_slope", ["--run-dir", str(tmp_path / "new"), "--resume"], capsys)
    assert f"--resume: no checkpoint at {tmp_path / 'new' / 'checkpoint.pt'}" in err
    assert (tmp_path / "old" / "checkpoint.pt").read_text() == "old checkpoint"


def test_overwrite_refuses_to_delete_the_checkpoint_it_starts_from(tmp_path, capsys):
    _old_run(tmp_path)
    err = _refused("ppo_teacher", ["--run-dir", str(tmp_path), "--overwrite", "--init-from", str(tmp_path)], capsys)
    assert "--overwrite would delete" in err and (tmp_path / "checkpoint.pt").is_file()


def test_overwrite_clears_the_old_run_but_not_other_files(tmp_path):
    from wlocomotion.training.run_dir import prepare_run_dir

    _old_run(tmp_path)
    for name in (
        "finetune/checkpoint.pt",
        "finetune/ppo/scalars/reward.csv",
        "td3/events.out.tfevents.1.host.2.0",
        "wandb/offline-run-20260101_000000-abc/run-abc.wandb",
        "replay/storage.memmap",
        "summary.json",
        "student.pt",
        "policy.pt",
        "notes.txt",
    ):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("old")
    prepare_run_dir(tmp_path, overwrite=True)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == ["config.json", "notes.txt", "policy.pt"]


def test_rerun_with_overwrite_starts_the_metric_logs_afresh(tmp_path):
    import ppo_teacher

    _old_run(tmp_path)
    ppo_teacher.main(
        [
            "--num-envs",
            "2",
            "--algo.iterations",
            "1",
            "--algo.steps-per-env",
            "4",
            "--run-dir",
            str(tmp_path),
            "--algo.actor-hidden",
            "16",
            "--algo.critic-hidden",
            "16",
            "--eval.seconds",
            "1.1",
            "--eval.num-envs",
            "1",
            "--overwrite",
        ]
    )
    assert [line.split(",")[0] for line in (tmp_path / "ppo/scalars/reward.csv").read_text().splitlines()] == ["1"]
    assert json.loads((tmp_path / "summary.json").read_text())["iterations"] == 1


# ---------------------------------------------------------------------------------------------- bundles stay clean
def test_eval_tracking_writes_under_runs_not_into_the_bundle(tmp_path, monkeypatch):
    import eval_tracking

    before = {p.name: p.read_bytes() for p in TEACHER.iterdir()}
    monkeypatch.chdir(tmp_path)
    eval_tracking.main(["--deploy", str(TEACHER), "--vx", "1.0", "--seconds", "1.2", "--num-envs", "2"])
    result = json.loads((tmp_path / "runs/eval_tracking/trot_teacher/eval_vx1_mu1.json").read_text())
    assert result["vx"] == 1.0 and result["num_envs"] == 2
    assert {p.name: p.read_bytes() for p in TEACHER.iterdir()} == before


# ---------------------------------------------------------------------------------------------- the config tree
def _tree(run_cls, argv, tmp_path):
    from wlocomotion.tasks.cli import parse_recipe

    return parse_recipe(run_cls, [*argv, "--run-dir", str(tmp_path / "run")], prog="test", description="test")


def test_help_lists_every_field_with_its_docstring_and_the_default_this_run_uses(tmp_path, capsys):
    import ppo_teacher

    for preset, iterations, envs in (("cpu", 450, 64), ("cuda", 1500, 4096)):
        with pytest.raises(SystemExit) as exit_:
            ppo_teacher.main(["--preset", preset, "--help", "--run-dir", str(tmp_path / "run")])
        out = " ".join(capsys.readouterr().out.split())  # the help wraps its lines
        assert exit_.value.code == 0
        assert f"--algo.iterations INT PPO iterations (collect one batch, then update). (default: {iterations})" in out
        assert f"--num-envs INT Parallel envs (simulated robots). (default: {envs})" in out
    for flag in ("--env.obs-noise", "--env.commands.ranges.vx", "--env.reward-weights.gait", "--eval.target-error"):
        assert flag in out
    assert "Scale of the uniform observation noise" in out and "(default: Trot12-Gait-Flat)" in out
    assert not (tmp_path / "run").exists()


def test_presets_and_overrides_reach_the_env(tmp_path):
    from wlocomotion.tasks.configs import build_env
    from wlocomotion.tasks.options import TeacherRun

    cpu, cuda = (_tree(TeacherRun, ["--preset", p], tmp_path) for p in ("cpu", "cuda"))
    assert (cpu.run.num_envs, cpu.algo.iterations, cpu.algo.actor_hidden) == (64, 450, (256, 128, 64))
    assert (cuda.run.num_envs, cuda.algo.iterations, cuda.algo.actor_hidden) == (4096, 1500, (512, 256, 128))
    assert cpu.env.commands.ranges["vx"] == (0.0, 1.5) and cuda.env.commands.ranges["vx"] == (-1.0, 2.0)
    assert (cpu.run.masked_reset, cuda.run.masked_reset) == (False, True)  # no host wait to save on the CPU
    assert _tree(TeacherRun, ["--preset", "cuda", "--no-masked-reset"], tmp_path).run.masked_reset is False
    tree = _tree(
        TeacherRun,
        ["--env.obs-noise", "0.5", "--env.commands.ranges.vx", "0.2", "0.4", "--algo.actor-hidden", "8"],
        tmp_path,
    )
    assert tree.algo.actor_hidden == (8,) and tree.algo.iterations == 450
    env = build_env(tree.env, 2, device="cpu", seed=0)
    assert env.cfg.obs_noise == 0.5 and tuple(env.command_sampler.low[:1].tolist()) == pytest.approx((0.2,))
    assert tuple(env.command_sampler.high[:1].tolist()) == pytest.approx((0.4,))
    friction = _tree(TeacherRun, ["--task", "Trot12-Gait-Friction"], tmp_path)
    assert friction.env.friction_range == (0.05, 1.0) and friction.run.task == "Trot12-Gait-Friction"


def test_tf32_is_the_default_on_cuda_and_set_before_training(tmp_path, monkeypatch):
    import torch

    from wlocomotion.tasks import cli
    from wlocomotion.tasks.options import SlopeRun, TeacherRun

    assert torch.backends.cuda.matmul.allow_tf32 is False
    # on the CPU the flag changes nothing
    assert _tree(TeacherRun, [], tmp_path).run.tf32 is True and torch.backends.cuda.matmul.allow_tf32 is False
    assert _tree(TeacherRun, ["--no-tf32"], tmp_path).run.tf32 is False
    assert _tree(SlopeRun, [], tmp_path).run.tf32 is True
    assert _tree(SlopeRun, ["--no-tf32"], tmp_path).run.tf32 is False
    monkeypatch.setattr(cli, "check_device", lambda device, flag="--device": None)  # a CUDA run without a GPU
    try:
        assert _tree(TeacherRun, ["--device", "cuda"], tmp_path).run.tf32 is True
        assert torch.backends.cuda.matmul.allow_tf32 is True
        torch.backends.cuda.matmul.allow_tf32 = False
        _tree(TeacherRun, ["--device", "cuda", "--no-tf32"], tmp_path)
        assert torch.backends.cuda.matmul.allow_tf32 is False
    finally:
        torch.backends.cuda.matmul.allow_tf32 = False


def test_named_tasks_from_python():
    from wlocomotion.tasks import get_task, list_tasks, make_env, task_config

    assert {t.recipe for t in list_tasks()} == {"ppo_teacher", "distill_student", "td3_slope"}
    mix = task_config("SpotDog-Slopes-0-5-9", preset="cuda")
    assert mix.env.slope_deg == (0.0, 5.0, 9.0) and mix.run.num_envs == 1024 and mix.algo.total_steps == 5_000_000
    assert mix.env.friction_range == (0.5, 1.25) and mix.algo.batch_size == 1024 and mix.run.masked_reset
    assert mix.algo.compile_update and not task_config("SpotDog-Slope-9", preset="cpu").algo.compile_update
    assert task_config("Trot12-Student-Friction", preset="cuda").run.masked_reset
    assert not task_config("Trot12-Student-Friction", preset="cpu").run.masked_reset
    table2 = task_config("SpotDog-Slope-9-Table2", preset="cuda")  # the thesis' Table 2 on either preset
    assert (table2.algo.gamma, table2.algo.batch_size, table2.algo.updates_per_step) == (0.9995, 256, 1.0)
    assert table2.env.friction_range is None and table2.env.obs_noise_deg == 0.0
    env = make_env("SpotDog-Slopes-0-5-9", num_envs=4)
    assert env.cfg.slope_deg == (0.0, 5.0, 9.0, 0.0)  # cycled over the worlds
    assert make_env("SpotDog-Flat", num_envs=1).cfg.terrain == "flat"
    assert get_task("Trot12-Student-Friction").config().env.history_length == 50
    with pytest.raises(ValueError, match="no such task"):
        get_task("SpotDog-Moon")


def test_a_saved_config_round_trips(tmp_path):
    from wlocomotion.tasks import task_config
    from wlocomotion.tasks.configs import overlay, save_config, saved_config

    tree = task_config("SpotDog-Slopes-0-5-9")
    tree.algo.actor_hidden = (32, 16)
    tree.run.init_from = tmp_path / "x"
    save_config(tree, tmp_path)
    back = overlay(task_config("SpotDog-Slope-9"), saved_config(tmp_path))
    assert back == tree and isinstance(back.run.init_from, Path) and back.env.slope_deg == (0.0, 5.0, 9.0)
