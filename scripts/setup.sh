#!/usr/bin/env bash
# Installs every Debian package rpf-cl needs (as root, Debian 12) and builds into build/ (Release).
set -euo pipefail
cd "$(dirname "$0")/.."
PKGS=(build-essential cmake pkg-config git
      pocl-opencl-icd ocl-icd-opencl-dev opencl-headers opencl-clhpp-headers clinfo
      libeigen3-dev libopenmesh-dev libflann-dev liblz4-dev libhdf5-dev nlohmann-json3-dev
      doctest-dev libopenblas-dev libcli11-dev zlib1g-dev libpng-dev python3-numpy)
missing=()
for p in "${PKGS[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j"$(nproc)"
