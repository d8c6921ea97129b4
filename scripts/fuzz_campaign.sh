#!/usr/bin/env bash
# A fuzzing campaign: each fuzz target of the sanitizer build (scripts/test_sanitizers.sh builds
# build-asan) for SECONDS, one after another, nice'd. The corpus each target grows is kept in
# build-asan/fuzz_campaign/<target>/corpus, so a later campaign resumes from it; the log of each
# run (libFuzzer's final stats: executions, coverage) is
# build-asan/fuzz_campaign/<target>.<UTC start time>.log (one per campaign, so the time a target
# has had adds up across campaigns), crashing inputs go to build-asan/fuzz_campaign/<target>/artifacts.
#   scripts/fuzz_campaign.sh SECONDS [TARGET...]     (default: every target)
# Targets: npy config rig motion eval_json manifest nuscenes_tables safetensors torch_zip
#          torch_pickle model_loader camera_image
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:?usage: fuzz_campaign.sh SECONDS [TARGET...]}
shift
targets=("$@")
[ ${#targets[@]} -eq 0 ] && targets=(npy config rig motion eval_json manifest nuscenes_tables safetensors torch_zip
  torch_pickle model_loader camera_image)
root=build-asan/fuzz_campaign
mkdir -p "$root"
export ASAN_OPTIONS=abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1
for t in "${targets[@]}"; do
  bin=build-asan/bin/vedet_fuzz_$t
  [ -x "$bin" ] || { echo "fuzz_campaign: $bin missing: run scripts/test_sanitizers.sh first" >&2; exit 1; }
  extra=()
  # model_loader: inputs up to 2 MiB, so that the 1.7 MB seed with an image network is fuzzed
  # whole (libFuzzer's default -max_len is the largest seed, capped at 1 MB).
  [ "$t" = model_loader ] && extra=(-max_len=2097152 -- build-asan/int8/fuzz_seeds)
  stamp=$(date -u +%FT%TZ)
  log=$root/$t.$stamp.log
  echo "== $t: $secs s ($stamp)"
  rc=0
  VEDET_FUZZ_KEEP_CORPUS=1 nice -n 19 bash tests/fuzz/run_fuzz.sh "$bin" "$t" "$root/$t" \
    -max_total_time="$secs" "${extra[@]}" > "$log" 2>&1 || rc=$?
  # libFuzzer exits 72 when interrupted (SIGINT): the corpus is kept, nothing was found.
  if [ "$rc" = 72 ]; then echo "$t: interrupted (see $log)"
  elif [ "$rc" != 0 ]; then echo "$t: FINDING (see $log)"; fi
  { grep -a -E "^stat::|Done [0-9]+ runs" "$log" || true; } | tail -4
done
