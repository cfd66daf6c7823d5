#!/usr/bin/env bash
# Tiny build line for the attention kernel lab (not part of the main CMake build).
set -euo pipefail
cd "$(dirname "$0")"
g++ -O2 -std=c++17 -Wall -Wextra -o "${OUT_BIN:-/tmp/attn_lab}" lab.cpp \
    $(pkg-config --cflags --libs openblas) -lOpenCL -lpthread
