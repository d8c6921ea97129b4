#!/usr/bin/env bash
# Runs one libFuzzer target of tests/fuzz: first every committed regression input (each must
# pass), then fuzzing from the committed seeds into a fresh corpus in the build tree.
#   run_fuzz.sh BINARY NAME WORKDIR [libFuzzer flags...] [-- extra seed dirs...]
# The test command passes a fixed -runs and starts from an empty WORKDIR/corpus;
# scripts/fuzz_campaign.sh a -max_total_time and VEDET_FUZZ_KEEP_CORPUS=1, so a campaign resumes
# from the corpus it grew. Crashing inputs land in WORKDIR/artifacts.
set -euo pipefail
bin=$1 name=$2 work=$3
shift 3
here=$(cd "$(dirname "$0")" && pwd)
flags=() extra=()
while [ $# -gt 0 ]; do
  if [ "$1" = "--" ]; then shift; extra=("$@"); break; fi
  flags+=("$1"); shift
done
regressions=$here/regressions/$name
if [ -d "$regressions" ] && [ -n "$(ls -A "$regressions")" ]; then
  "$bin" "$regressions"/*
  echo "$name: $(ls "$regressions" | wc -l) regression input(s) pass"
fi
dict=()
case $name in
  config|rig|motion|eval_json|manifest|nuscenes_tables) dict=(-dict="$here/dict/json.dict") ;;
  npy|safetensors|torch_zip) dict=(-dict="$here/dict/$name.dict") ;;
  torch_pickle) dict=(-dict="$here/dict/torch_zip.dict") ;;
esac
[ "${VEDET_FUZZ_KEEP_CORPUS:-0}" = 1 ] || rm -rf "$work/corpus"
mkdir -p "$work/corpus" "$work/artifacts"
seeds=()
[ -d "$here/corpus/$name" ] && seeds=("$here/corpus/$name")
exec "$bin" "${dict[@]}" -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 \
  -artifact_prefix="$work/artifacts/" "${flags[@]}" "$work/corpus" "${seeds[@]}" "${extra[@]}"
