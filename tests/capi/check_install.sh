#!/usr/bin/env bash
# `cmake --install` into a temporary prefix, then use what it installed as a user would: a C
# program built through find_package(rpf CONFIG) and through pkg-config, the installed CLI (its
# rpath and the shipped model under share/rpf), and the Python package without RPF_LIBRARY.
# Usage: check_install.sh BUILD_DIR SOURCE_DIR [PYTHON3 with numpy]
set -euo pipefail
build=$1 src=$2 py=${3:-}
P=$(mktemp -d "${TMPDIR:-/tmp}/rpf-install.XXXXXX")
trap 'rm -rf "$P"' EXIT
unset RPF_LIBRARY RPF_WEIGHTS_DIR
cmake --install "$build" --prefix "$P" > "$P.log" 2>&1 || { cat "$P.log"; exit 1; }
rm -f "$P.log"
for f in bin/rpf include/rpf/rpf.h include/rpf/rpf.hpp share/rpf/cylinders-small.safetensors \
         lib/python3/dist-packages/rpfcl/__init__.py lib/python3/dist-packages/rpfcl/_install.py; do
  [ -e "$P/$f" ] || { echo "FAIL: $f not installed"; exit 1; }
done
libdir=$(dirname "$(ls "$P"/lib*/librpf.so.* "$P"/lib*/*/librpf.so.* 2>/dev/null | head -1)")
[ -d "$libdir" ] || { echo "FAIL: no librpf.so.* under $P/lib*"; exit 1; }
[ -f "$libdir/cmake/rpf/rpfConfig.cmake" ] || { echo "FAIL: no cmake/rpf/rpfConfig.cmake in $libdir"; exit 1; }
[ -f "$libdir/pkgconfig/rpf.pc" ] || { echo "FAIL: no pkgconfig/rpf.pc in $libdir"; exit 1; }
# the installed tree must not point back into the build tree
if grep -rl "$(cd "$build" && pwd)" "$P" --include='*.pc' --include='*.cmake' --include='*.py'; then
  echo "FAIL: installed files name the build tree"; exit 1
fi
# 1. CMake package
cmake -S "$src/tests/capi/consumer" -B "$P/b1" -DCMAKE_PREFIX_PATH="$P" -DCMAKE_BUILD_TYPE=Release > "$P/b1.log" 2>&1 \
  && cmake --build "$P/b1" > "$P/b1b.log" 2>&1 || { cat "$P"/b1*.log; exit 1; }
"$P/b1/consumer"
# 2. pkg-config, moved prefix: relocate the whole tree to check the .pc file is relocatable
Q="$P/relocated"; mkdir "$Q"; cp -a "$P/bin" "$P/include" "$P/share" "$Q/"; cp -a "$P"/lib* "$Q/"
PKG_CONFIG_PATH="$(echo "$Q"/lib*/pkgconfig "$Q"/lib*/*/pkgconfig | tr ' ' ':')" \
  sh -c 'cc -std=c99 -o "$1/consumer_pc" "$2/tests/capi/consumer/consumer.c" $(pkg-config --cflags --libs rpf) -lm -Wl,-rpath,$(pkg-config --variable=libdir rpf)' _ "$P" "$src"
"$P/consumer_pc"
# 3. the installed CLI: rpath relative to itself, default model from share/rpf
printf 'ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n' > "$P/a.ply"
printf 'ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n2 0 0\n3 0 0\n2 1 0\n2 0 1\n3 0 1 2\n3 0 1 3\n' > "$P/b.ply"
env -u LD_LIBRARY_PATH "$Q/bin/rpf" assemble "$P/a.ply" "$P/b.ply" --out "$P/asm" --steps 2 --no-preview
[ -f "$P/asm/poses.json" ] || { echo "FAIL: installed rpf wrote no poses.json"; exit 1; }
# 4. Python, finding librpf relative to the package
if [ -n "$py" ]; then
  PYTHONPATH="$Q/lib/python3/dist-packages" "$py" -c '
import rpfcl, numpy as np
m = rpfcl.Model()
a = np.random.default_rng(0).normal(size=(100, 3)).astype(np.float32)
r = m.assemble([a, a + 3], steps=2)
assert r.poses.shape == (1, 2, 4, 4), r.poses.shape
print("python:", rpfcl.version(), r)'
fi
echo "OK: installed into a temporary prefix and used through find_package, pkg-config, bin/rpf and rpfcl"
