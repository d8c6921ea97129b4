#!/usr/bin/env bash
# The main job on the bundled sample: the released 2-frame configuration on the real nuScenes
# rig, with a deterministic random checkpoint, a test frame and calibration frames generated
# once into build/demo/ (a trained sample model comes with the synthetic-data work).
# Converts the checkpoint to an int8 model, runs the int8 and the float path on the test frame
# and prints the drift between them and the detections.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
CFG=models/vedet_v299_1600x640_2frame.json
RIG=models/rigs/nuscenes-scene0061.json
OUT=build/demo
N=4
if [ ! -f "$OUT/calib/motion_$((N - 1)).json" ]; then
  echo "== generating the sample checkpoint (random weights, deterministic), a test frame and $N calibration frames into $OUT"
  /usr/bin/python3 tests/reference/make_case.py --config "$CFG" --rig "$RIG" --out "$OUT" \
    --seed 2026 --no-golden --calib-frames "$N"
fi
FRAME=(--features "$OUT/features.npy" --prev-features "$OUT/prev_features.npy" --motion "$OUT/motion.json")
CAL=()
for i in $(seq 0 $((N - 1))); do CAL+=("$OUT/calib/features_$i.npy"); done
PREV=(); MOT=()
for i in $(seq 0 $((N - 1))); do PREV+=("$OUT/calib/prev_features_$i.npy"); MOT+=("$OUT/calib/motion_$i.json"); done
echo "== converting to int8 (calibration on $N frames)"
build/bin/vedet-convert --checkpoint "$OUT/checkpoint.pth" --config "$CFG" --rig "$RIG" \
  --calib "${CAL[@]}" --calib-prev "${PREV[@]}" --calib-motion "${MOT[@]}" --out "$OUT/model.vdet" \
  | sed -n '1,4p'
echo "== int8 path"
build/bin/vedet-run --model "$OUT/model.vdet" "${FRAME[@]}" --out "$OUT/dets_int8.json" \
  --bev "$OUT/bev_int8.png"
echo "== float path"
build/bin/vedet-run --checkpoint "$OUT/checkpoint.pth" --config "$CFG" --rig "$RIG" "${FRAME[@]}" \
  --out "$OUT/dets_float.json" --bev "$OUT/bev_float.png"
echo "== drift of int8 against float (report in $OUT/drift)"
build/bin/vedet-drift --model "$OUT/model.vdet" --checkpoint "$OUT/checkpoint.pth" --config "$CFG" \
  --rig "$RIG" "${FRAME[@]}" --report "$OUT/drift" | sed -n '1,22p;/^detections/,$p'
echo "== detections: $OUT/dets_int8.json, $OUT/dets_float.json; pictures: $OUT/bev_int8.png, $OUT/bev_float.png, $OUT/drift/bev.png, $OUT/drift/sqnr.png"
