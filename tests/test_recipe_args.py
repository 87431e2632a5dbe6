"""The recipes refuse bad flags before any work (argparse's exit code 2, the flag and value named, nothing
written), refuse to overwrite an existing run unless told to, and write evaluations outside the bundle."""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TEACHER = ROOT / "docs/results/models/trot_teacher"
sys.path.insert(0, str(ROOT / "recipes"))

BAD_FLAGS = [  # (recipe, argv, what the message says)
    *[(r, ["--num-envs", "0"], "--num-envs 0: must be > 0") for r in ("ppo_teacher", "td3_slope", "distill_student")],
    *[(r, ["--device", "cuda:99"], "--device cuda:99: ") for r in ("ppo_teacher", "td3_slope", "distill_student")],
    ("ppo_teacher", ["--iterations", "0"], "--iterations 0: must be > 0"),
    ("ppo_teacher", ["--save-interval", "0"], "--save-interval 0: must be > 0"),
    ("ppo_teacher", ["--steps-per-env", "0"], "--steps-per-env 0: must be > 0"),
    ("ppo_teacher", ["--friction-range", "1", "0"], "--friction-range 1 0: need 0 <= LO <= HI"),
    ("ppo_teacher", ["--friction-range", "-0.1", "1"], "--friction-range -0.1 1: need 0 <= LO <= HI"),
    ("ppo_teacher", ["--learning-rate", "nan"], "--learning-rate nan: must be finite"),
    ("ppo_teacher", ["--device", "gpu"], "--device gpu: expected cpu, cuda or cuda:N"),
    ("td3_slope", ["--steps", "0"], "--steps 0: must be > 0"),
    ("td3_slope", ["--save-interval", "0"], "--save-interval 0: must be > 0"),
    ("td3_slope", ["--steps-per-env", "0"], "--steps-per-env 0: must be > 0"),
    ("distill_student", ["--steps-per-iteration", "0"], "--steps-per-iteration 0: must be > 0"),
    ("distill_student", ["--friction-range", "1", "0"], "--friction-range 1 0: need 0 <= LO <= HI"),
    ("distill_student", ["--teacher", "no/such/bundle"], "--teacher no/such/bundle: no deploy.json"),
    ("eval_tracking", ["--deploy", str(TEACHER), "--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("eval_tracking", ["--deploy", str(TEACHER), "--device", "cuda:99"], "--device cuda:99: "),
    ("eval_tracking", ["--deploy", "no/such/bundle"], "--deploy no/such/bundle: no deploy.json"),
    ("play", ["--deploy", str(TEACHER), "--seconds", "0"], "--seconds 0: must be > 0"),
    ("eval_friction", ["--policy", str(TEACHER), "--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("eval_friction", ["--policy", str(TEACHER), "--frictions", "0.5", "-1"], "--frictions 0.5 -1: must be >= 0"),
    ("eval_gait", ["--runs", str(TEACHER), "--device", "cuda:99"], "--device cuda:99: "),
    ("sim2sim", ["--deploy", str(TEACHER), "--num-envs", "0"], "--num-envs 0: must be > 0"),
    ("rollout", ["--num-envs", "0"], "--num-envs 0: must be > 0"),
]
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
}


def _refused(recipe: str, argv: list[str], capsys) -> str:
    """Run ``recipe.main(argv)``, check argparse's exit (code 2, usage, no traceback); return stderr."""
    module = __import__(recipe)
    with pytest.raises(SystemExit) as exit_:
        module.main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert err.startswith("usage: ") and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("recipe, argv, message", BAD_FLAGS, ids=lambda v: " ".join(v) if isinstance(v, list) else None)
def test_a_bad_flag_is_refused_before_anything_is_written(recipe, argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the default output folders are relative: they would appear here
    out = tmp_path / "out"
    err = _refused(recipe, argv + [OUTPUT_FLAG[recipe], str(out)], capsys)
    assert message in err, err
    assert list(tmp_path.iterdir()) == []  # no run folder, no default folder


def test_cuda_on_a_machine_without_it_says_so(capsys, tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    err = _refused("ppo_teacher", ["--device", "cuda:7", "--run-dir", str(tmp_path / "run")], capsys)
    assert "--device cuda:7: CUDA is not available on this machine" in err and "use --device cpu" in err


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
    extra = ["--deploy", str(TEACHER)] if recipe in ("eval_tracking", "play") else []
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
    import argparse

    from wlocomotion.training.config import prepare_run_dir

    _old_run(tmp_path)
    for name in (
        "finetune/checkpoint.pt",
        "finetune/ppo/scalars/reward.csv",
        "replay/storage.memmap",
        "summary.json",
        "student.pt",
        "policy.pt",
        "notes.txt",
    ):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("old")
    prepare_run_dir(argparse.ArgumentParser(), tmp_path, overwrite=True)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == ["config.json", "notes.txt", "policy.pt"]


def test_rerun_with_overwrite_starts_the_metric_logs_afresh(tmp_path):
    import ppo_teacher

    _old_run(tmp_path)
    ppo_teacher.main(
        [
            "--num-envs",
            "2",
            "--iterations",
            "1",
            "--steps-per-env",
            "4",
            "--run-dir",
            str(tmp_path),
            "--actor-hidden",
            "16",
            "--critic-hidden",
            "16",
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


# ---------------------------------------------------------------------------------------------- the parser
@pytest.mark.parametrize(
    "name",
    [
        "wlocomotion.training.ppo:PPOConfig",
        "wlocomotion.training.td3:TD3Config",
        "wlocomotion.training.distill:DistillConfig",
    ],
)
def test_config_fields_read_from_the_source_equal_the_imported_dataclass(name):
    import importlib

    from wlocomotion.training.config import config_fields

    module, _, cls = name.partition(":")
    imported = config_fields(getattr(importlib.import_module(module), cls))
    assert config_fields(name) == imported and len(imported) > 5
