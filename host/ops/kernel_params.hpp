// Kernel parameters per device: a small table keyed by what OpenCL reports about the device
// (type, vendor, native float vector width, global memory cache size, compute units), then
// the parameters that `rpf-bench gemm --tune` / `rpf-bench attention --tune` measured on this
// device and stored beside the program cache (tuned-<device key>.txt, one "name value" line
// each; a tuned set is checked against the reference before it is stored). The GEMM and
// attention wrappers read their parameters here; RPF_GEMM_* / RPF_ATTN_* knobs still override.
#pragma once
#include <cstdint>
#include <map>
#include <string>

#include "host/device.hpp"

namespace rpf::ops {

struct DeviceTraits {
    bool cpu = false, gpu = false;
    std::string vendor;
    int native_float = 0;      // CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT
    uint64_t cache_bytes = 0;  // CL_DEVICE_GLOBAL_MEM_CACHE_SIZE (the last level on PoCL)
    int compute_units = 0;
};

struct KernelParams {
    std::string row;  // the table row that matched, e.g. "cpu-w16"; "+tuned" when a file applied
    // GEMM, CPU kernel: register block MR x (NV*VW), K chunks of at most kc (one launch up to
    // kc_single), N chunks so that a launch's B slice is about slice_bytes.
    int gemm_vw = 8, gemm_mr = 6, gemm_nv = 2;
    int64_t gemm_kc = 512, gemm_kc_single = 768, gemm_slice_bytes = int64_t(2) << 20;
    // Attention, CPU kernels: lane blocks per broadcast (qv), and per head dim (key: D) the
    // query / key blocks per work-item when tuned (0: the per-D rule in attention.cpp).
    int attn_qv = 1;
    std::map<int, int> attn_nqb, attn_nkb;
};

DeviceTraits device_traits(const Device& dev);  // cached per device id
// The table row for `dev`, then its tuned file (if any). Cached per device id; thread-safe.
const KernelParams& kernel_params(const Device& dev);
// Replaces the parameters of `dev` for this process (the tuners try candidates with it).
void set_kernel_params(const Device& dev, const KernelParams& p);
// The table row alone (no tuned file), and the tuned file's path for `dev` ("" when the program
// cache is off).
KernelParams table_params(const DeviceTraits& t);
std::string tuned_params_path(const Device& dev);
// Writes the fields that differ from the table row to the tuned file (atomically); returns the
// path, "" when there is nowhere to write.
std::string store_tuned_params(const Device& dev, const KernelParams& p);

}  // namespace rpf::ops
