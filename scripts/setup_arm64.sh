#!/usr/bin/env bash
# The arm64 multiarch libraries the aarch64 cross build links (libzip, GoogleTest, Google
# Benchmark for the board's vedet-bench). Eigen and
# nlohmann-json are header-only and come from the host packages. Idempotent and quiet.
set -euo pipefail
PKGS=(libzip-dev:arm64 libgtest-dev:arm64 libbenchmark-dev:arm64)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
echo "setup: installing ${missing[*]}" >&2
dpkg --print-foreign-architectures | grep -qx arm64 || $SUDO dpkg --add-architecture arm64
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
