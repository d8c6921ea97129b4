#!/usr/bin/env bash
# Times the float path (vedet-bench) and PyTorch fp32 (tests/reference/bench_torch.py) on the
# same configuration, rig and thread counts, one after the other, and writes
# docs/performance.md. Usage: scripts/bench_float.sh [CONFIG RIG]
set -euo pipefail
cd "$(dirname "$0")/.."
CFG=${1:-models/vedet_v299_1600x640_2frame.json}
RIG=${2:-models/rigs/nuscenes-scene0061.json}
bash scripts/build.sh
mkdir -p build/perf
build/bin/vedet-bench --config "$CFG" --rig "$RIG" \
  --benchmark_filter='BM_FloatDecoderFrame|BM_FloatTokenEncoding|BM_FloatLinear|BM_FloatAttentionHead' \
  --benchmark_repetitions=3 --benchmark_report_aggregates_only=true \
  --benchmark_out=build/perf/float.json --benchmark_out_format=json
# OpenBLAS as configured on this machine picks a slow kernel: unset its two variables for
# PyTorch only.
env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 tests/reference/bench_torch.py \
  --config "$CFG" --rig "$RIG" --threads 1 2 --repeats 3 --json build/perf/torch.json
/usr/bin/python3 scripts/perf_report.py build/perf/float.json build/perf/torch.json \
  "scripts/bench_float.sh $CFG $RIG" > docs/performance.md
echo "wrote docs/performance.md"
