// Attention benchmark: ops::attention_fwd / attention_bwd on packed qkv (T, 3*H*D) against a
// straightforward C++ attention on OpenBLAS in the same process (per segment and head, in
// query chunks of 512 rows: S = scale * Q K^T by sgemm, row softmax on all cores, O = P V by
// sgemm; the backward recomputes P from the logsumexp and runs dV = P^T dO, dP = dO V^T,
// dQ = dS K, dK = dS^T Q by sgemm). Rounds alternate the two with short pauses (OpenBLAS
// threads spin after a call); the minimum over the rounds is reported (the machine is shared),
// the median too, and the first call (program build, first touch of pooled memory) separately.
// cpu_ms: the least process CPU time (all threads) of our rounds, steadier than wall time when
// the machine is shared. --quick runs the baseline once (for the error check) instead of every
// round, for quick A/B runs of kernel changes (RPF_CL_SOURCE_DIR).
// FLOP convention: forward 4*sum(len^2)*D*H, backward 10*sum(len^2)*D*H.
#include "bench/bench_attention.hpp"

#include <cblas.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <sys/resource.h>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/ops/attention.hpp"

namespace rpf::bench {

namespace {


struct AttnCase {
    std::string name;
    std::vector<int32_t> lens;
    int H, D;
};

const AttnCase kAllCases[] = {
    {"global", {5000}, 8, 64},
    {"global-h2", {2000}, 2, 64},  // small preset's global attention, shorter: a quick probe
    {"global-h8", {2000}, 8, 64},  // official preset's global attention, shorter
    {"part", std::vector<int32_t>(10, 500), 8, 64},
    {"ptv3-h2", std::vector<int32_t>(5, 1024), 2, 16},
    {"ptv3-h32", std::vector<int32_t>(5, 1024), 32, 16},
};

// User + system CPU seconds of this process, all threads.
double cpu_s() {
    rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return ru.ru_utime.tv_sec + ru.ru_stime.tv_sec +
           1e-6 * (ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

// Runs f(i) for i < n on all hardware threads.
template <class F>
void parallel_rows(int n, F f) {
    const int nt = std::max(1u, std::thread::hardware_concurrency());
    std::vector<std::thread> th;
    for (int t = 0; t < nt; ++t)
        th.emplace_back([&, t] {
            for (int i = int(int64_t(n) * t / nt); i < int(int64_t(n) * (t + 1) / nt); ++i) f(i);
        });
    for (auto& x : th) x.join();
}

// The OpenBLAS baseline on host memory: qkv (T, 3W), o/dout/dq/dk/dv (T, W), lse (T, H).
struct Baseline {
    const std::vector<int32_t>& cu;
    int H, D;
    float scale;
    static constexpr int kChunk = 512;
    std::vector<float> S, dP, Dd;

    void fwd(const std::vector<float>& qkv, std::vector<float>& o, std::vector<float>& lse) {
        const int W = H * D, R = 3 * W;
        for (size_t s = 0; s + 1 < cu.size(); ++s) {
            const int b = cu[s], n = cu[s + 1] - b;
            if (S.size() < size_t(kChunk) * n) S.resize(size_t(kChunk) * n);
            for (int h = 0; h < H; ++h)
                for (int i0 = 0; i0 < n; i0 += kChunk) {
                    const int m = std::min(kChunk, n - i0);
                    const float* q = &qkv[size_t(b + i0) * R + h * D];
                    const float* k = &qkv[size_t(b) * R + W + h * D];
                    const float* v = &qkv[size_t(b) * R + 2 * W + h * D];
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, scale, q, R, k,
                                R, 0.0f, S.data(), n);
                    parallel_rows(m, [&](int i) {
                        float* r = &S[size_t(i) * n];
                        float mx = -INFINITY;
                        for (int j = 0; j < n; ++j) mx = std::max(mx, r[j]);
                        float sum = 0;
                        for (int j = 0; j < n; ++j) sum += (r[j] = std::exp(r[j] - mx));
                        const float inv = 1.0f / sum;
                        for (int j = 0; j < n; ++j) r[j] *= inv;
                        lse[size_t(b + i0 + i) * H + h] = mx + std::log(sum);
                    });
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, m, D, n, 1.0f,
                                S.data(), n, v, R, 0.0f, &o[size_t(b + i0) * W + h * D], W);
                }
        }
    }

    void bwd(const std::vector<float>& qkv, const std::vector<float>& o,
             const std::vector<float>& lse, const std::vector<float>& dout,
             std::vector<float>& dqkv) {
        const int W = H * D, R = 3 * W, T = cu.back();
        Dd.resize(size_t(T) * H);
        parallel_rows(T, [&](int t) {
            for (int h = 0; h < H; ++h) {
                float a = 0;
                for (int d = 0; d < D; ++d)
                    a += dout[size_t(t) * W + h * D + d] * o[size_t(t) * W + h * D + d];
                Dd[size_t(t) * H + h] = a;
            }
        });
        std::fill(dqkv.begin(), dqkv.end(), 0.0f);
        for (size_t s = 0; s + 1 < cu.size(); ++s) {
            const int b = cu[s], n = cu[s + 1] - b;
            if (S.size() < size_t(kChunk) * n) S.resize(size_t(kChunk) * n);
            if (dP.size() < size_t(kChunk) * n) dP.resize(size_t(kChunk) * n);
            for (int h = 0; h < H; ++h)
                for (int i0 = 0; i0 < n; i0 += kChunk) {
                    const int m = std::min(kChunk, n - i0);
                    const float* q = &qkv[size_t(b + i0) * R + h * D];
                    const float* k = &qkv[size_t(b) * R + W + h * D];
                    const float* v = &qkv[size_t(b) * R + 2 * W + h * D];
                    const float* go = &dout[size_t(b + i0) * W + h * D];
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, scale, q, R, k,
                                R, 0.0f, S.data(), n);
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, 1.0f, go, W, v,
                                R, 0.0f, dP.data(), n);
                    parallel_rows(m, [&](int i) {
                        float* p = &S[size_t(i) * n];
                        float* g = &dP[size_t(i) * n];
                        const size_t x = size_t(b + i0 + i) * H + h;
                        const float L = lse[x], Di = Dd[x];
                        for (int j = 0; j < n; ++j) {
                            p[j] = std::exp(p[j] - L);
                            g[j] = p[j] * (g[j] - Di) * scale;
                        }
                    });
                    // dV += P^T dO, dK += dS^T Q, dQ = dS K
                    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, n, D, m, 1.0f, S.data(),
                                n, go, W, 1.0f, &dqkv[size_t(b) * R + 2 * W + h * D], R);
                    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, n, D, m, 1.0f, dP.data(),
                                n, q, R, 1.0f, &dqkv[size_t(b) * R + W + h * D], R);
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, m, D, n, 1.0f,
                                dP.data(), n, k, R, 0.0f, &dqkv[size_t(b + i0) * R + h * D], R);
                }
        }
    }
};

// max |a - b| and whether a is finite everywhere
std::pair<double, bool> max_diff(const std::vector<float>& a, const std::vector<float>& b) {
    double m = 0;
    bool finite = true;
    for (size_t i = 0; i < a.size(); ++i) {
        if (!std::isfinite(a[i])) finite = false;
        m = std::max(m, double(std::fabs(a[i] - b[i])));
    }
    return {m, finite};
}

}  // namespace

int bench_attention(int argc, char** argv) {
    std::vector<AttnCase> cases;
    std::vector<std::string> passes;
    int reps = 3, device_index = -1;
    bool quick = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--reps" && i + 1 < argc) {
            reps = std::max(1, std::atoi(argv[++i]));
        } else if (a == "--quick") {
            quick = true;
        } else if (a == "--device" && i + 1 < argc) {
            device_index = std::atoi(argv[++i]);
        } else if (a == "--pass" && i + 1 < argc) {
            std::string p = argv[++i];
            RPF_CHECK(p == "fwd" || p == "bwd", "attention bench: --pass wants fwd or bwd, got '",
                      p, "'");
            passes.push_back(p);
        } else if (a == "--case" && i + 1 < argc) {
            std::string c = argv[++i];
            bool found = false;
            for (const auto& k : kAllCases)
                if (k.name == c) cases.push_back(k), found = true;
            RPF_CHECK(found, "attention bench: unknown case '", c,
                      "' (cases: global, global-h2, global-h8, part, ptv3-h2, ptv3-h32)");
        } else {
            RPF_CHECK(false, "attention bench: unknown option '", a,
                      "' (options: --case NAME, --pass fwd|bwd, --reps N, --quick, --device N)");
        }
    }
    if (cases.empty()) cases.assign(std::begin(kAllCases), std::end(kAllCases));
    if (passes.empty()) passes = {"fwd", "bwd"};
    Device dev(device_index);
    const bool env_unset = openblas_env_unset();
    const ops::AttnVariant var = ops::attention_default_variant(dev);
    const char* variant = var == ops::AttnVariant::kGpu ? "gpu"
                          : var == ops::AttnVariant::kCpu ? "cpu"
                                                          : "cpu-fused";
    int rc = 0;
    std::mt19937 rng(7);
    std::normal_distribution<float> nd(0.0f, 1.0f);
    for (const auto& c : cases) {
        std::vector<int32_t> cu{0};
        double sum_len2 = 0;
        for (int32_t l : c.lens) cu.push_back(cu.back() + l), sum_len2 += double(l) * l;
        const int T = cu.back(), H = c.H, D = c.D, W = H * D;
        const float scale = 1.0f / std::sqrt(float(D));
        std::vector<float> hqkv(size_t(T) * 3 * W), hdo(size_t(T) * W);
        for (auto& x : hqkv) x = nd(rng);
        for (auto& x : hdo) x = nd(rng);
        Tensor qkv = Tensor::from_host(dev, {T, 3 * W}, hqkv);
        Tensor tdo = Tensor::from_host(dev, {T, W}, hdo);
        Tensor q = qkv.narrow(1, 0, W), k = qkv.narrow(1, W, W), v = qkv.narrow(1, 2 * W, W);
        auto seg = ops::attention_segments(dev, cu);
        Baseline base{cu, H, D, scale, {}, {}, {}};
        std::vector<float> bo(size_t(T) * W), blse(size_t(T) * H), bdqkv(size_t(T) * 3 * W);
        const std::string shape = std::to_string(c.lens.size()) + "x" +
                                  std::to_string(c.lens[0]) + "x" + std::to_string(H) + "x" +
                                  std::to_string(D);
        Tensor o = Tensor::empty(dev, {T, W}), lse = Tensor::empty(dev, {T, H});
        Tensor dqkv = Tensor::empty(dev, {T, 3 * W});
        Tensor dq = dqkv.narrow(1, 0, W), dk = dqkv.narrow(1, W, W), dv = dqkv.narrow(1, 2 * W, W);
        dev.finish();
        bool have_base_fwd = false;
        for (const auto& pass : passes) {
            const bool bwd = pass == "bwd";
            const double flop = (bwd ? 10.0 : 4.0) * sum_len2 * D * H;
            auto run_ours = [&] {
                if (bwd)
                    ops::attention_bwd_into(q, k, v, o, lse, tdo, seg, H, scale, dq, dk, dv);
                else
                    ops::attention_fwd_into(q, k, v, seg, H, scale, o, lse);
                dev.finish();
            };
            if (bwd) {  // the backward needs the forward's O and lse on both sides
                ops::attention_fwd_into(q, k, v, seg, H, scale, o, lse);
                dev.finish();
            }
            if (!have_base_fwd) {
                base.fwd(hqkv, bo, blse);
                have_base_fwd = true;
            }
            double t0 = now_s();
            run_ours();
            const double first = now_s() - t0;
            std::vector<double> ours, blas, cpu;
            for (int r = 0; r < reps; ++r) {
                if (r == 0 || !quick) {
                    pause_ms(200);
                    t0 = now_s();
                    if (bwd) base.bwd(hqkv, bo, blse, hdo, bdqkv);
                    else base.fwd(hqkv, bo, blse);
                    blas.push_back(now_s() - t0);
                    pause_ms(300);
                }
                const double c0 = cpu_s();
                t0 = now_s();
                run_ours();
                ours.push_back(now_s() - t0);
                cpu.push_back(cpu_s() - c0);
            }
            double err = 0, ref_max = 0;
            bool finite = true;
            if (bwd) {
                auto d = max_diff(dqkv.to_host(), bdqkv);
                err = d.first, finite = d.second;
                for (float x : bdqkv) ref_max = std::max(ref_max, double(std::fabs(x)));
            } else {
                auto d = max_diff(o.to_host(), bo);
                auto dl = max_diff(lse.to_host(), blse);
                err = std::max(d.first, dl.first), finite = d.second && dl.second;
                for (float x : blse) ref_max = std::max(ref_max, double(std::fabs(x)));
            }
            const bool ok = finite && err <= 1e-4 * std::max(1.0, ref_max);
            if (!ok) rc = 1;
            const double ms = *std::min_element(ours.begin(), ours.end()) * 1e3;
            const double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
            std::printf(
                "{\"bench\":\"attention\",\"case\":\"%s-%s\",\"pass\":\"%s\",\"shape\":\"%s\","
                "\"T\":%d,\"heads\":%d,\"head_dim\":%d,\"device\":\"%s\",\"variant\":\"%s\","
                "\"ms\":%.3f,\"gflops\":%.1f,\"ms_median\":%.3f,\"cpu_ms\":%.3f,\"first_ms\":%.3f,"
                "\"baseline\":\"openblas-attention\",\"baseline_ms\":%.3f,"
                "\"baseline_gflops\":%.1f,\"baseline_ms_median\":%.3f,\"ratio\":%.3f,"
                "\"flops\":\"%s\",\"stat\":\"min of %d rounds%s\",\"openblas_env_unset\":%s,"
                "\"max_abs_err\":%.3g,\"ok\":%s}\n",
                c.name.c_str(), pass.c_str(), pass.c_str(), shape.c_str(), T, H, D,
                dev.info().name.c_str(), variant, ms, flop / ms * 1e-6, median(ours) * 1e3,
                *std::min_element(cpu.begin(), cpu.end()) * 1e3, first * 1e3, bms, flop / bms * 1e-6, median(blas) * 1e3, bms / ms,
                bwd ? "10*sum(len^2)*D*H" : "4*sum(len^2)*D*H", reps,
                quick ? ", baseline once" : "",
                env_unset ? "true" : "false", err, ok ? "true" : "false");
            std::fflush(stdout);
        }
    }
    return rc;
}

RPF_BENCH("attention", "varlen multi-head attention fwd/bwd vs OpenBLAS attention",
          bench_attention);

}  // namespace rpf::bench
