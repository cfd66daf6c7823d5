#!/usr/bin/env bash
# librpf exports the C API and nothing else, under the ABI's soname, and needs none of the
# training-side libraries (HDF5, FLANN, OpenMesh, LZ4). Usage: check_exports.sh LIBRPF ABI
set -euo pipefail
lib=$1 abi=$2
bad=$(nm -D --defined-only "$lib" | awk '{print $3}' | grep -v '^rpf_' || true)
if [ -n "$bad" ]; then
  echo "FAIL: $lib exports symbols outside rpf_*:"; echo "$bad" | head -20; exit 1
fi
n=$(nm -D --defined-only "$lib" | awk '{print $3}' | grep -c '^rpf_')
[ "$n" -ge 30 ] || { echo "FAIL: only $n rpf_* symbols exported"; exit 1; }
soname=$(readelf -d "$lib" | sed -n 's/.*Library soname: \[\(.*\)\]/\1/p')
[ "$soname" = "librpf.so.$abi" ] || { echo "FAIL: soname '$soname', expected librpf.so.$abi"; exit 1; }
if readelf -d "$lib" | grep NEEDED | grep -Ei 'hdf5|flann|openmesh|lz4'; then
  echo "FAIL: $lib needs a training-side library (above)"; exit 1
fi
echo "OK: $n rpf_* symbols, soname $soname, NEEDED: $(readelf -d "$lib" | sed -n 's/.*NEEDED.*\[\(.*\)\]/\1/p' | tr '\n' ' ')"
