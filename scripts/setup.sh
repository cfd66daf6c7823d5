#!/usr/bin/env bash
# Installs every Debian package rpf-cl needs (as root, Debian 12) and builds into build/ (Release).
set -euo pipefail
cd "$(dirname "$0")/.."
PKGS=(build-essential cmake pkg-config git
      pocl-opencl-icd ocl-icd-opencl-dev opencl-headers opencl-clhpp-headers clinfo
      libeigen3-dev libopenmesh-dev libflann-dev liblz4-dev libhdf5-dev nlohmann-json3-dev
      doctest-dev libopenblas-dev libblis-dev libcli11-dev zlib1g-dev libpng-dev python3-numpy)
missing=()
for p in "${PKGS[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
# ccache, where installed, makes rebuilds of unchanged files cheap (not required)
launcher=(); command -v ccache >/dev/null 2>&1 && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release "${launcher[@]}"
cmake --build build -j"$(nproc)"
