#!/usr/bin/env bash
# Configures and builds the host (x86-64 or native) tree into build/ (Release).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DVEDET_WERROR=ON >/dev/null
cmake --build build --parallel "$(nproc)"
