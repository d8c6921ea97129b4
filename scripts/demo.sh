#!/usr/bin/env bash
# The main job on the bundled default model: the VEDet trained on synthetic surround-camera
# scenes (models/synthetic: checkpoint, configuration, rig, validation and calibration
# features). Converts the checkpoint to an int8 model (calibrated on 8 frames that are not
# validation frames), runs the int8 and the float path on a validation frame, prints both
# evaluations against its ground truth and the int8-against-float drift, and draws the
# detections on the six camera images and in a bird's-eye view. The float path also runs from
# the frame's six camera images (the checkpoint's backbone and neck).
#   scripts/demo.sh [FRAME_ID]     a validation frame, syn0001000 .. syn0001015 (default the first)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
S=models/synthetic
CFG=$S/vedet_synthetic.json
RIG=$S/rig.json
GT=$S/val/gt.json
OUT=build/demo
ID=${1:-syn0001000}
FEATS=$S/val/features/$ID.npy
[ -f "$FEATS" ] || { echo "demo.sh: no validation frame $ID ($FEATS)" >&2; exit 1; }
SEED=$((10#${ID#syn}))
mkdir -p "$OUT"

echo "== converting $S/checkpoint.pth to int8 (calibration on $S/calib, 8 frames)"
build/bin/vedet-convert --checkpoint $S/checkpoint.pth --config "$CFG" --rig "$RIG" \
  --calib $S/calib/features_*.npy --out "$OUT/model.vdet" | sed -n '1,4p'

# The camera images the frame's features were computed from (the scene generator is
# deterministic from the frame's seed), for the pictures.
/usr/bin/python3 $S/generate.py --seed "$SEED" --png "$OUT/cameras_$ID" > "$OUT/cameras_$ID.txt"
mapfile -t IMAGES < <(grep "\.png$" "$OUT/cameras_$ID.txt")
PICTURE=(--camera-images "${IMAGES[@]}" --gt "$GT" --frame "$ID")

echo "== int8 path on $ID"
build/bin/vedet-run --model "$OUT/model.vdet" --features "$FEATS" --out "$OUT/dets_int8_$ID.json" \
  --picture "$OUT/int8_$ID.png" "${PICTURE[@]}" | head -5
echo "== float path on $ID"
build/bin/vedet-run --checkpoint $S/checkpoint.pth --config "$CFG" --rig "$RIG" --features "$FEATS" \
  --out "$OUT/dets_float_$ID.json" --picture "$OUT/float_$ID.png" "${PICTURE[@]}" | head -5

echo "== float path from the six camera images on $ID (backbone + neck + decoder)"
build/bin/vedet-run --checkpoint $S/checkpoint.pth --config "$CFG" --rig "$RIG" --images "${IMAGES[@]}" \
  --out "$OUT/dets_float_images_$ID.json" --features-out "$OUT/features_images_$ID.npy" | head -3

for path in float float_images int8; do
  echo "== evaluation of the $path path on $ID against its ground truth (nuScenes metric)"
  build/bin/vedet-eval --pred "$OUT/dets_${path}_$ID.json" --gt "$GT" --frame "$ID"
done

echo "== drift of int8 against float on $ID (report in $OUT/drift_$ID)"
build/bin/vedet-drift --model "$OUT/model.vdet" --checkpoint $S/checkpoint.pth --config "$CFG" \
  --rig "$RIG" --features "$FEATS" --report "$OUT/drift_$ID" | sed -n '1,13p;/^detections/,$p'
echo "== pictures (six cameras and bird's-eye view, ground truth white dashed):"
echo "   $OUT/int8_$ID.png, $OUT/float_$ID.png; drift: $OUT/drift_$ID/sqnr.png, $OUT/drift_$ID/bev.png"
echo "   the whole validation set, float and int8 against PyTorch: the test synthetic.eval_float_int8"
echo "   (tests/e2e/synthetic_eval.py; docs/quantization.md \"Trained model\")"
