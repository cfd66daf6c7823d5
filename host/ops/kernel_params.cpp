// The per-device kernel parameter table and the tuned files beside the program cache.
//
// Rows (first match wins):
//   gpu          GEMM and attention take their GPU kernels (local-memory tiles); the CPU fields
//                below are only used when a CPU variant is forced.
//   cpu-w16      native float width >= 16 (AVX-512: 32 vector registers): GEMM 12 x 32 float16
//                block, attention qv 2 (two float16 lane blocks share every broadcast).
//   cpu-w8       native width 8 (AVX2: 16 registers): GEMM 6 x 16 float8, attention qv 1.
//   cpu-narrow   anything else: the w8 row (PoCL widens float8 to the ISA it has).
// K and N chunks: kc 512 (one launch up to 768) and a 2 MiB B slice per launch, halved where
// the device reports a last-level cache under 8 MiB (a launch's A and B slices must stay in it).
#include "host/ops/kernel_params.hpp"

#include <unistd.h>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <sstream>

#include "host/program_cache.hpp"

namespace rpf::ops {

namespace {
std::mutex g_mu;
std::map<cl_device_id, DeviceTraits> g_traits;
std::map<cl_device_id, KernelParams> g_params;

DeviceTraits query_traits(const Device& dev) {
    DeviceTraits t;
    const DeviceInfo& d = dev.info();
    t.cpu = d.is_cpu;
    t.gpu = d.is_gpu;
    t.vendor = d.vendor;
    t.compute_units = static_cast<int>(d.compute_units);
    cl_uint w = 0;
    if (clGetDeviceInfo(d.device_id, CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT, sizeof w, &w, nullptr) ==
        CL_SUCCESS)
        t.native_float = static_cast<int>(w);
    cl_ulong c = 0;
    if (clGetDeviceInfo(d.device_id, CL_DEVICE_GLOBAL_MEM_CACHE_SIZE, sizeof c, &c, nullptr) ==
        CL_SUCCESS)
        t.cache_bytes = c;
    return t;
}

// "name value" lines: gemm.kc 384, attn.qv 2, attn.nqb.64 8, ...
void apply_line(KernelParams& p, const std::string& name, int64_t v) {
    if (name == "gemm.kc") p.gemm_kc = v;
    else if (name == "gemm.kc_single") p.gemm_kc_single = v;
    else if (name == "gemm.slice_bytes") p.gemm_slice_bytes = v;
    else if (name == "attn.qv") p.attn_qv = static_cast<int>(v);
    else if (name.rfind("attn.nqb.", 0) == 0) p.attn_nqb[std::atoi(name.c_str() + 9)] = int(v);
    else if (name.rfind("attn.nkb.", 0) == 0) p.attn_nkb[std::atoi(name.c_str() + 9)] = int(v);
}

bool valid(const KernelParams& p) {
    auto ok_map = [](const std::map<int, int>& m) {
        for (auto& [d, v] : m)
            if (d < 1 || v < 1 || v > 64) return false;
        return true;
    };
    return p.gemm_kc >= 16 && p.gemm_kc_single >= p.gemm_kc && p.gemm_slice_bytes >= 4096 &&
           (p.attn_qv == 1 || p.attn_qv == 2) && ok_map(p.attn_nqb) && ok_map(p.attn_nkb);
}
}  // namespace

KernelParams table_params(const DeviceTraits& t) {
    KernelParams p;
    if (t.gpu) {
        p.row = "gpu";
    } else if (t.native_float >= 16) {
        p.row = "cpu-w16";
        p.gemm_vw = 16, p.gemm_mr = 12, p.gemm_nv = 2;
        p.attn_qv = 2;
    } else {
        p.row = t.native_float == 8 ? "cpu-w8" : "cpu-narrow";
    }
    if (t.cache_bytes > 0 && t.cache_bytes < (uint64_t(8) << 20)) p.gemm_slice_bytes >>= 1;
    return p;
}

DeviceTraits device_traits(const Device& dev) {
    std::lock_guard<std::mutex> lock(g_mu);
    auto it = g_traits.find(dev.info().device_id);
    if (it == g_traits.end()) it = g_traits.emplace(dev.info().device_id, query_traits(dev)).first;
    return it->second;
}

std::string tuned_params_path(const Device& dev) {
    ProgramCache cache;
    if (!cache.enabled()) return "";
    const DeviceInfo& d = dev.info();
    return cache.dir() + "/tuned-" +
           ProgramCache::device_key(d.name, d.driver_version, d.platform_version) + ".txt";
}

const KernelParams& kernel_params(const Device& dev) {
    const DeviceTraits t = device_traits(dev);
    std::lock_guard<std::mutex> lock(g_mu);
    auto it = g_params.find(dev.info().device_id);
    if (it != g_params.end()) return it->second;
    KernelParams p = table_params(t);
    const std::string path = tuned_params_path(dev);
    if (!path.empty()) {
        std::ifstream in(path);
        KernelParams q = p;
        std::string name;
        int64_t v = 0;
        bool any = false;
        while (in >> name >> v) apply_line(q, name, v), any = true;
        if (any && valid(q)) {  // a damaged file is ignored: the table row stays
            q.row += "+tuned";
            p = q;
        }
    }
    return g_params.emplace(dev.info().device_id, p).first->second;
}

void set_kernel_params(const Device& dev, const KernelParams& p) {
    std::lock_guard<std::mutex> lock(g_mu);
    g_params[dev.info().device_id] = p;
}

std::string store_tuned_params(const Device& dev, const KernelParams& p) {
    const std::string path = tuned_params_path(dev);
    if (path.empty()) return "";
    const KernelParams t = table_params(device_traits(dev));
    std::ostringstream os;
    if (p.gemm_kc != t.gemm_kc) os << "gemm.kc " << p.gemm_kc << "\n";
    if (p.gemm_kc_single != t.gemm_kc_single) os << "gemm.kc_single " << p.gemm_kc_single << "\n";
    if (p.gemm_slice_bytes != t.gemm_slice_bytes)
        os << "gemm.slice_bytes " << p.gemm_slice_bytes << "\n";
    if (p.attn_qv != t.attn_qv) os << "attn.qv " << p.attn_qv << "\n";
    for (auto& [d, v] : p.attn_nqb) os << "attn.nqb." << d << " " << v << "\n";
    for (auto& [d, v] : p.attn_nkb) os << "attn.nkb." << d << " " << v << "\n";
    const std::string tmp = path + ".tmp." + std::to_string(::getpid());
    {
        std::ofstream out(tmp, std::ios::trunc);
        if (!out) return "";
        out << os.str();
        if (!out.flush()) {
            std::remove(tmp.c_str());
            return "";
        }
    }
    if (std::rename(tmp.c_str(), path.c_str()) != 0) {
        std::remove(tmp.c_str());
        return "";
    }
    return path;
}

}  // namespace rpf::ops
