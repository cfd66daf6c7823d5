// GEMM benchmark: ops::linear_fwd (B packed per call, included in the time) vs OpenBLAS sgemm
// and BLIS sgemm (row-major, B transposed: the same operation) in the same process. The forward
// lines also time W as a parameter (cached_ms: marked in host/derived_cache.hpp, as ParamStore
// marks every weight, so B is packed once and reused until it is written) in the same rounds;
// the backward lines (--pass bwd) time dx and dW together and each alone (dx_ms, dw_ms, beside
// each library's same call), and both with W as a parameter (cached_ms).
// Rounds alternate the three with short sleeps (OpenBLAS worker threads spin after a call); the
// minimum over the rounds is reported (the machine is shared), the median too, and the first call
// separately. best_ratio = the faster library's time / ours.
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

#include "bench/bench_blis.hpp"
#include "bench/bench_peak.hpp"
#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/derived_cache.hpp"
#include "host/ops/kernel_params.hpp"
#include "host/ops/matmul.hpp"
#include "tests/op_cases.hpp"  // the default cases, also tested (test_core_matmul)

namespace rpf::bench {

namespace {
// Median over rounds of baseline_time / our_time within the same round (robust to slow drifts
// of the load on a shared machine).
double paired_ratio(const std::vector<double>& ours, const std::vector<double>& blas) {
    std::vector<double> r;
    for (size_t i = 0; i < ours.size(); ++i) r.push_back(blas[i] / ours[i]);
    return median(r);
}

// ,"blis_ms":..,"blis_gflops":..,"best_baseline":..,"best_ratio":.. (BLIS absent: null).
std::string blis_fields(const std::vector<double>& blis, double ms, double openblas_ms,
                        double flop) {
    char buf[256];
    if (blis.empty()) {
        std::snprintf(buf, sizeof buf,
                      ",\"blis_ms\":null,\"best_baseline\":\"openblas\",\"best_ratio\":%.3f",
                      openblas_ms / ms);
        return buf;
    }
    const double lms = *std::min_element(blis.begin(), blis.end()) * 1e3;
    std::snprintf(buf, sizeof buf,
                  ",\"blis_ms\":%.3f,\"blis_gflops\":%.1f,\"best_baseline\":\"%s\","
                  "\"best_ratio\":%.3f",
                  lms, flop / lms * 1e-6, lms < openblas_ms ? "blis" : "openblas",
                  std::min(lms, openblas_ms) / ms);
    return buf;
}

// One case's operands, uniform in [-1, 1] and drawn from rng in the order x, w, dy: x (M, K),
// w (N, K) and, with_dy, dy (M, N), on the host (row-major) and as device tensors.
struct Operands {
    std::vector<float> hx, hw, hdy;
    Tensor x, w, dy;
};
Operands make_operands(Device& dev, std::mt19937& rng, int64_t m, int64_t k, int64_t n,
                       bool with_dy) {
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    Operands o;
    o.hx.resize(m * k);
    o.hw.resize(n * k);
    for (auto& v : o.hx) v = u(rng);
    for (auto& v : o.hw) v = u(rng);
    if (with_dy) {
        o.hdy.resize(m * n);
        for (auto& v : o.hdy) v = u(rng);
        o.dy = Tensor::from_host(dev, {m, n}, o.hdy);
    }
    o.x = Tensor::from_host(dev, {m, k}, o.hx);
    o.w = Tensor::from_host(dev, {n, k}, o.hw);
    return o;
}

// The bench's check of a result against OpenBLAS for sums of `terms` products of uniform
// [-1, 1] values: every value finite and max |got - ref| <= 1e-5 max |ref| sqrt(terms) + 1e-4.
// *max_err (when given) receives max |got - ref|.
bool matches(const std::vector<float>& got, const std::vector<float>& ref, int64_t terms,
             double* max_err = nullptr) {
    double e = 0, r = 0;
    bool finite = true;
    for (size_t i = 0; i < got.size(); ++i) {
        finite = finite && std::isfinite(got[i]);
        e = std::max(e, (double)std::fabs(got[i] - ref[i]));
        r = std::max(r, (double)std::fabs(ref[i]));
    }
    if (max_err) *max_err = e;
    return finite && e <= 1e-5 * r * std::sqrt((double)terms) + 1e-4;
}

// The one JSON line of a case (forward "MxKxN" and backward "bwd:MxKxN" alike): our, OpenBLAS's
// and (when measured) BLIS's times per round in seconds, minimum and median; `extra` holds the
// path's own fields, appended after the BLIS ones.
void print_case(Device& dev, const std::string& name, const char* op,
                const std::vector<double>& ours, const std::vector<double>& blas,
                const std::vector<double>& blis, double first, int reps, double flop,
                bool env_unset, double max_err, bool ok, const std::string& extra,
                const Peak& peak) {
    const double ms = *std::min_element(ours.begin(), ours.end()) * 1e3;
    const double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
    const std::string blis_f = blis_fields(blis, ms, bms, flop) + extra;
    std::printf(
        "{\"bench\":\"gemm\",\"case\":\"%s\",\"op\":\"%s\",\"device\":\"%s\",\"ms\":%.3f,"
        "\"gflops\":%.1f,\"ms_median\":%.3f,\"first_ms\":%.3f,\"baseline\":\"openblas\","
        "\"baseline_ms\":%.3f,\"baseline_gflops\":%.1f,\"baseline_ms_median\":%.3f,"
        "\"ratio\":%.3f,\"ratio_paired_median\":%.3f,\"stat\":\"min of %d rounds\","
        "\"openblas_env_unset\":%s,\"max_abs_err\":%.3g,\"ok\":%s%s%s}\n",
        name.c_str(), op, dev.info().name.c_str(), ms, flop / ms * 1e-6, median(ours) * 1e3,
        first * 1e3, bms, flop / bms * 1e-6, median(blas) * 1e3, bms / ms, paired_ratio(ours, blas),
        reps, env_unset ? "true" : "false", max_err, ok ? "true" : "false", blis_f.c_str(),
        peak_fields(peak, flop / ms * 1e-6).c_str());
    std::fflush(stdout);
}

std::string case_name(int64_t m, int64_t k, int64_t n) {
    return std::to_string(m) + "x" + std::to_string(k) + "x" + std::to_string(n);
}
}  // namespace

// Backward of the linear layer: dx = dy @ w and dw += dy^T @ x (linear_bwd without db) vs the
// same two OpenBLAS calls. One JSON line, case "bwd:MxKxN".
static int bench_bwd(Device& dev, const Tensor& x, const Tensor& w, const Tensor& wc,
                     const std::vector<float>& hx, const std::vector<float>& hw, int reps,
                     bool env_unset, const Peak& peak) {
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
    // Per round: both products through linear_bwd (the line's ms) and each alone (dx_ms,
    // dw_ms), against the same calls of each library, so that the line says which one loses.
    std::vector<double> ours, blas, blis, o_dx, o_dw, b_dx, b_dw, l_dx, l_dw, o_cached;
    for (int r = 0; r < reps + 1; ++r) {
        t0 = now_s();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, (int)m, (int)k, (int)n, 1.0f,
                    hdy.data(), (int)n, hw.data(), (int)k, 0.0f, dx_ref.data(), (int)k);
        const double tb1 = now_s();
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)n, (int)k, (int)m, 1.0f,
                    hdy.data(), (int)n, hx.data(), (int)k, r == 0 ? 0.0f : 1.0f, dw_ref.data(),
                    (int)k);
        const double tb2 = now_s();
        const double tb = tb2 - t0, tb_dx = tb1 - t0;
        pause_ms(300);
        double tl = -1, tl_dx = -1, tl_dw = -1;
        if (SgemmFn bl = blis_sgemm()) {
            t0 = now_s();
            bl(101, 111, 111, (int)m, (int)k, (int)n, 1.0f, hdy.data(), (int)n, hw.data(), (int)k,
               0.0f, dx_ref.data(), (int)k);
            const double tl1 = now_s();
            bl(101, 112, 111, (int)n, (int)k, (int)m, 1.0f, hdy.data(), (int)n, hx.data(), (int)k,
               r == 0 ? 0.0f : 1.0f, dw_ref.data(), (int)k);
            const double tl2 = now_s();
            tl = tl2 - t0, tl_dx = tl1 - t0, tl_dw = tl2 - tl1;
            pause_ms(100);
        }
        // One timed call of ours (dw zeroed first where it accumulates), then a short pause.
        auto timed = [&](bool zero_dw, auto&& call) {
            if (zero_dw) {
                dw.zero_();
                dev.finish();
            }
            const double t = now_s();
            call();
            dev.finish();
            const double s = now_s() - t;
            pause_ms(50);
            return s;
        };
        const double to = timed(true, [&] { dx = ops::linear_bwd(x, w, dy, &dw, nullptr); });
        const double to_dx =
            timed(false, [&] { dx = ops::linear_bwd(x, w, dy, nullptr, nullptr); });
        const double to_dw = timed(true, [&] { ops::linear_bwd(x, w, dy, &dw, nullptr, false); });
        // W as a parameter (its packed panels kept until it is written, as in training)
        const double to_cached = timed(true, [&] { ops::linear_bwd(x, wc, dy, &dw, nullptr); });
        if (r > 0) {
            o_cached.push_back(to_cached);
            blas.push_back(tb);
            ours.push_back(to);
            o_dx.push_back(to_dx), o_dw.push_back(to_dw);
            b_dx.push_back(tb_dx), b_dw.push_back(tb2 - tb1);
            if (tl > 0) blis.push_back(tl), l_dx.push_back(tl_dx), l_dw.push_back(tl_dw);
        }
    }
    auto min_ms = [](const std::vector<double>& v) {
        return v.empty() ? -1.0 : *std::min_element(v.begin(), v.end()) * 1e3;
    };
    const double half = 2.0 * m * k * n;  // each product's flops
    char extra[640];
    std::snprintf(extra, sizeof(extra),
                  ",\"cached_ms\":%.3f,\"cached_gflops\":%.1f,\"dx_ms\":%.3f,"
                  "\"dx_gflops\":%.1f,\"dw_ms\":%.3f,\"dw_gflops\":%.1f,"
                  "\"openblas_dx_ms\":%.3f,\"openblas_dw_ms\":%.3f,\"blis_dx_ms\":%.3f,"
                  "\"blis_dw_ms\":%.3f",
                  min_ms(o_cached), 2 * half / min_ms(o_cached) * 1e-6, min_ms(o_dx),
                  half / min_ms(o_dx) * 1e-6, min_ms(o_dw), half / min_ms(o_dw) * 1e-6,
                  min_ms(b_dx), min_ms(b_dw), min_ms(l_dx), min_ms(l_dw));
    // dw_ref has accumulated over the rounds: recompute it once for the check.
    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)n, (int)k, (int)m, 1.0f, hdy.data(),
                (int)n, hx.data(), (int)k, 0.0f, dw_ref.data(), (int)k);
    double ex = 0, ew = 0;
    const bool ok_x = matches(dx.to_host(), dx_ref, n, &ex);
    const bool ok = matches(dw.to_host(), dw_ref, m, &ew) && ok_x;
    double flop = 4.0 * m * k * n;
    print_case(dev, "bwd:" + case_name(m, k, n), "dx=dy@W, dW+=dy^T@x", ours, blas, blis, first,
               reps, flop, env_unset, std::max(ex, ew), ok, extra, peak);
    return ok ? 0 : 1;
}

// --tune: K chunk and B slice size of the CPU kernel over the DiT shapes (forward x @ W^T and
// the dW = dy^T x transpose), the total of min-of-reps times per candidate; a candidate whose
// result disagrees with OpenBLAS cannot win. The winner goes to the tuned file.
static int tune_gemm(Device& dev, int reps) {
    const ops::KernelParams base = ops::kernel_params(dev);
    const int64_t shapes[][3] = {
        {5000, 512, 1536}, {5000, 2048, 512}, {5000, 512, 4096}, {2048, 2048, 2048}};
    std::mt19937 rng(5);
    struct Case {
        Operands o;
        std::vector<float> ref, ref_dw;
        int64_t m, k, n;
    };
    std::vector<Case> cs;
    for (auto& sh : shapes) {
        Case c;
        c.m = sh[0], c.k = sh[1], c.n = sh[2];
        c.o = make_operands(dev, rng, c.m, c.k, c.n, true);
        c.ref.resize(c.m * c.n);
        c.ref_dw.resize(c.n * c.k);
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, (int)c.m, (int)c.n, (int)c.k, 1.0f,
                    c.o.hx.data(), (int)c.k, c.o.hw.data(), (int)c.k, 0.0f, c.ref.data(), (int)c.n);
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)c.n, (int)c.k, (int)c.m, 1.0f,
                    c.o.hdy.data(), (int)c.n, c.o.hx.data(), (int)c.k, 0.0f, c.ref_dw.data(),
                    (int)c.k);
        cs.push_back(std::move(c));
    }
    double best = 1e30;
    ops::KernelParams win = base;
    int rc = 0;
    for (int64_t kc : {256, 384, 512, 768})
        for (int64_t slice : {int64_t(1) << 20, int64_t(2) << 20, int64_t(4) << 20}) {
            ops::KernelParams t = base;
            t.gemm_kc = kc;
            t.gemm_kc_single = std::max<int64_t>(kc, 768);
            t.gemm_slice_bytes = slice;
            ops::set_kernel_params(dev, t);
            double total = 0;
            bool ok = true;
            for (auto& c : cs) {
                Tensor dw = Tensor::zeros(dev, {c.n, c.k});
                double bf = 1e30, bb = 1e30;
                Tensor y;
                for (int r = 0; r < reps + 1; ++r) {
                    double t0 = now_s();
                    y = ops::linear_fwd(c.o.x, c.o.w, Tensor());
                    dev.finish();
                    if (r) bf = std::min(bf, now_s() - t0);
                    t0 = now_s();
                    ops::linear_bwd(c.o.x, c.o.w, c.o.dy, &dw, nullptr, false, 0.0f);
                    dev.finish();
                    if (r) bb = std::min(bb, now_s() - t0);
                }
                ok = ok && matches(y.to_host(), c.ref, c.k) && matches(dw.to_host(), c.ref_dw, c.m);
                total += bf + bb;
            }
            std::printf(
                "{\"bench\":\"gemm-tune\",\"kc\":%lld,\"slice_bytes\":%lld,"
                "\"total_ms\":%.3f,\"ok\":%s,\"load1\":%.2f}\n",
                (long long)kc, (long long)slice, total * 1e3, ok ? "true" : "false",
                load_average());
            std::fflush(stdout);
            if (!ok) rc = 1;
            if (ok && total < best) best = total, win = t;
        }
    ops::set_kernel_params(dev, win);
    const std::string path = ops::store_tuned_params(dev, win);
    std::printf(
        "{\"bench\":\"gemm-tune\",\"winner\":true,\"kc\":%lld,\"slice_bytes\":%lld,"
        "\"table_kc\":%lld,\"table_slice_bytes\":%lld,\"total_ms\":%.3f,"
        "\"stored\":\"%s\",\"load1\":%.2f}\n",
        (long long)win.gemm_kc, (long long)win.gemm_slice_bytes, (long long)base.gemm_kc,
        (long long)base.gemm_slice_bytes, best * 1e3, path.c_str(), load_average());
    return rc;
}

int bench_gemm(int argc, char** argv) {
    std::vector<std::array<int64_t, 3>> cases;
    int reps = 5, device_index = -1;
    bool fwd = true, bwd = false, tune = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--reps" && i + 1 < argc) {
            reps = std::max(1, std::atoi(argv[++i]));
        } else if (a == "--device" && i + 1 < argc) {
            device_index = std::atoi(argv[++i]);
        } else if (a == "--tune") {
            tune = true;
        } else if (a == "--pass" && i + 1 < argc) {
            std::string p = argv[++i];
            RPF_CHECK(p == "fwd" || p == "bwd" || p == "all",
                      "gemm bench: --pass wants fwd, bwd or all, got '", p, "'");
            fwd = p != "bwd";
            bwd = p != "fwd";
        } else if (a == "--case" && i + 1 < argc) {
            long long m, k, n;
            RPF_CHECK(std::sscanf(argv[++i], "%lldx%lldx%lld", &m, &k, &n) == 3 && m > 0 && k > 0 &&
                          n > 0,
                      "gemm bench: --case wants MxKxN, got '", argv[i], "'");
            cases.push_back({m, k, n});
        } else {
            RPF_CHECK(
                false, "gemm bench: unknown option '", a,
                "' (options: --case MxKxN, --pass fwd|bwd|all, --reps N, --device N, --tune)");
        }
    }
    if (cases.empty())
        for (const auto& c : cases::gemm()) cases.push_back({c.m, c.k, c.n});
    Device dev(device_index);
    if (tune) return tune_gemm(dev, std::min(reps, 3));
    const bool env_unset = openblas_env_unset();
    const Peak peak = measure_peak(dev);
    int rc = 0;
    std::mt19937 rng(7);
    for (auto& c : cases) {
        const int64_t m = c[0], k = c[1], n = c[2];
        const Operands o = make_operands(dev, rng, m, k, n, false);
        const std::vector<float>& hx = o.hx;
        const std::vector<float>& hw = o.hw;
        const Tensor& x = o.x;
        const Tensor& w = o.w;
        std::vector<float> ref(m * n);
        Tensor wc = Tensor::from_host(dev, {n, k}, hw);  // the same weight as a parameter
        derived_cache::mark(wc.buffer());
        dev.finish();
        const double flop = 2.0 * m * k * n;
        if (bwd) rc |= bench_bwd(dev, x, w, wc, hx, hw, reps, env_unset, peak);
        if (!fwd) continue;

        double t0 = now_s();
        Tensor y = ops::linear_fwd(x, w, Tensor());
        dev.finish();
        double first = now_s() - t0;
        y = Tensor();
        std::vector<double> ours, blas, blis, cached;
        for (int r = 0; r < reps + 1; ++r) {  // round 0 warms OpenBLAS and the pool
            t0 = now_s();
            cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, (int)m, (int)n, (int)k, 1.0f,
                        hx.data(), (int)k, hw.data(), (int)k, 0.0f, ref.data(), (int)n);
            double tb = now_s() - t0;
            pause_ms(300);
            double tl = -1;
            if (SgemmFn bl = blis_sgemm()) {
                t0 = now_s();
                bl(101, 111, 112, (int)m, (int)n, (int)k, 1.0f, hx.data(), (int)k, hw.data(),
                   (int)k, 0.0f, ref.data(), (int)n);
                tl = now_s() - t0;
                pause_ms(100);
            }
            t0 = now_s();
            y = ops::linear_fwd(x, w, Tensor());
            dev.finish();
            double to = now_s() - t0;
            pause_ms(50);
            t0 = now_s();
            Tensor yc = ops::linear_fwd(x, wc, Tensor());
            dev.finish();
            double tc = now_s() - t0;
            if (r == reps) {
                auto a = yc.to_host(), b = y.to_host();
                RPF_CHECK(a == b, "gemm bench: the cached-B result differs from the packed one");
            }
            pause_ms(50);
            if (r > 0) {
                blas.push_back(tb);
                ours.push_back(to);
                cached.push_back(tc);
                if (tl > 0) blis.push_back(tl);
            }
        }
        double max_err = 0;
        const bool ok = matches(y.to_host(), ref, k, &max_err);
        if (!ok) rc = 1;
        const double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
        const double cms = *std::min_element(cached.begin(), cached.end()) * 1e3;
        double best_lib = bms;
        if (!blis.empty())
            best_lib = std::min(bms, *std::min_element(blis.begin(), blis.end()) * 1e3);
        char cf[160];
        std::snprintf(cf, sizeof cf,
                      ",\"cached_ms\":%.3f,\"cached_gflops\":%.1f,\"cached_best_ratio\":%.3f", cms,
                      flop / cms * 1e-6, best_lib / cms);
        print_case(dev, case_name(m, k, n), "x@W^T", ours, blas, blis, first, reps, flop, env_unset,
                   max_err, ok, cf, peak);
    }
    return rc;
}

RPF_BENCH("gemm", "DiT GEMM shapes vs OpenBLAS sgemm", bench_gemm);

}  // namespace rpf::bench
