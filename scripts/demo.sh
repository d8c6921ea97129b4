#!/usr/bin/env bash
# The main job on the bundled default model, camera images in, boxes out: the VEDet trained on
# synthetic surround-camera scenes (models/synthetic: checkpoint, configuration, rig; a 2-frame
# model: each frame comes with the frame 0.5 s earlier and the ego motion between them). Renders
# 8 calibration frames (seeds 2000-2007, not validation frames) and one validation frame as six
# camera PNGs each, and their past frames (the scene generator is deterministic from the seed), converts the
# checkpoint, backbone and neck included, to one int8 model calibrated on those images, runs the
# int8 and the float path on the frame's images, prints both evaluations against its ground
# truth and the int8-against-float drift (every backbone tensor too), and draws the detections
# on the six camera images and in a bird's-eye view.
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
[ -f "$S/val/features/$ID.npy" ] || { echo "demo.sh: no validation frame $ID" >&2; exit 1; }
SEED=$((10#${ID#syn}))
mkdir -p "$OUT"

echo "== rendering the camera images: 8 calibration frames and $ID"
CALIB=() CALIB_PREV=() CALIB_MOTION=()
for seed in 2000 2001 2002 2003 2004 2005 2006 2007; do
  /usr/bin/python3 $S/generate.py --seed $seed --past --png "$OUT/calib/$seed" > /dev/null
  CALIB+=("$OUT/calib/$seed") CALIB_PREV+=("$OUT/calib/$seed/prev") CALIB_MOTION+=("$OUT/calib/$seed/motion.json")
done
/usr/bin/python3 $S/generate.py --seed "$SEED" --past --png "$OUT/cameras_$ID" > "$OUT/cameras_$ID.txt"
mapfile -t IMAGES < <(grep "\.png$" "$OUT/cameras_$ID.txt")
PICTURE=(--camera-images "${IMAGES[@]}" --gt "$GT" --frame "$ID")
FRAME=(--images-dir "$OUT/cameras_$ID" --prev-images-dir "$OUT/cameras_$ID/prev" --motion "$OUT/cameras_$ID/motion.json")

echo "== converting $S/checkpoint.pth (backbone, neck and decoder) to int8, calibrated on the images"
build/bin/vedet-convert --checkpoint $S/checkpoint.pth --config "$CFG" --rig "$RIG" \
  --calib-images "${CALIB[@]}" --calib-prev-images "${CALIB_PREV[@]}" --calib-motion "${CALIB_MOTION[@]}" \
  --out "$OUT/model.vdet" | sed -n '1,4p;/^image network/p'

echo "== int8 path on $ID's camera images"
build/bin/vedet-run --model "$OUT/model.vdet" "${FRAME[@]}" \
  --out "$OUT/dets_int8_$ID.json" --picture "$OUT/int8_$ID.png" "${PICTURE[@]}" | head -5
echo "== float path on $ID's camera images"
build/bin/vedet-run --checkpoint $S/checkpoint.pth --config "$CFG" --rig "$RIG" \
  "${FRAME[@]}" --out "$OUT/dets_float_$ID.json" \
  --picture "$OUT/float_$ID.png" "${PICTURE[@]}" | head -5

for path in float int8; do
  echo "== evaluation of the $path path on $ID against its ground truth (nuScenes metric)"
  build/bin/vedet-eval --pred "$OUT/dets_${path}_$ID.json" --gt "$GT" --frame "$ID"
done

echo "== drift of int8 against float on $ID (report in $OUT/drift_$ID)"
build/bin/vedet-drift --model "$OUT/model.vdet" --checkpoint $S/checkpoint.pth --config "$CFG" \
  --rig "$RIG" "${FRAME[@]}" --report "$OUT/drift_$ID" \
  | sed -n '1,13p;/^image network/,$p'
echo "== pictures (six cameras and bird's-eye view, ground truth white dashed):"
echo "   $OUT/int8_$ID.png, $OUT/float_$ID.png; drift: $OUT/drift_$ID/sqnr.png, $OUT/drift_$ID/bev.png"
echo "   the whole validation set from images, int8 against float: the test images.int8_synthetic"
echo "   (tests/e2e/images_int8.py; docs/quantization.md \"Trained model from camera images\")"
