#!/usr/bin/env bash
# Installs every Debian package vedet-rt needs to build, test and cross-build.
# Idempotent: does nothing (and prints nothing) when everything is present.
set -euo pipefail

PKGS=(
  # build
  build-essential cmake ninja-build pkg-config git
  # libraries (found with find_package)
  libeigen3-dev libopencv-dev flatbuffers-compiler libflatbuffers-dev
  libgtest-dev libgmock-dev libbenchmark-dev nlohmann-json3-dev
  libzip-dev zipcmp zipmerge ziptool
  # fuzzing: clang, and libFuzzer with the sanitizer runtimes (libclang-rt-dev, which clang's
  # packages only recommend: --no-install-recommends would skip it)
  clang libclang-rt-dev
  # the Python module (pybind11, for Debian's Python)
  pybind11-dev python3-pybind11 python3-dev
  # PyTorch reference (run with /usr/bin/python3)
  python3 python3-torch python3-numpy libopenblas0-openmp
  # the synthetic model's scene generator (camera images) and training
  python3-opencv python3-scipy
  # the released test pipeline's resize (PIL, bicubic), the reference of vedet-rt's
  python3-pil
  # ARM cross build and emulation
  g++-aarch64-linux-gnu qemu-user
)

missing=()
for p in "${PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0

SUDO=""
[ "$(id -u)" -ne 0 ] && SUDO="sudo"
echo "setup: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq >/dev/null
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
