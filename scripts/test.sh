#!/usr/bin/env bash
# The test command: installs what is missing, builds, runs every test (host), then the
# sanitizer builds (ASan+UBSan with the fuzz targets, ThreadSanitizer: scripts/test_sanitizers.sh),
# then cross-builds for aarch64 and runs the unit tests under qemu. Each part prints its time.
#   scripts/test.sh            everything
#   VEDET_SKIP_ARM=1 scripts/test.sh          no aarch64 part
#   VEDET_SKIP_SANITIZERS=1 scripts/test.sh   no sanitizer part
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh
bash scripts/build.sh
t_build=$(date +%s)
echo "== host tests"
(cd build && ctest --output-on-failure --timeout 1500 -j 2)
t_host=$(date +%s)
echo "== host: set-up and build $((t_build - start)) s, tests $((t_host - t_build)) s"
if [ "${VEDET_SKIP_SANITIZERS:-0}" != 1 ]; then
  echo "== sanitizers"
  bash scripts/test_sanitizers.sh
fi
t_san=$(date +%s)
if [ "${VEDET_SKIP_ARM:-0}" != 1 ]; then
  echo "== aarch64 cross build and tests under qemu"
  bash scripts/setup_arm64.sh
  cmake -S . -B build-aarch64 -G Ninja -DCMAKE_BUILD_TYPE=Release -DVEDET_WERROR=ON \
    -DCMAKE_TOOLCHAIN_FILE=targets/aarch64-linux-gnu.cmake >/dev/null
  cmake --build build-aarch64 --parallel "$(nproc)"
  (cd build-aarch64 && ctest --output-on-failure --timeout 1500 -j 2)
  # The aarch64 float path against the PyTorch reference under qemu: the small 2-frame case
  # and the R50 configuration's widths (256 channels, 8 heads, 2048 FFN, PE MLP 1920, box MLP
  # 512) with 2 layers and 300 queries on the small rig (960 cells, one padded column). The
  # full-size cases run on the host; under emulation the R50 rig's 9,504 tokens took 13 minutes
  # of the test command, and the 6 layers and 900 queries of the R50 configuration 270 s on the
  # small rig (56 s with 2 and 300: the layers and queries repeat the same kernel calls).
  # Every aarch64 binary runs through targets/qemu-aarch64-run (sysroot and glibc pinned).
  qemu_run=targets/qemu-aarch64-run
  qrun=build-aarch64/vedet-run-qemu
  printf '#!/bin/sh\nexec %s %s "$@"\n' "$PWD/$qemu_run" "$PWD/build-aarch64/bin/vedet-run" > "$qrun"
  chmod +x "$qrun"
  /usr/bin/python3 tests/e2e/parity.py --vedet-run "$qrun" --work build-aarch64/e2e/tiny \
    --config models/vedet_tiny_test.json --rig models/rigs/nuscenes-scene0061-small.json \
    --seed 1 --dtype fp16
  /usr/bin/python3 tests/e2e/parity.py --vedet-run "$qrun" --work build-aarch64/e2e/r50_widths \
    --config tests/e2e/configs/r50_widths_2layer.json \
    --rig models/rigs/nuscenes-scene0061-small.json --seed 7 --dtype fp16
  # The int8 path is integer-only from the quantised features to the head accumulators: the
  # aarch64 build must give the x86 build's dumps and detections byte for byte (the tiny models
  # converted by the host tests: every int16 group and smoothing, and the converter's defaults).
  for model in tiny tiny_defaults; do
    int8_args=(--model build/int8/$model.vdet --features build/int8/case/features.npy
      --prev-features build/int8/case/prev_features.npy --motion build/int8/case/motion.json)
    build/bin/vedet-run "${int8_args[@]}" --out build-aarch64/e2e/int8_x86.json \
      --dump build-aarch64/e2e/int8_x86 > /dev/null
    "$qrun" "${int8_args[@]}" --out build-aarch64/e2e/int8_arm.json \
      --dump build-aarch64/e2e/int8_arm > /dev/null
    cmp build-aarch64/e2e/int8_x86.json build-aarch64/e2e/int8_arm.json
    for f in key_pos query_pos layer_out head_cls head_box; do
      cmp "build-aarch64/e2e/int8_x86/$f.npy" "build-aarch64/e2e/int8_arm/$f.npy"
    done
    echo "int8 $model model: aarch64 dumps and detections equal the x86 ones byte for byte"
  done
  # A C program cross-built against the installed aarch64 package (libvedet.so through
  # find_package(vedet COMPONENTS runtime); the toolchain file sets CMAKE_PREFIX_PATH, hence
  # vedet_DIR), run under qemu (libvedet.so found through the build RPATH) on the inputs that
  # install.find_package prepared: the x86 build's detections.
  rm -rf build-aarch64/install_test
  cmake --install build-aarch64 --prefix build-aarch64/install_test/prefix >/dev/null
  cmake -S tests/install/c_consumer -B build-aarch64/install_test/c_consumer -G Ninja \
    -DCMAKE_TOOLCHAIN_FILE="$PWD/targets/aarch64-linux-gnu.cmake" \
    -Dvedet_DIR="$PWD/build-aarch64/install_test/prefix/lib/cmake/vedet" >/dev/null
  cmake --build build-aarch64/install_test/c_consumer >/dev/null
  w=build/install_test
  $qemu_run build-aarch64/install_test/c_consumer/detect build/int8/tiny.vdet $w/features.f32 \
    $w/prev_features.f32 $w/past.txt 0.5 > build-aarch64/install_test/detect.txt
  cmp $w/want.txt build-aarch64/install_test/detect.txt
  echo "aarch64 C program on libvedet.so: the x86 build's $(wc -l < $w/want.txt) detections"
  # From camera images (the synthetic model with its int8 backbone and neck; raw BGR at the
  # rig's original size, so the session's resize runs too): the x86 build's detections byte for
  # byte, on the i8mm / dotprod core and on the NEON-only one.
  read -r -a image_args < $w/images/full/args.txt
  for cpu in max cortex-a53; do
    QEMU_CPU=$cpu $qemu_run build-aarch64/install_test/c_consumer/detect $w/syn_images.vdet \
      --images "${image_args[@]}" > build-aarch64/install_test/detect_images.txt
    cmp $w/want_images.txt build-aarch64/install_test/detect_images.txt
  done
  echo "aarch64 C program from camera images (max, cortex-a53): the x86 build's $(wc -l < $w/want_images.txt) detections"
  # Every ARM backend each emulated core runs, at 1 and 2 threads, against the scalar kernels.
  for cpu in max cortex-a76 cortex-a53; do
    for model in tiny.vdet tiny_defaults.vdet; do
      QEMU_CPU=$cpu /usr/bin/python3 tests/int8/backends_identical.py --vedet-run build-aarch64/bin/vedet-run \
        --work build/int8 --model $model \
        --emulator "$qemu_run"
    done
  done
  # The same binary on three emulated cores: the run-time detection must see exactly what each
  # core has (qemu's default core is "max": dotprod and i8mm).
  for spec in "max:neon dotprod i8mm" "cortex-a76:neon dotprod" "cortex-a53:neon"; do
    cpu=${spec%%:*}
    QEMU_CPU=$cpu VEDET_EXPECT_CPU=${spec#*:} $qemu_run build-aarch64/bin/vedet_unit_tests \
      --gtest_filter='CpuFeatures.*:Geometry*:Decode*:FloatKernels.*:PositionalEncoding.*' \
      --gtest_brief=1
    # The ARM int8 kernels against the scalar ones on this core (a backend it lacks is skipped).
    QEMU_CPU=$cpu $qemu_run build-aarch64/bin/vedet_kernels_arm_tests --gtest_brief=1
  done
fi
t_end=$(date +%s)
echo "== all tests passed in $((t_end - start)) s (host $((t_host - start)) s, sanitizers $((t_san - t_host)) s, aarch64 $((t_end - t_san)) s)"
