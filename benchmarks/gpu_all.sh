#!/usr/bin/env bash
# SPDX-License-Identifier: Apache-2.0
# Every GPU table of the project in parts that each finish in <= 9 minutes on one H100/H200.
#
#   bash benchmarks/gpu_all.sh OUTDIR part0    # the quick check (<= 5 min): throughput at 1e4 and 1e6, the
#                                              # pass anatomy at 1M, adapted h at 1M, the CUDA test selection
#   bash benchmarks/gpu_all.sh OUTDIR part1    # throughput (1e4..1e6, both density modes, IEEE rows, references;
#                                              # then 4e6 and 1e7: memory, growth, finite)
#   bash benchmarks/gpu_all.sh OUTDIR part2    # adaptive overhead at 1M + CUDA test selection
#   bash benchmarks/gpu_all.sh OUTDIR part3    # example scenes, dx 0.01, controlled and uncontrolled
#   bash benchmarks/gpu_all.sh OUTDIR part4    # speed against error (dam break, tank; both density modes,
#                                              # fast math on and off)
#   bash benchmarks/gpu_all.sh OUTDIR part5    # issue 15 levers 3/4: control low pass, grid against exact
#                                              # gather (1M dam break, example scenes at dx 0.01; tracking
#                                              # runs at dx 0.02); far marks and fused sparse pilot at 1M
#   bash benchmarks/gpu_all.sh OUTDIR part6    # issue 15 lever 4 / small N: adapted-h rows and the pilot on
#                                              # the solver's cells (adaptive overhead at 1M and 1e4, the
#                                              # pair passes at 1M), device work per sub-step with times
#   bash benchmarks/gpu_all.sh OUTDIR part7    # colliders (issue 24): SPHERIC Test 2, 6 s at dx 0.02 and 0.015
#                                              # (84k / 200k particles; benchmarks/spheric_test2.py)
#   bash benchmarks/gpu_all.sh OUTDIR part8    # SPHERIC Test 2, 6 s at dx 0.01 (675k particles), sampled
#                                              # every 2 ms (PART8_SAMPLE_DT); writes its metrics as it goes
#   bash benchmarks/gpu_all.sh OUTDIR part9    # collider cost per sub-step at 1M particles (box, static,
#                                              # static + moving; benchmarks/collider_cost.py, PART9_ARGS)
#   bash benchmarks/gpu_all.sh OUTDIR part10   # the stage shots (issue 26) at dx 0.02 with their layers, the
#                                              # nozzle near a wall (issue 29), emitter/sink/stage tests on CUDA
#   bash benchmarks/gpu_all.sh OUTDIR surface  # the liquid surface at 1M and 1e7 (issue 30): dense against
#                                              # blocked grids, one drop and two far apart, and the surface
#                                              # tests on CUDA (SURFACE_SIZES, default "1e6 1e7")
#   bash benchmarks/gpu_all.sh OUTDIR part11   # issue 28 item 3: Lobovsky et al. 2014 far-wall pressures at
#                                              # dx 0.01 / 0.0075 / 0.005 (27k / 64k / 216k particles, 1.25 s;
#                                              # benchmarks/lobovsky.py, PART11_DX), then SPHERIC Test 2 P1-P8
#                                              # (face probe) at dx 0.02 for 2 s (PART11_T2_END)
#   bash benchmarks/gpu_all.sh OUTDIR lanes    # issue 30 lever 3: lanes per particle 1 / 8 / 32 at 1e4, 3e4,
#                                              # 1e5 (throughput) and per pass at 1e4 (anatomy), the lanes
#                                              # tests on CUDA (LANES_SIZES, default "1e4 3e4 1e5")
#   bash benchmarks/gpu_all.sh OUTDIR levers   # issue 30 levers 1 and 4: the step at 1M with whole against
#                                              # half-cell rows (throughput, both in one process), the pair
#                                              # passes per row mode (anatomy), adapted h old (--cellwise)
#                                              # against new (split plain-cell launch) at 1M, the CUDA tests
#                                              # of sub-cells, far marks and adapted rows
#   bash benchmarks/gpu_all.sh OUTDIR issue30  # issue 30's targets in one part (<= 9 min on one H100): the CUDA
#                                              # tests (every "-k cuda" test, in ISSUE30_SHARDS parallel pytest
#                                              # processes, default 4: Warp's compiles are CPU-bound), the step at
#                                              # 1e4 (32 lanes and one, compacted and direct pair loops, Warp's
#                                              # example_sph beside) and 1M (both loops, the bare HashGrid gather
#                                              # beside), 4M (memory, growth), adapted h at 1M with each row's
#                                              # kernels (and AKDE with far marks), colliders at 1M with their
#                                              # kernels, the surface at 1M (blocks of 64 and 256 MiB, dense;
#                                              # each frame by kernel), then the sweep part;
#                                              # ISSUE30_SKIP="4e6 surface ..." leaves rows out
#   bash benchmarks/gpu_all.sh OUTDIR sweep    # 4 wedges at dx 0.01, two at a time on 2 GPUs against one GPU
#                                              # (sweep_wall_time.py; needs Ray, gpu-wheels.sh EXTRA=ray, and two
#                                              # CUDA devices: with fewer it writes why it did not run)
#   bash benchmarks/gpu_all.sh OUTDIR all      # parts 1-6 in a row (about 45 minutes)
#
# part5 takes SKELSPH_DEVICE (default cuda:0), PART5_ARGS and PART5_PASSES_ARGS (default: the sizes
# above), so that `SKELSPH_DEVICE=cpu PART5_ARGS=--quick PART5_PASSES_ARGS="--n 2e3 --repeat 2"
# bash benchmarks/gpu_all.sh /tmp/g part5` checks it end to end on a CPU. part6 likewise takes
# SKELSPH_DEVICE, PART6_LARGE (default "--n 1e6 --repeat 3"), PART6_SMALL (default "--n 1e4
# --steps 200 --repeat 5"), PART6_PASSES (default "--n 1e6 --repeat 20") and PART6_COUNT (default
# "--n 1e4 --time") and PART6_ANATOMY (default "--n 1e6"): `SKELSPH_DEVICE=cpu PART6_LARGE="--n 2e3 --steps 2" PART6_SMALL="--n 1e3
# --steps 2" PART6_PASSES="--n 2e3 --repeat 1" PART6_COUNT="--n 1e3 --steps 1"
# PART6_ANATOMY="--n 1e3 --repeat 1" bash benchmarks/gpu_all.sh /tmp/g part6` runs it on a CPU.
#
# Needs the package importable (PYTHONPATH or an install) and a CUDA device as cuda:0; run from
# the repository root (part2 runs tests/ from there). SKELSPH_COMMIT names the commit in the
# JSON where the checkout has no .git. Each part writes under OUTDIR/<part>/ and a log; a part
# cut short by `timeout` keeps what it wrote (the scripts write partial results as they go).
set -u
OUT=${1:?usage: gpu_all.sh OUTDIR part0|part1|...|part11|surface|lanes|levers|issue30|sweep|all}
PART=${2:-all}
HERE=$(cd "$(dirname "$0")" && pwd)
export PYTHONUNBUFFERED=1
export SKELSPH_COMMIT=${SKELSPH_COMMIT:-$(git -C "$HERE/.." rev-parse --short HEAD 2>/dev/null || echo unknown)}
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > "$OUT/gpu.txt" 2>&1 || true

cuda_tests_sharded() {  # DIR SHARDS: the "-k cuda" tests split by file into SHARDS parallel pytest processes
  local dir=$1 shards=$2 k
  python3 -P -m pytest --collect-only -q -k cuda tests 2>/dev/null | grep '::' > "$dir/cuda_tests.txt"
  # whole files to shards, the largest first onto the shard with the fewest tests (one compile of a module each)
  cut -d: -f1 "$dir/cuda_tests.txt" | sort | uniq -c | sort -rn | awk -v n="$shards" -v d="$dir" '
    { best = 0; for (k = 1; k < n; k++) if (load[k] < load[best]) best = k; load[best] += $1; print $2 > (d "/shard" best ".files") }'
  for k in $(seq 0 $((shards - 1))); do
    [ -s "$dir/shard$k.files" ] || continue
    grep -F -f "$dir/shard$k.files" "$dir/cuda_tests.txt" > "$dir/shard$k.ids"
    # ISSUE30_PYTEST_ARGS="-v --tb=short": a log cut by the limit still names each test's outcome
    timeout "${ISSUE30_TEST_LIMIT:-280}" python3 -P -m pytest ${ISSUE30_PYTEST_ARGS:--q -rf} $(cat "$dir/shard$k.ids") \
      > "$dir/pytest_cuda_shard$k.log" 2>&1 &
  done
  wait
  for k in $(seq 0 $((shards - 1))); do
    [ -f "$dir/pytest_cuda_shard$k.log" ] && { grep -E "^FAILED|^ERROR| FAILED| ERROR" "$dir/pytest_cuda_shard$k.log";
                                             tail -n 1 "$dir/pytest_cuda_shard$k.log"; }
  done | tee "$dir/pytest_cuda_summary.txt"
}

run_part() {
  local part=$1 dir="$OUT/$1"
  mkdir -p "$dir"
  echo "== $part at $SKELSPH_COMMIT, $(date -u +%H:%M:%S)"
  case $part in
    part0)
      timeout 70 python3 "$HERE/pair_pass_anatomy.py" --device cuda:0 --n 1e6 --out "$dir/anatomy"
      timeout 90 python3 "$HERE/throughput.py" --device cuda:0 --sizes 1e4 1e6 --ieee --out "$dir/throughput"
      timeout 40 python3 "$HERE/adaptive_overhead.py" --device cuda:0 --n 1e6 --repeat 2 --out "$dir/overhead"
      timeout 110 python3 -P -m pytest -q -k cuda tests 2>&1 | tee "$dir/pytest_cuda.log" | tail -3 ;;
    part1)
      timeout 300 python3 "$HERE/throughput.py" --device cuda:0 --sizes 1e4 1e5 1e6 --ieee --out "$dir"
      timeout 200 python3 "$HERE/throughput.py" --device cuda:0 --sizes 4e6 1e7 --ieee --no-hashgrid --no-reference \
        --densities summation --out "$dir/large" ;;
    part2)
      timeout 240 python3 "$HERE/adaptive_overhead.py" --device cuda:0 --n 1e6 --out "$dir"
      timeout 290 python3 -P -m pytest -q -k cuda tests 2>&1 | tee "$dir/pytest_cuda.log" | tail -3 ;;
    part3)
      timeout 530 python3 "$HERE/example_scenes.py" --device cuda:0 --dx 0.01 --baseline --out "$dir" ;;
    part4)
      timeout 530 python3 "$HERE/speed_vs_error.py" --device cuda:0 --kernels cubic --fast-math on off --out "$dir" ;;
    part5)
      timeout 150 python3 "$HERE/control_low_pass.py" --device "${SKELSPH_DEVICE:-cuda:0}" --parts filter \
        ${PART5_ARGS:---n 1e6 --dam-time 0.2 --dx 0.01 --frames 24} --out "$dir/filter"
      timeout 90 python3 "$HERE/adaptive_passes.py" --device "${SKELSPH_DEVICE:-cuda:0}" \
        ${PART5_PASSES_ARGS:---n 1e6 --repeat 20} --out "$dir/passes"
      timeout 220 python3 "$HERE/control_low_pass.py" --device "${SKELSPH_DEVICE:-cuda:0}" --parts tracking \
        ${PART5_ARGS:---dx 0.02} --out "$dir/tracking" ;;
    part6)
      timeout 150 python3 "$HERE/launch_count.py" --device "${SKELSPH_DEVICE:-cuda:0}" \
        ${PART6_COUNT:---n 1e4 --time} --out "$dir/launch_count.json"
      timeout 180 python3 "$HERE/adaptive_overhead.py" --device "${SKELSPH_DEVICE:-cuda:0}" \
        ${PART6_LARGE:---n 1e6 --repeat 3} --out "$dir/overhead_large"
      timeout 60 python3 "$HERE/adaptive_overhead.py" --device "${SKELSPH_DEVICE:-cuda:0}" \
        ${PART6_SMALL:---n 1e4 --steps 200 --repeat 5} --out "$dir/overhead_small"
      timeout 90 python3 "$HERE/adaptive_passes.py" --device "${SKELSPH_DEVICE:-cuda:0}" \
        ${PART6_PASSES:---n 1e6 --repeat 20} --out "$dir/passes"
      timeout 60 python3 "$HERE/pair_pass_anatomy.py" --device "${SKELSPH_DEVICE:-cuda:0}" \
        ${PART6_ANATOMY:---n 1e6} --out "$dir/anatomy" ;;
    part7)
      for dx in ${PART7_DX:-0.02 0.015}; do
        timeout 260 python3 "$HERE/spheric_test2.py" --device "${SKELSPH_DEVICE:-cuda:0}" --dx "$dx" \
          --end-time "${PART7_END:-6}" --out "$dir/spheric_test2"
      done ;;
    part8)
      timeout 530 python3 "$HERE/spheric_test2.py" --device "${SKELSPH_DEVICE:-cuda:0}" --dx 0.01 \
        --end-time "${PART7_END:-6}" --sample-dt "${PART8_SAMPLE_DT:-0.002}" --out "$dir/spheric_test2" ;;
    part9)
      timeout 500 python3 "$HERE/collider_cost.py" --device "${SKELSPH_DEVICE:-cuda:0}" ${PART9_ARGS:---particles 1e6} \
        --out "$dir/collider_cost" ;;
    part10)
      for shot in shot guided; do
        timeout 200 python3 -P -m skelsph_warp run "examples/stage_shot/$shot.toml" --device "${SKELSPH_DEVICE:-cuda:0}" \
          --set scene.dx=0.02 -f -o "$dir/stage_$shot.usdc"
      done
      timeout 200 python3 "$HERE/nozzle_near_wall.py" --device "${SKELSPH_DEVICE:-cuda:0}" --out "$dir"
      timeout 120 python3 -P -m pytest -q tests/test_emitters_sinks.py tests/test_stage.py 2>&1 | tee "$dir/pytest.log" | tail -3 ;;
    surface)
      for n in ${SURFACE_SIZES:-1e6 1e7}; do
        timeout 420 python3 "$HERE/surface_timing.py" --device "${SKELSPH_DEVICE:-cuda:0}" --sizes "$n" \
          --scenes pool two_blobs --methods warp warp_dense warp_blocked --out "$dir/surface_blocked_$n.json"
      done
      timeout 120 python3 -P -m pytest -q -k cuda tests/test_surface.py tests/test_surface_blocked.py 2>&1 \
        | tee "$dir/pytest_cuda.log" | tail -3 ;;
    part11)
      timeout 560 python3 "$HERE/lobovsky.py" --device "${SKELSPH_DEVICE:-cuda:0}" --dx ${PART11_DX:-0.01 0.0075 0.005} \
        --out "$dir/lobovsky"
      timeout 190 python3 "$HERE/spheric_test2.py" --device "${SKELSPH_DEVICE:-cuda:0}" --dx 0.02 \
        --end-time "${PART11_T2_END:-2}" --out "$dir/spheric_test2_p1p8" ;;
    lanes)
      timeout 300 python3 "$HERE/throughput.py" --device "${SKELSPH_DEVICE:-cuda:0}" --sizes ${LANES_SIZES:-1e4 3e4 1e5} \
        --lanes 1 8 32 --densities summation --no-hashgrid --no-reference --out "$dir/throughput"
      timeout 90 python3 "$HERE/pair_pass_anatomy.py" --device "${SKELSPH_DEVICE:-cuda:0}" --n 1e4 --lanes 8 32 \
        --out "$dir/anatomy_1e4"
      timeout 150 python3 -P -m pytest -q -k cuda tests/test_pair_lanes.py tests/test_wall_activity.py 2>&1 \
        | tee "$dir/pytest_cuda.log" | tail -3 ;;
    levers)
      timeout 150 python3 "$HERE/throughput.py" --device "${SKELSPH_DEVICE:-cuda:0}" --sizes ${LEVERS_SIZES:-1e6} \
        --row-subcells 1 2 --densities summation --out "$dir/throughput"
      timeout 90 python3 "$HERE/pair_pass_anatomy.py" --device "${SKELSPH_DEVICE:-cuda:0}" --n 1e6 --row-subcells 2 \
        --lanes --out "$dir/anatomy_1e6"
      timeout 240 python3 "$HERE/adaptive_overhead.py" --device "${SKELSPH_DEVICE:-cuda:0}" --n 1e6 --cellwise \
        --plain-launch both --max-registers 85 --walls-apart --repeat 3 --out "$dir/overhead"
      timeout 150 python3 -P -m pytest -q -k cuda tests/test_row_subcells.py tests/test_far_marks.py \
        tests/test_adapted_rows.py 2>&1 | tee "$dir/pytest_cuda.log" | tail -3 ;;
    issue30)  # ISSUE30_SKIP: rows to leave out, of "tests 1e4 1e6 4e6 adapted colliders surface sweep"
      skip() { case " ${ISSUE30_SKIP:-} " in *" $1 "*) echo "issue30: $1 skipped (ISSUE30_SKIP)"; return 0 ;; esac; return 1; }
      skip tests || cuda_tests_sharded "$dir" "${ISSUE30_SHARDS:-4}"
      skip 1e4 || timeout 80 python3 "$HERE/throughput.py" --device cuda:0 --sizes 1e4 --lanes 32 1 \
        --pair-loops compact direct --densities summation --no-hashgrid --out "$dir/throughput_1e4"
      skip 1e6 || timeout 110 python3 "$HERE/throughput.py" --device cuda:0 --sizes 1e6 --pair-loops compact direct \
        --densities summation --no-hashgrid --no-reference --out "$dir/throughput_1e6"
      skip 4e6 || timeout 60 python3 "$HERE/throughput.py" --device cuda:0 --sizes 4e6 --densities summation \
        --no-hashgrid --no-reference --out "$dir/throughput_4e6"
      skip adapted || timeout 160 python3 "$HERE/adaptive_overhead.py" --device cuda:0 --n 1e6 --repeat 2 --kernels 3 --akde-marks \
        --out "$dir/overhead"
      skip colliders || timeout 120 python3 "$HERE/collider_cost.py" --device cuda:0 --particles 1e6 --steps 30 \
        --rounds 2 --kernels 10 --out "$dir/collider_cost"
      skip surface || timeout 150 python3 "$HERE/surface_timing.py" --device cuda:0 --sizes 1e6 --scenes pool \
        --methods warp_blocked warp_dense --repeat 2 --kernels --out "$dir/surface_1e6.json"
      skip surface || timeout 80 python3 "$HERE/surface_timing.py" --device cuda:0 --sizes 1e6 --scenes pool \
        --methods warp_blocked --block-budget 268435456 --repeat 2 --kernels --out "$dir/surface_1e6_256mib.json"
      skip sweep || run_part sweep ;;
    sweep)
      gpus=$(nvidia-smi -L 2>/dev/null | grep -c '^GPU' || true)
      if [ "${gpus:-0}" -lt 2 ] || ! python3 -c "import ray" 2>/dev/null; then
        echo "sweep: not run ($gpus CUDA device(s), ray $(python3 -c 'import ray; print(ray.__version__)' 2>/dev/null || echo missing)):" \
          "the two-GPU sweep needs two devices and Ray" | tee "$dir/not_run.txt"
      else
        # the same 4 wedges (stiffness x adaptive) one at a time on one GPU, then two at a time on two
        CUDA_VISIBLE_DEVICES=0 timeout 270 python3 "$HERE/sweep_wall_time.py" --device cuda:0 --dx 0.01 --stiffness 0.5 1 \
          --adaptive none sparse --gpus-per-wedge 1 --out "$dir/sweep_one_gpu.json"
        CUDA_VISIBLE_DEVICES=0,1 timeout 270 python3 "$HERE/sweep_wall_time.py" --device cuda:0 --dx 0.01 --stiffness 0.5 1 \
          --adaptive none sparse --gpus-per-wedge 1 --out "$dir/sweep_two_gpus.json"
      fi ;;
    *) echo "unknown part $part (part0..part11, surface, lanes, levers, issue30, sweep, all)"; return 2 ;;
  esac
}

if [ "$PART" = all ]; then
  for p in part1 part2 part3 part4 part5 part6; do run_part $p 2>&1 | tee "$OUT/$p.log"; done
else
  run_part "$PART" 2>&1 | tee "$OUT/$PART.log"
fi
