#!/usr/bin/env bash
# Installs the build tree into a scratch prefix, builds tests/install/consumer against it with
# find_package(vedet), and runs it on a shipped configuration and rig.
set -euo pipefail
build=$1 src=$2 work=$3
rm -rf "$work"
cmake --install "$build" --prefix "$work/prefix" >/dev/null
cmake -S "$src/tests/install/consumer" -B "$work/consumer" -G Ninja \
  -DCMAKE_PREFIX_PATH="$work/prefix" >/dev/null
cmake --build "$work/consumer" >/dev/null
out=$("$work/consumer/consumer" "$src/models/vedet_v299_1600x640_2frame.json" \
  "$src/models/rigs/nuscenes-scene0061.json")
echo "$out"
[ "$out" = "vedet_v299_1600x640_2frame: 6 cameras, 40x100 features" ]
