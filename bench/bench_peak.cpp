// Machine ceilings (see bench_peak.hpp): OpenCL kernels of cl_kernels/peak.cl and the same
// loops in C++ with GCC vector types, compiled for AVX-512, AVX2+FMA and SSE2 and picked at run
// time (the rest of the build targets generic x86-64). Each figure is the best of a few runs
// of ~0.2 s; "all" runs one copy per hardware thread at once.
#include "bench/bench_peak.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/error.hpp"
#include "host/tensor.hpp"

namespace rpf::bench {

namespace {

constexpr int kChains = 16;  // as NCHAIN in peak.cl
constexpr int kKc = 128;     // GEMM panel depth: (12 + 32) * 128 floats = 22 KiB, in L1

// One set of C++ loops per ISA: fma_<isa>(iters) runs kChains chains of x = x * a + b over
// W-lane vectors; gemm_<isa> the MR x (2W) micro-kernel over packed kc-deep panels.
#define RPF_PEAK_LOOPS(ISA, TARGET, W, MR)                                                    \
    typedef float v_##ISA __attribute__((vector_size((W)*4)));                                \
    __attribute__((target(TARGET))) float fma_##ISA(long iters) {                             \
        v_##ISA x[kChains];                                                                   \
        const v_##ISA z = {}, a = z + 0.9999f, b = z + 1e-4f;                                 \
        for (int c = 0; c < kChains; ++c) x[c] = z + 0.001f * c;                              \
        for (long i = 0; i < iters; ++i) {                                                    \
            _Pragma("GCC unroll 16") for (int c = 0; c < kChains; ++c) x[c] = x[c] * a + b;   \
        }                                                                                     \
        v_##ISA s = z;                                                                        \
        for (int c = 0; c < kChains; ++c) s += x[c];                                          \
        float r = 0;                                                                          \
        for (int l = 0; l < (W); ++l) r += s[l];                                              \
        return r;                                                                             \
    }                                                                                         \
    __attribute__((target(TARGET))) void gemm_##ISA(const float* A, const float* B, float* C, \
                                                    long reps) {                              \
        v_##ISA c[MR][2];                                                                     \
        const v_##ISA z = {};                                                                 \
        for (int r = 0; r < (MR); ++r) c[r][0] = c[r][1] = z;                                 \
        for (long rep = 0; rep < reps; ++rep) {                                               \
            for (int k = 0; k < kKc; ++k) {                                                   \
                v_##ISA b0, b1;                                                               \
                std::memcpy(&b0, B + k * 2 * (W), sizeof b0);                                 \
                std::memcpy(&b1, B + k * 2 * (W) + (W), sizeof b1);                           \
                _Pragma("GCC unroll 16") for (int r = 0; r < (MR); ++r) {                     \
                    const v_##ISA av = A[k * (MR) + r] - z;                                   \
                    c[r][0] += av * b0;                                                       \
                    c[r][1] += av * b1;                                                       \
                }                                                                             \
            }                                                                                 \
        }                                                                                     \
        std::memcpy(C, c, sizeof c);                                                          \
    }

RPF_PEAK_LOOPS(avx512, "avx512f,fma", 16, 12)
RPF_PEAK_LOOPS(avx2, "avx2,fma", 8, 6)
RPF_PEAK_LOOPS(sse2, "sse2", 4, 6)
#undef RPF_PEAK_LOOPS

struct CppIsa {
    const char* name;
    int w, mr;
    float (*fma)(long);
    void (*gemm)(const float*, const float*, float*, long);
};

CppIsa cpp_isa() {
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return {"avx512f", 16, 12, fma_avx512, gemm_avx512};
    if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma"))
        return {"avx2+fma", 8, 6, fma_avx2, gemm_avx2};
    return {"sse2", 4, 6, fma_sse2, gemm_sse2};
}

// Runs work(n) on `threads` threads at once; returns the wall seconds.
template <class F>
double run_threads(int threads, F work) {
    std::vector<std::thread> th;
    const double t0 = now_s();
    for (int t = 0; t < threads; ++t) th.emplace_back([&, t] { work(t); });
    for (auto& x : th) x.join();
    return now_s() - t0;
}

// Best GFLOP/s of `tries` runs of fn(n) (flop(n) flops); n grown until a run takes ~0.2 s.
template <class Fn, class Flop>
double best_rate(int tries, Fn fn, Flop flop) {
    long n = 1;
    while (true) {
        const double t = fn(n);
        if (t > 0.05 || n > (1L << 40)) break;
        n *= t > 0.005 ? 4 : 16;
    }
    n = std::max(1L, long(double(n) * 0.2 / std::max(1e-6, fn(n))));
    double best = 0;
    for (int i = 0; i < tries; ++i) best = std::max(best, flop(n) / fn(n) * 1e-9);
    return best;
}

std::atomic<float> g_sink{0};  // keeps the C++ loops' results alive

int native_width(const Device& dev) {
    cl_uint w = 0;
    clGetDeviceInfo(dev.info().device_id, CL_DEVICE_NATIVE_VECTOR_WIDTH_FLOAT, sizeof w, &w,
                    nullptr);
    return w >= 16 ? 16 : w >= 8 ? 8 : 4;
}

}  // namespace

double Peak::peak() const { return std::max(fma_cl_all, fma_cpp_all); }
double Peak::ceiling() const { return std::max(gemm_cl_all, gemm_cpp_all); }

Peak measure_peak(Device& dev, int tries) {
    Peak p;
    p.vw = native_width(dev);
    p.threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
    const int mr = p.vw == 16 ? 12 : 6, nr = 2 * p.vw;
    const std::string opts = detail::concat_message("-DVW=", p.vw, " -DMR=", mr, " -DNV=2");

    // OpenCL: one work-group of one item (one thread), or 8 per compute unit (all).
    const int all_items = static_cast<int>(std::max<uint32_t>(1, dev.info().compute_units)) * 8;
    Tensor out = Tensor::empty(dev, {all_items * mr * nr});
    Tensor A = Tensor::full(dev, {kKc * mr}, 0.5f), B = Tensor::full(dev, {kKc * nr}, 0.25f);
    cl_kernel kf = dev.kernel("peak", "peak_fma", opts);
    cl_kernel kg = dev.kernel("peak", "peak_gemm", opts);
    // Seconds of one launch of k over `items` work-groups of one work-item.
    auto launch_s = [&](cl_kernel k, int items) {
        const size_t g = static_cast<size_t>(items), l = 1;
        dev.finish();
        const double t0 = now_s();
        dev.launch(k, 1, &g, &l);
        dev.finish();
        return now_s() - t0;
    };
    auto cl_fma = [&](int items) {
        return best_rate(
            tries,
            [&](long n) {
                set_kernel_args(kf, out.buffer(), static_cast<cl_int>(n), 0.9999f, 1e-4f);
                return launch_s(kf, items);
            },
            [&](long n) { return 2.0 * p.vw * kChains * double(n) * items; });
    };
    auto cl_gemm = [&](int items) {
        return best_rate(
            tries,
            [&](long n) {
                set_kernel_args(kg, A.buffer(), B.buffer(), out.buffer(), static_cast<cl_int>(kKc),
                                static_cast<cl_int>(n));
                return launch_s(kg, items);
            },
            [&](long n) { return 2.0 * mr * nr * kKc * double(n) * items; });
    };
    p.fma_cl_1 = cl_fma(1);
    p.fma_cl_all = cl_fma(all_items);
    p.gemm_cl_1 = cl_gemm(1);
    p.gemm_cl_all = cl_gemm(all_items);

    // C++ loops on host threads.
    const CppIsa isa = cpp_isa();
    p.cpp_isa = isa.name;
    const int cnr = 2 * isa.w;
    std::vector<float> ha(size_t(kKc) * isa.mr, 0.5f), hb(size_t(kKc) * cnr, 0.25f);
    std::vector<std::vector<float>> hc(p.threads, std::vector<float>(size_t(isa.mr) * cnr));
    auto cpp_fma = [&](int threads) {
        return best_rate(
            tries,
            [&](long n) {
                return run_threads(threads, [&](int) { g_sink = g_sink + isa.fma(n); });
            },
            [&](long n) { return 2.0 * isa.w * kChains * double(n) * threads; });
    };
    auto cpp_gemm = [&](int threads) {
        return best_rate(
            tries,
            [&](long n) {
                return run_threads(threads, [&](int t) {
                    isa.gemm(ha.data(), hb.data(), hc[t].data(), n);
                    g_sink = g_sink + hc[t][0];
                });
            },
            [&](long n) { return 2.0 * isa.mr * cnr * kKc * double(n) * threads; });
    };
    p.fma_cpp_1 = cpp_fma(1);
    p.fma_cpp_all = cpp_fma(p.threads);
    p.gemm_cpp_1 = cpp_gemm(1);
    p.gemm_cpp_all = cpp_gemm(p.threads);
    return p;
}

std::string peak_fields(const Peak& p, double gflops) {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  ",\"peak_gflops\":%.1f,\"ceiling_gflops\":%.1f,\"peak_share\":%.3f,"
                  "\"ceiling_share\":%.3f,\"load1\":%.2f",
                  p.peak(), p.ceiling(), gflops / p.peak(), gflops / p.ceiling(), load_average());
    return buf;
}

int bench_peak(int argc, char** argv) {
    int device_index = -1, tries = 3;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--device" && i + 1 < argc) device_index = std::atoi(argv[++i]);
        else if (a == "--tries" && i + 1 < argc) tries = std::max(1, std::atoi(argv[++i]));
        else
            RPF_CHECK(false, "peak bench: unknown option '", a,
                      "' (options: --tries N, --device N)");
    }
    Device dev(device_index);
    const Peak p = measure_peak(dev, tries);
    auto line = [&](const char* what, const char* impl, int threads, double gf, int vw,
                    const char* note) {
        std::printf(
            "{\"bench\":\"peak\",\"kernel\":\"%s\",\"impl\":\"%s\",\"threads\":%d,"
            "\"gflops\":%.1f,\"vector_width\":%d,\"device\":\"%s\",\"what\":\"%s\","
            "\"load1\":%.2f}\n",
            what, impl, threads, gf, vw, dev.info().name.c_str(), note, load_average());
    };
    const char* fma_note = "16 independent x = x*a + b chains of native-width vectors";
    const char* gemm_note = "MR x 2*VW register block over kc = 128 packed panels in L1";
    const int cl_all = static_cast<int>(dev.info().compute_units);
    const int cmr = p.cpp_isa == std::string("avx512f") ? 16
                    : p.cpp_isa == std::string("sse2")  ? 4
                                                        : 8;
    line("fma", "opencl", 1, p.fma_cl_1, p.vw, fma_note);
    line("fma", "opencl", cl_all, p.fma_cl_all, p.vw, fma_note);
    line("fma", p.cpp_isa.c_str(), 1, p.fma_cpp_1, cmr, fma_note);
    line("fma", p.cpp_isa.c_str(), p.threads, p.fma_cpp_all, cmr, fma_note);
    line("gemm-micro", "opencl", 1, p.gemm_cl_1, p.vw, gemm_note);
    line("gemm-micro", "opencl", cl_all, p.gemm_cl_all, p.vw, gemm_note);
    line("gemm-micro", p.cpp_isa.c_str(), 1, p.gemm_cpp_1, cmr, gemm_note);
    line("gemm-micro", p.cpp_isa.c_str(), p.threads, p.gemm_cpp_all, cmr, gemm_note);
    std::printf(
        "{\"bench\":\"peak\",\"summary\":true,\"peak_gflops\":%.1f,"
        "\"ceiling_gflops\":%.1f,\"device\":\"%s\",\"load1\":%.2f}\n",
        p.peak(), p.ceiling(), dev.info().name.c_str(), load_average());
    return 0;
}

RPF_BENCH("peak", "machine ceilings: FMA loop and L1 GEMM micro-kernel, OpenCL and C++",
          bench_peak);

}  // namespace rpf::bench
