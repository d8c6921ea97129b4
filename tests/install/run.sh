#!/usr/bin/env bash
# Installs the build tree into a scratch prefix and builds four programs outside the tree
# against it, then runs them:
#   consumer      C++, find_package(vedet) (both components): loads a configuration and a rig
#   detect_cpp    C++, find_package(vedet COMPONENTS runtime) with Eigen, nlohmann-json and
#                 libzip disabled: the static int8 runtime runs the tiny int8 model
#   detect        C only (project(... LANGUAGES C)), vedet::vedet = libvedet.so
#   detect_pc     C only, compiled by cc with pkg-config's flags for libvedet.so
# The three detectors must print the same detections as vedet-run on the same inputs.
#   run.sh BUILD SRC WORK MODEL CASE    (MODEL, CASE: the int8 tests' tiny model and its inputs)
set -euo pipefail
build=$1 src=$2 work=$3 model=$4 case=$5
rm -rf "$work"
prefix=$work/prefix
cmake --install "$build" --prefix "$prefix" >/dev/null

# 1. The host library.
cmake -S "$src/tests/install/consumer" -B "$work/consumer" -G Ninja \
  -DCMAKE_PREFIX_PATH="$prefix" >/dev/null
cmake --build "$work/consumer" >/dev/null
out=$("$work/consumer/consumer" "$src/models/vedet_v299_1600x640_2frame.json" \
  "$src/models/rigs/nuscenes-scene0061.json")
echo "$out"
[ "$out" = "vedet_v299_1600x640_2frame: 6 cameras, 40x100 features" ]

# 2. Runtime only, without the host's dependencies.
cmake -S "$src/tests/install/runtime_consumer" -B "$work/runtime_consumer" -G Ninja \
  -DCMAKE_PREFIX_PATH="$prefix" --no-warn-unused-cli -DCMAKE_DISABLE_FIND_PACKAGE_Eigen3=ON \
  -DCMAKE_DISABLE_FIND_PACKAGE_nlohmann_json=ON -DCMAKE_DISABLE_FIND_PACKAGE_libzip=ON >/dev/null
cmake --build "$work/runtime_consumer" >/dev/null
# ... and asking for the host component under the same conditions must fail to configure.
if cmake -S "$src/tests/install/consumer" -B "$work/host_without_deps" -G Ninja \
    -DCMAKE_PREFIX_PATH="$prefix" -DCMAKE_DISABLE_FIND_PACKAGE_Eigen3=ON >/dev/null 2>&1; then
  echo "FAIL: the host component configured without Eigen"; exit 1
fi

# 3. C only, through CMake.
cmake -S "$src/tests/install/c_consumer" -B "$work/c_consumer" -G Ninja \
  -DCMAKE_PREFIX_PATH="$prefix" >/dev/null
cmake --build "$work/c_consumer" >/dev/null

# 4. C only, through pkg-config.
lib=$(ls -d "$prefix"/lib*/pkgconfig | head -1)
flags=$(PKG_CONFIG_PATH=$lib pkg-config --cflags --libs vedet)
cc -std=c11 -Wall -Werror "$src/tests/install/c_consumer/detect.c" $flags -o "$work/detect_pc"

# libvedet.so exports the C API and nothing else, and needs no library outside the C/C++ runtime.
so=$(ls "$prefix"/lib*/libvedet.so | head -1)
others=$(nm -D --defined-only "$so" | awk '{print $3}' | grep -v '^vedet_' || true)
[ -z "$others" ] || { echo "FAIL: libvedet.so exports more than the C API: $others"; exit 1; }
if ldd "$so" | grep -vE 'linux-vdso|libstdc\+\+|libm\.|libgcc_s|libc\.|ld-linux' | grep -q .; then
  echo "FAIL: libvedet.so depends on more than the C/C++ runtime:"; ldd "$so"; exit 1
fi
echo "libvedet.so: $(nm -D --defined-only "$so" | grep -c ' vedet_') C functions exported"

# The inputs as raw float32 and text, and the same past extrinsics as a motion file for
# vedet-run (the case's motion composed with the rig's cameras, written out as matrices).
/usr/bin/python3 - "$case" "$work" "$src/models/rigs/nuscenes-scene0061-small.json" <<'PY'
import json, sys
import numpy as np
case, work, rig = sys.argv[1:]
for name in ("features", "prev_features"):
    np.load(f"{case}/{name}.npy").astype("<f4").tofile(f"{work}/{name}.f32")
t = np.array(json.load(open(f"{case}/motion.json"))["cur_from_past"])
past = [(t @ np.array(c["cam2lidar"]["matrix"])).tolist() for c in json.load(open(rig))["cameras"]]
json.dump({"past_cam2lidar": [{"matrix": m} for m in past], "dt": 0.5},
          open(f"{work}/motion.json", "w"))
with open(f"{work}/past.txt", "w") as f:
    for m in past:
        f.write(" ".join(repr(v) for row in m for v in row) + "\n")
PY
"$build/bin/vedet-run" --model "$model" --features "$case/features.npy" \
  --prev-features "$case/prev_features.npy" --motion "$work/motion.json" --threads 1 \
  --out "$work/vedet_run.json" >/dev/null
/usr/bin/python3 - "$work/vedet_run.json" > "$work/want.txt" <<'PY'
import json, sys
import numpy as np
f32 = lambda v: "%.9g" % np.float32(v)
for d in json.load(open(sys.argv[1]))["detections"]:
    vals = [d["score"]] + d["center"] + d["size"] + [d["yaw"]] + d["velocity"]
    print(d["label"], " ".join(f32(v) for v in vals))
PY
inputs=("$model" "$work/features.f32" "$work/prev_features.f32" "$work/past.txt" 0.5)
"$work/runtime_consumer/detect_cpp" "${inputs[@]}" > "$work/detect_cpp.txt"
"$work/c_consumer/detect" "${inputs[@]}" > "$work/detect.txt"
LD_LIBRARY_PATH=$(dirname "$so") "$work/detect_pc" "${inputs[@]}" > "$work/detect_pc.txt"
n=$(wc -l < "$work/want.txt")
[ "$n" -gt 0 ] || { echo "FAIL: vedet-run found no detections"; exit 1; }
for prog in detect_cpp detect detect_pc; do
  cmp "$work/want.txt" "$work/$prog.txt" ||
    { echo "FAIL: $prog's detections differ from vedet-run's"; diff "$work/want.txt" "$work/$prog.txt" | head; exit 1; }
done
echo "detect_cpp (runtime only), detect (C, CMake) and detect_pc (C, pkg-config): the same $n detections as vedet-run"

# 5. The installed Python module (host component), outside the build tree: the same detections.
site=$(ls -d "$prefix"/lib/python3*/dist-packages 2>/dev/null | head -1 || true)
if [ -n "$site" ]; then
  PYTHONPATH=$site /usr/bin/python3 - "$model" "$case" "$work/motion.json" "$work/want.txt" <<'PY'
import sys
import numpy as np
import vedet
model, case, motion, want = sys.argv[1:]
assert "/dist-packages/vedet/" in vedet.__file__, vedet.__file__
m = vedet.Model(model, threads=1)
dets = m.run(np.load(f"{case}/features.npy"), np.load(f"{case}/prev_features.npy"), vedet.load_motion(motion))
f32 = lambda v: "%.9g" % np.float32(v)
got = [d["label"] + " " + " ".join(f32(v) for v in [d["score"], *d["center"], *d["size"], d["yaw"], *d["velocity"]])
       for d in dets]
assert got == open(want).read().splitlines(), "the installed Python module's detections differ from vedet-run's"
print(f"installed Python module ({vedet.version()}): the same {len(got)} detections")
PY
else
  echo "installed Python module: not built (no pybind11)"
fi

# 6. Camera images in: the synthetic model converted with --calib-images (4 calibration
# frames), one validation frame's images brought to the rig's original size (so that the
# session's own resize and crop run), as raw BGR for detect (vedet_session_run_images) and as
# PNG for vedet-run --model --images: the same detections. The aarch64 test (scripts/test.sh)
# runs the cross-built detect on the same files against want_images.txt.
syn=$src/models/synthetic
img=$work/images
rm -rf "$img"
mkdir -p "$img"
past=() past_calib=()
if grep -q '"frames": 2' "$syn/vedet_synthetic.json"; then     # a 2-frame model: the past frames too
  past=(--past)
  past_calib=(--calib-prev-images "$img"/png_200{0,1,2,3}/prev --calib-motion "$img"/png_200{0,1,2,3}/motion.json)
fi
for seed in 2000 2001 2002 2003 1000; do
  /usr/bin/python3 "$syn/generate.py" --seed $seed "${past[@]}" --png "$img/png_$seed" >/dev/null
done
"$build/bin/vedet-convert" --checkpoint "$syn/checkpoint.pth" --config "$syn/vedet_synthetic.json" \
  --rig "$syn/rig.json" --calib-images "$img"/png_200{0,1,2,3} "${past_calib[@]}" \
  --out "$work/syn_images.vdet" --quiet >/dev/null
/usr/bin/python3 - "$syn/rig.json" "$img/png_1000" "$img/full" <<'PY'
import json, os, sys
import cv2
rig, src, dst = sys.argv[1:]
r = json.load(open(rig))
h, w = r["original_size"]
frames = [(src, dst)]
if os.path.exists(os.path.join(src, "motion.json")):          # a 2-frame model's past frame
    frames.append((os.path.join(src, "prev"), os.path.join(dst, "prev")))
bgr = []
for s, d in frames:
    os.makedirs(d, exist_ok=True)
    for c in r["cameras"]:
        a = cv2.resize(cv2.imread(os.path.join(s, c["name"] + ".png")), (w, h), interpolation=cv2.INTER_LINEAR)
        cv2.imwrite(os.path.join(d, c["name"] + ".png"), a)
        a.tofile(os.path.join(d, c["name"] + ".bgr"))
        bgr.append(os.path.join(d, c["name"] + ".bgr"))
n = len(r["cameras"])
args = [str(h), str(w)] + bgr[:n]
if len(frames) == 2:
    m = json.load(open(os.path.join(src, "motion.json")))
    with open(os.path.join(dst, "motion.json"), "w") as f:
        json.dump(m, f)
    with open(os.path.join(dst, "cur_from_past.txt"), "w") as f:
        f.write(" ".join(repr(float(v)) for row in m["cur_from_past"] for v in row) + "\n")
    args += ["--prev"] + bgr[n:] + [os.path.join(dst, "cur_from_past.txt"), repr(float(m["dt"]))]
print(" ".join(args), file=open(os.path.join(dst, "args.txt"), "w"))
PY
past_run=()
[ -f "$img/full/motion.json" ] && past_run=(--prev-images-dir "$img/full/prev" --motion "$img/full/motion.json")
"$build/bin/vedet-run" --model "$work/syn_images.vdet" --images-dir "$img/full" "${past_run[@]}" --threads 1 \
  --out "$work/vedet_run_images.json" >/dev/null 2>&1
/usr/bin/python3 - "$work/vedet_run_images.json" > "$work/want_images.txt" <<'PY'
import json, sys
import numpy as np
f32 = lambda v: "%.9g" % np.float32(v)
for d in json.load(open(sys.argv[1]))["detections"]:
    vals = [d["score"]] + d["center"] + d["size"] + [d["yaw"]] + d["velocity"]
    print(d["label"], " ".join(f32(v) for v in vals))
PY
read -r -a image_args < "$img/full/args.txt"
"$work/c_consumer/detect" "$work/syn_images.vdet" --images "${image_args[@]}" > "$work/detect_images.txt"
n=$(wc -l < "$work/want_images.txt")
[ "$n" -gt 0 ] || { echo "FAIL: vedet-run found no detections in the camera images"; exit 1; }
cmp "$work/want_images.txt" "$work/detect_images.txt" ||
  { echo "FAIL: detect --images differs from vedet-run --images"; diff "$work/want_images.txt" "$work/detect_images.txt" | head; exit 1; }
echo "detect --images (raw BGR at the original size, C API): the same $n detections as vedet-run --model --images"
