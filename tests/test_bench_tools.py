"""The learning-speed benchmark and its plot run end to end on the CPU (tiny sizes)."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))


def test_bench_train_times_both_paths_of_both_loops(tmp_path):
    import bench_train

    out = tmp_path / "bench.md"
    bench_train.main(
        [
            "--device",
            "cpu",
            "--num-envs",
            "8",
            "--steps-per-env",
            "4",
            "--td3-envs",
            "2",
            "--td3-steps-per-env",
            "8",
            "--iterations",
            "1",
            "--warmup",
            "1",
            "--out",
            str(out),
        ]
    )
    rows = [
        line.split("|")[1:-1]
        for line in out.read_text().splitlines()
        if line.startswith("| ppo") or line.startswith("| td3")
    ]
    assert [(r[0].strip(), r[1].strip()) for r in rows] == [
        ("ppo", "eager"),
        ("ppo", "fast"),
        ("td3", "eager"),
        ("td3", "fast"),
    ]
    for r in rows:
        batch, collect_ms, update_ms, sps, updates = (float(c.replace(",", "")) for c in r[2:7])
        assert collect_ms > 0 and update_ms > 0 and sps > 0
        # PPO: 5 epochs x 4 mini-batches; TD3: 0.25 updates per transition of the 16-transition batch
        assert (batch, updates) == ((32, 20) if r[0].strip() == "ppo" else (16, 4))


def test_no_sim_mode_times_the_updates_on_batches_of_the_envs_shapes(tmp_path):
    import bench_train

    from wlocomotion.envs import GaitTrotEnv, SpotDogSlopeEnv

    for algo, env in (("ppo", GaitTrotEnv(2, device="cpu", seed=0)), ("td3", SpotDogSlopeEnv(2, device="cpu", seed=0))):
        groups, act, bound = bench_train.SYNTHETIC[algo]
        floats = {k: s.shape[-1] for k, s in env.observation_spec.items() if k != "is_init"}  # is_init: a flag
        assert floats == groups
        spec = env.action_spec_unbatched
        assert spec.shape == (act,) and spec.space.low.eq(-bound).all() and spec.space.high.eq(bound).all()
        fake = bench_train.SpecEnv(algo, 2, "cpu")
        assert fake.action_spec.shape == env.action_spec.shape
        assert set(fake.observation_spec.keys()) | {"is_init"} == set(env.observation_spec.keys())
    out = tmp_path / "update.md"
    bench_train.main(
        ["--device", "cpu", "--no-sim", "--num-envs", "8", "--steps-per-env", "4", "--td3-envs", "2"]
        + ["--td3-steps-per-env", "8", "--iterations", "1", "--warmup", "1", "--paths", "fast", "--out", str(out)]
    )
    rows = [line.split("|")[1:-1] for line in out.read_text().splitlines() if line.startswith(("| ppo", "| td3"))]
    assert [r[0].strip() for r in rows] == ["ppo", "td3"]
    for r in rows:
        batch, collect_ms, update_ms, sps, updates = (float(c.replace(",", "")) for c in r[2:7])
        assert collect_ms == 0 and update_ms > 0
        # the update's ceiling on the loop (the table rounds env-steps/s to an integer)
        assert sps == pytest.approx(batch / (update_ms / 1e3), rel=0.01, abs=0.5)
        assert (batch, updates) == ((32, 20) if r[0].strip() == "ppo" else (16, 4))
    assert "synthetic batches (no simulator)" in out.read_text()


def test_plot_learning_speed_marks_the_first_evaluation_on_target(tmp_path):
    import json

    import plot_learning_speed as pls

    hist = [{"iteration": i, "wall_s": 0.5 * i, "reward": 0.1 * i, "lin_vel_error": 1.0 / i} for i in range(1, 31)]
    for i, err, falls in ((10, 0.3, 0), (20, 0.08, 1), (30, 0.05, 0)):  # the second meets the error but falls
        hist[i - 1].update({"eval/speed_error": err, "eval/falls": falls})
    assert pls.time_to_target(hist, 0.1)["iteration"] == 30
    runs = tmp_path / "a.json"
    runs.write_text(json.dumps(hist))
    out = tmp_path / "curves.png"
    pls.main([str(runs), str(runs), "--labels", "eager", "fast", "--out", str(out)])
    assert out.stat().st_size > 10_000


def test_bench_contact_measures_box_slip_and_cost_of_a_variant(tmp_path):
    import bench_contact

    out = tmp_path / "contact.md"
    name = "pyramidal (preset pyramidal, the default)"
    rows = bench_contact.main(
        ["--variants", name, "--num-envs", "1", "--seconds", "2.5", "--num-worlds", "2", "--steps", "2"]
        + ["--out", str(out)]
    )
    (row,) = rows
    assert row["variant"] == name and 2.0 < row["creep_mm"] < 6.0  # the default's creep: 3.6 mm in 2 s
    assert abs(row["accel_error_pct"]) < 10 and row["steps_per_s"] > 0
    for cell in (row["fixed"], row["adaptive"]):
        assert cell["slip_path_cm"] >= cell["slip_net_cm"] > 0
    assert f"| {name} | {row['creep_mm']:.3f} |" in out.read_text()


def test_bench_env_times_every_layer_and_both_resets(tmp_path):
    import bench_env

    out = tmp_path / "env.md"
    bench_env.main(["--num-worlds", "2", "--steps", "4", "--repeats", "1", "--out", str(out)])
    header, _, row = out.read_text().splitlines()[2:5]
    for label in ("raw Newton", "step + TorchRL reset", "step + masked reset", "Collector, masked reset", "masked/raw"):
        assert label in header, label
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[0] == "2" and len(cells) == len(header.strip("|").split("|"))
    assert all(float(c.replace(",", "")) > 0 for c in cells[1:])  # every layer stepped and was timed
    assert float(cells[-1]) <= 1.5  # a ratio to raw Newton: no layer does the physics for free
