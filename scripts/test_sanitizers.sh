#!/usr/bin/env bash
# The sanitizer part of the test command (scripts/test.sh runs it after the host tests, whose
# int8 fixture it reuses for ThreadSanitizer):
#  1. build-asan: clang with AddressSanitizer and UBSan (every object also instrumented for
#     libFuzzer); the unit, quant, checkpoint, int8, evaluation and tool tests, and every fuzz
#     target of tests/fuzz for a fixed number of runs after its regression inputs.
# Both builds have the scalar int8 and generic float kernels only (VEDET_SIMD_KERNELS=OFF): the
# SIMD ones are checked byte for byte against those by the ordinary builds' kernel tests.
#  2. build-tsan: clang with ThreadSanitizer; only the runtime, and one binary with the thread
#     pool's tests and several sessions of one model on different threads
#     (tests/int8/test_concurrent_sessions.cc, on the host tests' tiny model).
# Each part prints how long it took.
#   scripts/test_sanitizers.sh            both
#   VEDET_SANITIZERS=asan|tsan scripts/test_sanitizers.sh   one of them
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
which=${VEDET_SANITIZERS:-asan,tsan}
jobs=$(nproc)
# halt_on_error: the first report fails the test. LeakSanitizer is on (the default of ASan).
export ASAN_OPTIONS=abort_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1
export UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
export TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1
# -O1 with assertions on: the usual sanitizer build, and twice as quick to compile as -O2.
clang_args=(-G Ninja -DCMAKE_BUILD_TYPE=Sanitize -DCMAKE_C_FLAGS_SANITIZE="-O1 -g"
  -DCMAKE_CXX_FLAGS_SANITIZE="-O1 -g" -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++
  -DVEDET_BUILD_BENCH=OFF -DVEDET_SIMD_KERNELS=OFF)

if [[ $which == *asan* ]]; then
  t0=$(date +%s)
  cmake -S . -B build-asan "${clang_args[@]}" -DVEDET_SANITIZE=address,undefined -DVEDET_FUZZ=ON >/dev/null
  cmake --build build-asan --parallel "$jobs"
  t1=$(date +%s)
  # The tests that stay quick under the sanitizers: everything but the PyTorch parity and
  # drift cases, the trained-model evaluation, the pictures, camera images in (the image
  # backbones' PyTorch parity: minutes of convolutions on the generic kernels), the install test
  # and the command-line conventions (the ordinary build runs those), the released model's attention shapes and the loader's whole-model
  # corruption sweep that decodes every corrupted model (fuzz.model_loader_sweep loads the same
  # corruptions under the sanitizers).
  (cd build-asan && ctest --output-on-failure --timeout 1200 -j "$jobs" \
    -E '^(parity|drift|synthetic|install|picture|cli|images)\.|ReleasedShapes|CorruptedBytesAreRefusedOrHarmless')
  t2=$(date +%s)
  echo "== sanitizers: ASan+UBSan build $((t1 - t0)) s, tests and fuzzing $((t2 - t1)) s"
fi

if [[ $which == *tsan* ]]; then
  model=build/int8/tiny.vdet
  if [ ! -f "$model" ]; then
    echo "test_sanitizers: $model is missing: run the host tests first (scripts/test.sh)" >&2
    exit 1
  fi
  t0=$(date +%s)
  cmake -S . -B build-tsan "${clang_args[@]}" -DVEDET_SANITIZE=thread >/dev/null
  # Only the runtime and one test binary: the sessions test and the thread pool's tests.
  cmake --build build-tsan --parallel "$jobs" --target vedet_int8_concurrency_tests
  t1=$(date +%s)
  VEDET_INT8_MODEL=$model build-tsan/bin/vedet_int8_concurrency_tests --gtest_brief=1
  t2=$(date +%s)
  echo "== sanitizers: ThreadSanitizer build $((t1 - t0)) s, tests $((t2 - t1)) s"
fi
