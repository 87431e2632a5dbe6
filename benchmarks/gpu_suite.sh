#!/usr/bin/env bash
# The GPU measurements of docs/performance.md (and the SpotDog GPU run of docs/results/spotdog.md) in one
# command, in the order that matters most when the machine may be taken away: each step writes its log
# and results under OUT, and OUT/stamps.txt gets one line per finished step ("<epoch s> <step> rc=<code>").
#
#   bash benchmarks/gpu_suite.sh OUT [TD3_MINUTES] [VARIANTS] [TESTS]
#
# 1. bench_train.py PPO: the eager loop (the "before" path) beside fast, fast_masked_reset_tf32 (the cuda
#    preset) and fast_masked_reset_tf32_compiled;
# 2. recipes/ppo_teacher.py --device cuda (its preset) from empty Warp and inductor caches of its own
#    (seconds to the tracking target in OUT/ppo_fast/summary.json; the cold wall time in OUT/ppo_fast.log);
# 3. bench_env.py at 4096 worlds; bench_train.py TD3 (eager, fast, fast_masked_reset) at Table 2's mini-batch
#    of 256, then eager, fast_masked_reset and its TF32 and compiled-loss variants at the cuda recipe's 1024
#    worlds and mini-batch of 1024;
# 4. unless TESTS is 0, the CUDA-only tests (graph replay against eager, the recorded masked reset, the collector
#    paused only while a graph records);
# 5. recipes/td3_slope.py --device cuda for TD3_MINUTES (default 0: skipped), as it is (OUT/td3_mix) and on the
#    heading-hold prior after a critic burn-in of 16 batches (--algo.prior heading_hold --algo.critic-warmup 16384,
#    OUT/td3_mix_residual), and eval_spotdog.py on both (8
#    worlds per constant action, 64 per policy and heading-hold baseline);
# 6. unless VARIANTS is 0, the variants: bench_train.py with the profiler on fast_masked_reset_tf32 (a separate
#    call: the profiler slows the path it profiles), the teacher with TorchRL's reset (--no-masked-reset,
#    OUT/ppo_torchrl_reset) and with the compiled mini-batch loss (--algo.compile-update, OUT/ppo_compiled).
# Every step but the first teacher run shares one kernel cache. Runs detached too (setsid nohup ... &).
set -u
out=${1:?usage: gpu_suite.sh OUT [TD3_MINUTES] [VARIANTS] [TESTS]}
td3_min=${2:-0}
variants=${3:-1}
tests=${4:-1}
mkdir -p "$out"
out=$(cd "$out" && pwd)  # relative to where it is called from
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"  # the recipes import wlocomotion from this checkout
cache="${out}_kernel_cache"  # beside OUT, so that OUT holds only results (emptied at the start)
export TORCHINDUCTOR_CACHE_DIR="$cache/inductor" MPLBACKEND=Agg
export WARP_CACHE_PATH="$cache/warp"
rm -rf "$cache" "${cache}_cold"
stamp() { echo "$(date +%s) $1 rc=$2" >> "$out/stamps.txt"; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$out/gpu.txt" 2>&1
stamp start 0

python benchmarks/bench_train.py --device cuda --algos ppo --paths eager fast fast_masked_reset_tf32 \
    fast_masked_reset_tf32_compiled --iterations 10 --warmup 2 --out "$out/bench_train_ppo.md" \
    > "$out/bench_train_ppo.log" 2>&1
stamp bench_train_ppo $?
t0=$(date +%s)
WARP_CACHE_PATH="${cache}_cold/warp" TORCHINDUCTOR_CACHE_DIR="${cache}_cold/inductor" \
    python recipes/ppo_teacher.py --device cuda --algo.iterations 200 --eval.interval 10 --run-dir "$out/ppo_fast" \
    > "$out/ppo_fast.log" 2>&1
rc=$?; echo "cold_wall_s $(( $(date +%s) - t0 ))" >> "$out/ppo_fast.log"; stamp ppo_fast $rc
rm -rf "${cache}_cold"  # OUT_kernel_cache stays, for runs after this one

python benchmarks/bench_env.py --device cuda --num-worlds 4096 --out "$out/bench_env.md" > "$out/bench_env.log" 2>&1
stamp bench_env $?
python benchmarks/bench_train.py --device cuda --algos td3 --paths eager fast fast_masked_reset \
    --out "$out/bench_train_td3.md" > "$out/bench_train_td3.log" 2>&1
stamp bench_train_td3 $?

python benchmarks/bench_train.py --device cuda --algos td3 --paths eager fast_masked_reset fast_masked_reset_tf32 \
    fast_masked_reset_compiled fast_masked_reset_tf32_compiled --td3-envs 1024 --td3-steps-per-env 2 \
    --td3-batch-size 1024 --iterations 3 --warmup 1 --out "$out/bench_train_td3_1024.md" \
    > "$out/bench_train_td3_1024.log" 2>&1
stamp bench_train_td3_1024 $?

if [ "$tests" != 0 ]; then  # the tests that only run on CUDA; no doc plugin there
    WLOCOMOTION_TEST_DEVICE=cuda python -m pytest -o addopts="" -q -p no:cacheprovider tests/test_trot_env.py \
        tests/test_masked_reset.py tests/test_exploration_resets.py tests/test_capture_gc.py > "$out/cuda_tests.log" 2>&1
    stamp cuda_tests $?
fi

if awk -v m="$td3_min" 'BEGIN { exit !(m + 0 > 0) }'; then
    python recipes/td3_slope.py --device cuda --algo.time-limit-min "$td3_min" --run-dir "$out/td3_mix" \
        > "$out/td3.log" 2>&1
    stamp td3 $?
    python recipes/td3_slope.py --device cuda --algo.prior heading_hold --algo.critic-warmup 16384 \
        --algo.time-limit-min "$td3_min" \
        --run-dir "$out/td3_mix_residual" > "$out/td3_residual.log" 2>&1
    stamp td3_residual $?
    python recipes/eval_spotdog.py --device cuda --terrains 0 5 9 hill9 --grid-envs 8 \
        --policies "$out/td3_mix" "$out/td3_mix_residual" --out "$out/eval_spotdog.md" > "$out/eval_spotdog.log" 2>&1
    stamp eval_spotdog $?
fi

if [ "$variants" != 0 ]; then
    python benchmarks/bench_train.py --device cuda --algos ppo --paths fast_masked_reset_tf32 \
        --profile fast_masked_reset_tf32 --iterations 5 --warmup 2 --out "$out/bench_train_ppo_profile.md" \
        > "$out/bench_train_ppo_profile.log" 2>&1
    stamp bench_train_ppo_profile $?
    python recipes/ppo_teacher.py --device cuda --no-masked-reset --algo.iterations 200 --eval.interval 10 \
        --run-dir "$out/ppo_torchrl_reset" > "$out/ppo_torchrl_reset.log" 2>&1
    stamp ppo_torchrl_reset $?
    python recipes/ppo_teacher.py --device cuda --algo.compile-update --algo.iterations 200 --eval.interval 10 \
        --run-dir "$out/ppo_compiled" > "$out/ppo_compiled.log" 2>&1
    stamp ppo_compiled $?
fi
touch "$out/done"
