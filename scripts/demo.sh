#!/usr/bin/env bash
# The main job on the bundled sample: the released 2-frame configuration on the real nuScenes
# rig, with a deterministic random checkpoint and features generated once into build/demo/
# (a trained sample model comes with the synthetic-data work). Runs the float path and prints
# the detections.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
CFG=models/vedet_v299_1600x640_2frame.json
RIG=models/rigs/nuscenes-scene0061.json
OUT=build/demo
if [ ! -f "$OUT/checkpoint.pth" ]; then
  echo "== generating the sample checkpoint (random weights, deterministic) and features into $OUT"
  /usr/bin/python3 tests/reference/make_case.py --config "$CFG" --rig "$RIG" --out "$OUT" \
    --seed 2026 --no-golden
fi
echo "== float path"
build/bin/vedet-run --checkpoint "$OUT/checkpoint.pth" --config "$CFG" --rig "$RIG" \
  --features "$OUT/features.npy" --prev-features "$OUT/prev_features.npy" \
  --motion "$OUT/motion.json" --out "$OUT/dets_float.json" --bev "$OUT/bev_float.png"
echo "== detections written to $OUT/dets_float.json, bird's-eye view to $OUT/bev_float.png"
