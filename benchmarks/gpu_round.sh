#!/usr/bin/env bash
# One GPU round of the DEM measurements (run on the device machine from the project root,
# after `source .device/setup.sh`). Each part has its own time limit and writes its JSON
# lines under $OUT (few files: the device returns at most 8), so a part that runs long costs only itself.
set -u
OUT=${OUT:-results/gpu_round}
mkdir -p "$OUT"
part() {  # part NAME SECONDS COMMAND...
  local name=$1 limit=$2; shift 2
  local t0=$(date +%s)
  timeout "$limit" "$@" >"$OUT/$name.log" 2>&1
  echo "$name rc=$? ${SECONDS}s total, $(( $(date +%s) - t0 ))s part" | tee -a "$OUT/summary.txt"
}
for what in "$@"; do
  case $what in
    card) nvidia-smi --query-gpu=name,memory.total,clocks.max.mem --format=csv >>"$OUT/summary.txt" 2>&1 ;;
    tests) part gpu_tests 200 python3 -m pytest -m gpu tests/test_fault_gpu.py tests/test_fault_batch_gpu.py -q -p no:cacheprovider ;;
    throughput) part dem_throughput 240 python3 benchmarks/dem_throughput.py --device cuda \
      --particles 1e4 1e5 3e5 1e6 --fused 0 1 --reorder 1 ;;
    # the same throughput runs of earlier commits (their pipeline/ and benchmarks/ unpacked in
    # results/baseline or results/previous by `git archive REV pipeline benchmarks | tar -x -C DIR`)
    baseline) part dem_baseline 200 env -C results/baseline python3 benchmarks/dem_throughput.py --device cuda \
      --particles 1e4 1e5 3e5 1e6 --reorder 1 ;;
    previous) part dem_previous 200 env -C results/previous python3 benchmarks/dem_throughput.py --device cuda \
      --particles 1e4 1e5 3e5 1e6 --reorder 1 ;;
    # the default throughput runs of any source tree (tree:DIR; DIR . is this one), at the
    # sizes in $PARTICLES: variants of one change measured side by side in one call
    tree:*) dir=${what#tree:}; name=$(basename "$(cd "$dir" && pwd)")
      part "tree_$name" 200 env -C "$dir" python3 benchmarks/dem_throughput.py --device cuda \
      --particles ${PARTICLES:-1e4 1e5 3e5 1e6} --reorder 1 ;;
    fast) part dem_fast 150 python3 benchmarks/dem_throughput.py --device cuda \
      --particles 1e4 1e5 3e5 1e6 --fast-graphs 0 1 --reorder 1 ;;
    blockdim) part dem_blockdim 150 python3 benchmarks/dem_throughput.py --device cuda \
      --particles 1e5 3e5 1e6 --block-dim 128 256 --fused 0 1 --reorder 1 ;;
    profile) part dem_profile 200 python3 benchmarks/dem_kernel_profile.py --device cuda \
      ${PROFILE_ARGS:---particles 1e5 1e6 --fused 0 1 --rebuild-blocks 0 528} ;;
    blocks) part dem_blocks 240 python3 benchmarks/dem_throughput.py --device cuda \
      --particles 3e5 1e6 --rebuild-blocks 0 264 528 1056 ;;
    cpu) part dem_cpu 120 python3 benchmarks/dem_throughput.py --device cpu --particles 1e5 ;;
    batch) part dem_batch 200 python3 benchmarks/dem_batch.py --device cuda --batch-sizes 1 4 16 64 256 --fast-graphs 1 ;;
    warp) part warp_example 60 python3 benchmarks/warp_example_dem.py --device cuda \
      --example .device/warp_examples/example_dem.py ;;
    friction) part paper_friction 420 python3 -m pipeline.regime friction \
      --scene config/scenes/paper_homogeneous_mu03.yaml --scene config/scenes/paper_homogeneous_mu01.yaml \
      --layered config/scenes/paper_layered.yaml --layered-seeds 3 --seeds 8 \
      --set particles.diameter_min=2.5 --set particles.diameter_max=5.0 --device cuda --jobs 4 \
      --workdir /tmp/paper_friction_work --out "$OUT/paper_friction.json" --figures /tmp/paper_friction_figures
      tar -C /tmp -czf "$OUT/paper_friction_figures.tar.gz" paper_friction_figures 2>/dev/null ;;
    map)  # the current map (0.5 m/s, the ramp) with eight seeds a point
      sed 's/^seeds: .*/seeds: [1, 2, 3, 4, 5, 6, 7, 8]/' config/regime/regime_map_ramp.yaml \
        >config/regime/regime_map_seeds8.yaml
      part regime_map 400 python3 -m pipeline.regime map --study config/regime/regime_map_seeds8.yaml \
      --out "$OUT/regime_map.csv" --figure "$OUT/regime_map.png" --workdir /tmp/regime_map_work --device cuda --jobs 6 ;;
    # the seismic solvers on the machine's CPU cores (1, 8 and 16 OpenMP threads), and the
    # stage's cost per shot on the default chain (one thread); one part per device call
    seismic_acoustic) part seismic_acoustic 540 python3 benchmarks/seismic_throughput.py --threads 1,8,16 \
      --physics acoustic --orders 4,8 --timeout 120 --chain ;;
    seismic_elastic) part seismic_elastic 540 python3 benchmarks/seismic_throughput.py --threads 1,8,16 \
      --physics elastic --orders 4,8 --timeout 150 ;;
    *) echo "unknown part $what" >&2; exit 2 ;;
  esac
done
