// GEMM benchmark: ops::linear_fwd (B packed per call, included in the time) vs OpenBLAS sgemm
// (row-major, B transposed: the same operation) in the same process. Rounds alternate the two
// with short sleeps (OpenBLAS worker threads spin after a call); the minimum over the rounds
// is reported (the machine is shared), the median too, and the first call separately.
#include "bench/bench_gemm.hpp"

#include <cblas.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/ops/matmul.hpp"

namespace rpf::bench {

namespace {
// Median over rounds of baseline_time / our_time within the same round (robust to slow drifts
// of the load on a shared machine).
double paired_ratio(const std::vector<double>& ours, const std::vector<double>& blas) {
    std::vector<double> r;
    for (size_t i = 0; i < ours.size(); ++i) r.push_back(blas[i] / ours[i]);
    return median(r);
}
}  // namespace

// Backward of the linear layer: dx = dy @ w and dw += dy^T @ x (linear_bwd without db) vs the
// same two OpenBLAS calls. One JSON line, case "bwd:MxKxN".
static int bench_bwd(Device& dev, const Tensor& x, const Tensor& w, const std::vector<float>& hx,
              const std::vector<float>& hw, int reps, bool env_unset) {
    const int64_t m = x.size(0), k = x.size(1), n = w.size(0);
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    std::vector<float> hdy(m * n), dx_ref(m * k), dw_ref(n * k, 0.0f);
    for (auto& v : hdy) v = u(rng);
    Tensor dy = Tensor::from_host(dev, {m, n}, hdy);
    Tensor dw = Tensor::zeros(dev, {n, k});
    dev.finish();
    double t0 = now_s();
    Tensor dx = ops::linear_bwd(x, w, dy, &dw, nullptr);
    dev.finish();
    double first = now_s() - t0;
    std::vector<double> ours, blas;
    for (int r = 0; r < reps + 1; ++r) {
        t0 = now_s();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, (int)m, (int)k, (int)n, 1.0f,
                    hdy.data(), (int)n, hw.data(), (int)k, 0.0f, dx_ref.data(), (int)k);
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)n, (int)k, (int)m, 1.0f,
                    hdy.data(), (int)n, hx.data(), (int)k, r == 0 ? 0.0f : 1.0f, dw_ref.data(),
                    (int)k);
        double tb = now_s() - t0;
        pause_ms(300);
        dw.zero_();
        dev.finish();
        t0 = now_s();
        dx = ops::linear_bwd(x, w, dy, &dw, nullptr);
        dev.finish();
        double to = now_s() - t0;
        pause_ms(50);
        if (r > 0) {
            blas.push_back(tb);
            ours.push_back(to);
        }
    }
    // dw_ref has accumulated over the rounds: recompute it once for the check.
    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)n, (int)k, (int)m, 1.0f,
                hdy.data(), (int)n, hx.data(), (int)k, 0.0f, dw_ref.data(), (int)k);
    std::vector<float> gx = dx.to_host(), gw = dw.to_host();
    double ex = 0, ew = 0, rx = 0, rw = 0;
    bool finite = true;
    for (size_t i = 0; i < gx.size(); ++i) {
        finite = finite && std::isfinite(gx[i]);
        ex = std::max(ex, (double)std::fabs(gx[i] - dx_ref[i]));
        rx = std::max(rx, (double)std::fabs(dx_ref[i]));
    }
    for (size_t i = 0; i < gw.size(); ++i) {
        finite = finite && std::isfinite(gw[i]);
        ew = std::max(ew, (double)std::fabs(gw[i] - dw_ref[i]));
        rw = std::max(rw, (double)std::fabs(dw_ref[i]));
    }
    bool ok = finite && ex <= 1e-5 * rx * std::sqrt((double)n) + 1e-4 &&
              ew <= 1e-5 * rw * std::sqrt((double)m) + 1e-4;
    double flop = 4.0 * m * k * n;
    double ms = *std::min_element(ours.begin(), ours.end()) * 1e3;
    double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
    std::printf("{\"bench\":\"gemm\",\"case\":\"bwd:%lldx%lldx%lld\",\"op\":\"dx=dy@W, "
                "dW+=dy^T@x\",\"device\":\"%s\",\"ms\":%.3f,\"gflops\":%.1f,"
                "\"ms_median\":%.3f,\"first_ms\":%.3f,\"baseline\":\"openblas\","
                "\"baseline_ms\":%.3f,\"baseline_gflops\":%.1f,\"baseline_ms_median\":%.3f,"
                "\"ratio\":%.3f,\"ratio_paired_median\":%.3f,\"stat\":\"min of %d rounds\","
                "\"openblas_env_unset\":%s,\"max_abs_err\":%.3g,\"ok\":%s}\n",
                (long long)m, (long long)k, (long long)n, dev.info().name.c_str(), ms,
                flop / ms * 1e-6, median(ours) * 1e3, first * 1e3, bms, flop / bms * 1e-6,
                median(blas) * 1e3, bms / ms, paired_ratio(ours, blas), reps,
                env_unset ? "true" : "false", std::max(ex, ew), ok ? "true" : "false");
    std::fflush(stdout);
    return ok ? 0 : 1;
}

int bench_gemm(int argc, char** argv) {
    std::vector<std::array<int64_t, 3>> cases;
    int reps = 5, device_index = -1;
    bool fwd = true, bwd = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--reps" && i + 1 < argc) {
            reps = std::max(1, std::atoi(argv[++i]));
        } else if (a == "--device" && i + 1 < argc) {
            device_index = std::atoi(argv[++i]);
        } else if (a == "--pass" && i + 1 < argc) {
            std::string p = argv[++i];
            RPF_CHECK(p == "fwd" || p == "bwd" || p == "all",
                      "gemm bench: --pass wants fwd, bwd or all, got '", p, "'");
            fwd = p != "bwd";
            bwd = p != "fwd";
        } else if (a == "--case" && i + 1 < argc) {
            long long m, k, n;
            RPF_CHECK(std::sscanf(argv[++i], "%lldx%lldx%lld", &m, &k, &n) == 3 && m > 0 &&
                          k > 0 && n > 0,
                      "gemm bench: --case wants MxKxN, got '", argv[i], "'");
            cases.push_back({m, k, n});
        } else {
            RPF_CHECK(false, "gemm bench: unknown option '", a,
                      "' (options: --case MxKxN, --pass fwd|bwd|all, --reps N, --device N)");
        }
    }
    if (cases.empty())
        cases = {{5000, 512, 1536}, {5000, 512, 4096}, {5000, 2048, 512},
                 {5000, 512, 512},  {20000, 512, 1536}, {2048, 2048, 2048}};
    Device dev(device_index);
    const bool env_unset = openblas_env_unset();
    int rc = 0;
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    for (auto& c : cases) {
        const int64_t m = c[0], k = c[1], n = c[2];
        std::vector<float> hx(m * k), hw(n * k), ref(m * n);
        for (auto& v : hx) v = u(rng);
        for (auto& v : hw) v = u(rng);
        Tensor x = Tensor::from_host(dev, {m, k}, hx), w = Tensor::from_host(dev, {n, k}, hw);
        dev.finish();
        const double flop = 2.0 * m * k * n;
        if (bwd) rc |= bench_bwd(dev, x, w, hx, hw, reps, env_unset);
        if (!fwd) continue;

        double t0 = now_s();
        Tensor y = ops::linear_fwd(x, w, Tensor());
        dev.finish();
        double first = now_s() - t0;
        y = Tensor();
        std::vector<double> ours, blas;
        for (int r = 0; r < reps + 1; ++r) {  // round 0 warms OpenBLAS and the pool
            t0 = now_s();
            cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, (int)m, (int)n, (int)k, 1.0f,
                        hx.data(), (int)k, hw.data(), (int)k, 0.0f, ref.data(), (int)n);
            double tb = now_s() - t0;
            pause_ms(300);
            t0 = now_s();
            y = ops::linear_fwd(x, w, Tensor());
            dev.finish();
            double to = now_s() - t0;
            pause_ms(50);
            if (r > 0) {
                blas.push_back(tb);
                ours.push_back(to);
            }
        }
        std::vector<float> got = y.to_host();
        double max_err = 0, max_ref = 0;
        bool finite = true;
        for (size_t i = 0; i < got.size(); ++i) {
            if (!std::isfinite(got[i])) finite = false;
            max_err = std::max(max_err, (double)std::fabs(got[i] - ref[i]));
            max_ref = std::max(max_ref, (double)std::fabs(ref[i]));
        }
        bool ok = finite && max_err <= 1e-5 * max_ref * std::sqrt((double)k) + 1e-4;
        if (!ok) rc = 1;
        double ms = *std::min_element(ours.begin(), ours.end()) * 1e3;
        double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
        std::printf("{\"bench\":\"gemm\",\"case\":\"%lldx%lldx%lld\",\"op\":\"x@W^T\","
                    "\"device\":\"%s\",\"ms\":%.3f,\"gflops\":%.1f,\"ms_median\":%.3f,"
                    "\"first_ms\":%.3f,\"baseline\":\"openblas\",\"baseline_ms\":%.3f,"
                    "\"baseline_gflops\":%.1f,\"baseline_ms_median\":%.3f,\"ratio\":%.3f,"
                    "\"ratio_paired_median\":%.3f,\"stat\":\"min of %d rounds\","
                    "\"openblas_env_unset\":%s,"
                    "\"max_abs_err\":%.3g,\"ok\":%s}\n",
                    (long long)m, (long long)k, (long long)n, dev.info().name.c_str(), ms,
                    flop / ms * 1e-6, median(ours) * 1e3, first * 1e3, bms, flop / bms * 1e-6,
                    median(blas) * 1e3, bms / ms, paired_ratio(ours, blas), reps,
                    env_unset ? "true" : "false", max_err,
                    ok ? "true" : "false");
        std::fflush(stdout);
    }
    return rc;
}

RPF_BENCH("gemm", "DiT GEMM shapes vs OpenBLAS sgemm", bench_gemm);

}  // namespace rpf::bench
