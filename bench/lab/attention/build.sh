#!/usr/bin/env bash
# Tiny build line for the attention kernel lab (not part of the main CMake build).
# Output: bench/lab/attention/build/attn_lab (ignored by git), or $OUT_BIN.
set -euo pipefail
cd "$(dirname "$0")"
out="${OUT_BIN:-build/attn_lab}"
mkdir -p "$(dirname "$out")"
g++ -O2 -std=c++17 -Wall -Wextra -o "$out" lab.cpp \
    $(pkg-config --cflags --libs openblas) -lOpenCL -lpthread
