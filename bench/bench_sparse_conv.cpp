// Sparse conv benchmark: ops::sparse_conv_fwd / sparse_conv_bwd on rule-R1 neighbour tables of
// voxelised sphere surfaces (the cases of tests/op_cases.hpp: 5000-point objects like RPF's
// stage 0, a batch of 8, the 5x5x5 stem, a pooled 256-channel stage) vs an OpenBLAS baseline in
// the same process: host im2col gather + cblas_sgemm (forward), and host gathers + two sgemms
// for dW and dX (backward), gather times included. Rounds alternate the two with short sleeps;
// the minimum over rounds is reported. GFLOP/s are given both for the dense-equivalent count
// 2*N*K*Cin*Cout ("gflops", what both sides execute) and for present neighbours only.
// gemm_variant_ms: the same op through the im2col/gather + GEMM paths (RPF_SPCONV_FWD/DW/DX=
// gemm), timed in the same rounds, for the choice between the two implementations.
#include <cblas.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/ops/sparse_conv.hpp"
#include "tests/op_cases.hpp"  // the default cases and their inputs, also tested (test_core)

namespace rpf::bench {

namespace {

// Host im2col: col (n, koff*cin).
void host_im2col(const std::vector<float>& x, const std::vector<int32_t>& nbr, int64_t n,
                 int64_t koff, int64_t cin, std::vector<float>& col) {
    for (int64_t i = 0; i < n; ++i)
        for (int64_t k = 0; k < koff; ++k) {
            int32_t j = nbr[i * koff + k];
            float* d = &col[(i * koff + k) * cin];
            if (j < 0) std::fill(d, d + cin, 0.0f);
            else std::copy(&x[j * cin], &x[j * cin] + cin, d);
        }
}

double max_err(const std::vector<float>& a, const std::vector<float>& b, double* max_ref) {
    double e = 0, r = 0;
    for (size_t i = 0; i < a.size(); ++i) {
        if (!std::isfinite(a[i])) return INFINITY;
        e = std::max(e, (double)std::fabs(a[i] - b[i]));
        r = std::max(r, (double)std::fabs(b[i]));
    }
    *max_ref = r;
    return e;
}

// Runs f with the im2col/gather + GEMM variants selected (RPF_SPCONV_FWD/DW/DX=gemm) and
// returns its wall time; the environment is restored to the defaults (direct) afterwards.
template <typename F>
double time_gemm_variant(Device& dev, F&& f) {
    setenv("RPF_SPCONV_FWD", "gemm", 1);
    setenv("RPF_SPCONV_DW", "gemm", 1);
    setenv("RPF_SPCONV_DX", "gemm", 1);
    double t0 = now_s();
    f();
    dev.finish();
    double t = now_s() - t0;
    unsetenv("RPF_SPCONV_FWD");
    unsetenv("RPF_SPCONV_DW");
    unsetenv("RPF_SPCONV_DX");
    return t;
}

std::string case_name(const cases::SparseConv& c) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "N%lld_Cin%lld_Cout%lld_K%d", (long long)c.n, (long long)c.cin,
                  (long long)c.cout, c.ks * c.ks * c.ks);
    return buf;
}

}  // namespace

int bench_sparse_conv(int argc, char** argv) {
    int reps = 5, device_index = -1;
    bool fwd = true, bwd = true, custom = false;
    std::vector<cases::SparseConv> cases = cases::sparse_conv();
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--reps" && i + 1 < argc) {
            reps = std::max(1, std::atoi(argv[++i]));
        } else if (a == "--device" && i + 1 < argc) {
            device_index = std::atoi(argv[++i]);
        } else if (a == "--pass" && i + 1 < argc) {
            std::string p = argv[++i];
            RPF_CHECK(p == "fwd" || p == "bwd" || p == "all",
                      "sparse_conv bench: --pass wants fwd, bwd or all, got '", p, "'");
            fwd = p != "bwd";
            bwd = p != "fwd";
        } else if (a == "--case" && i + 1 < argc) {
            long long n, ci, co;
            int ks;
            RPF_CHECK(std::sscanf(argv[++i], "%lldx%lldx%lldx%d", &n, &ci, &co, &ks) == 4 &&
                          n > 0 && ci > 0 && co > 0 && (ks == 3 || ks == 5),
                      "sparse_conv bench: --case wants NxCinxCoutxKS (KS 3 or 5), got '", argv[i],
                      "'");
            if (!custom) cases.clear(), custom = true;  // --case replaces the defaults
            // stage-0-like tables (duplicates) for C <= 64, pooled-stage-like (unique) above
            bool uniq = ci > 64;
            const int per_obj = uniq ? (int)std::min<long long>(n, 1500) : 5000;
            cases.push_back({"custom", n, ci, co, ks, per_obj, uniq ? 12.0 : 20.0, uniq, 0, 0,
                             "--case"});
        } else {
            RPF_CHECK(false, "sparse_conv bench: unknown option '", a,
                      "' (options: --case NxCinxCoutxKS, --pass fwd|bwd|all, --reps N, "
                      "--device N)");
        }
    }
    Device dev(device_index);
    const bool env_unset = openblas_env_unset();
    int rc = 0;
    std::mt19937 rng(3);
    for (const cases::SparseConv& c : cases) {
        const int64_t n = c.n, cin = c.cin, cout = c.cout, koff = c.koff();
        const int64_t kc = koff * cin;
        const cases::SparseConvData data = cases::sparse_conv_data(c, n, c.points_per_object, rng);
        const std::vector<int32_t>& nbr = data.nbr;
        const std::vector<float>& hx = data.x;
        const std::vector<float>& hw = data.w;
        const std::vector<float>& hb = data.b;
        const std::vector<float>& hdy = data.dy;
        const double dup = data.duplicate_fraction;
        const int64_t pairs = data.pairs;
        Tensor x = Tensor::from_host(dev, {n, cin}, hx);
        Tensor w = Tensor::from_host(dev, {cout, koff, cin}, hw);
        Tensor b = Tensor::from_host(dev, {cout}, hb);
        Tensor nb = Tensor::from_host_i32(dev, {n, koff}, nbr);
        Tensor dy = Tensor::from_host(dev, {n, cout}, hdy);
        const double flop_all = 2.0 * n * kc * cout, flop_present = 2.0 * pairs * cin * cout;
        const std::string name = case_name(c);
        std::vector<float> col(static_cast<size_t>(n * kc));

        if (fwd) {
            std::vector<float> ref(n * cout);
            Tensor y = ops::sparse_conv_fwd(x, nb, w, b);  // warm-up: kernels, pool
            time_gemm_variant(dev, [&] { ops::sparse_conv_fwd(x, nb, w, b); });
            dev.finish();
            std::vector<double> ours, blas, alt;
            for (int r = 0; r < reps + 1; ++r) {
                double t0 = now_s();
                host_im2col(hx, nbr, n, koff, cin, col);
                for (int64_t i = 0; i < n; ++i) std::copy(hb.begin(), hb.end(), &ref[i * cout]);
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, (int)n, (int)cout, (int)kc,
                            1.0f, col.data(), (int)kc, hw.data(), (int)kc, 1.0f, ref.data(),
                            (int)cout);
                double tb = now_s() - t0;
                pause_ms(300);
                t0 = now_s();
                y = ops::sparse_conv_fwd(x, nb, w, b);
                dev.finish();
                double to = now_s() - t0;
                pause_ms(50);
                double ta = time_gemm_variant(dev, [&] { ops::sparse_conv_fwd(x, nb, w, b); });
                pause_ms(50);
                if (r > 0) ours.push_back(to), blas.push_back(tb), alt.push_back(ta);
            }
            double mref = 0, e = max_err(y.to_host(), ref, &mref);
            bool ok = e <= 1e-5 * mref * std::sqrt((double)kc) + 1e-4;
            if (!ok) rc = 1;
            double ms = *std::min_element(ours.begin(), ours.end()) * 1e3;
            double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
            std::printf(
                "{\"bench\":\"sparse_conv\",\"case\":\"fwd:%s\",\"variant\":\"%s\","
                "\"device\":\"%s\","
                "\"ms\":%.3f,\"ms_median\":%.3f,\"gflops\":%.1f,\"gflops_present\":%.1f,"
                "\"present_fraction\":%.3f,\"duplicate_fraction\":%.3f,\"flop_count\":\"gflops: "
                "2*N*K*Cin*Cout "
                "(dense, executed); gflops_present: present neighbours only\","
                "\"gemm_variant_ms\":%.3f,"
                "\"baseline\":\"openblas sgemm on host im2col (gather included)\","
                "\"baseline_ms\":%.3f,\"baseline_ms_median\":%.3f,"
                "\"baseline_gflops\":%.1f,\"ratio\":%.3f,\"stat\":\"min of %d rounds\","
                "\"openblas_env_unset\":%s,\"max_abs_err\":%.3g,\"ok\":%s}\n",
                name.c_str(), cin >= 16 ? "direct" : "im2col+gemm", dev.info().name.c_str(), ms,
                median(ours) * 1e3, flop_all / ms * 1e-6, flop_present / ms * 1e-6,
                (double)pairs / (double)(n * koff), dup,
                *std::min_element(alt.begin(), alt.end()) * 1e3, bms, median(blas) * 1e3,
                flop_all / bms * 1e-6, bms / ms, reps, env_unset ? "true" : "false", e,
                ok ? "true" : "false");
            std::fflush(stdout);
        }
        if (bwd) {
            double t0 = now_s();
            ops::SparseConvCsr csr = ops::sparse_conv_transpose(nb, n);
            double csr_ms = (now_s() - t0) * 1e3;
            // host transpose lists for the baseline's dX gather (same pairs)
            std::vector<int32_t> hoff = csr.offsets.to_host_i32();
            std::vector<int32_t> hrows =
                csr.pairs > 0 ? csr.rows.to_host_i32() : std::vector<int32_t>();
            std::vector<float> rdw(cout * kc), rdx(n * cin), s(n * koff * cout);
            std::vector<float> wt(koff * cout * cin);  // (K, Cout, Cin)
            Tensor dw = Tensor::zeros(dev, {cout, koff, cin}), db = Tensor::zeros(dev, {cout});
            Tensor dx = ops::sparse_conv_bwd(x, nb, &csr, w, dy, &dw, &db, true, 0.0f);
            auto run_alt = [&] { ops::sparse_conv_bwd(x, nb, &csr, w, dy, &dw, &db, true, 0.0f); };
            time_gemm_variant(dev, run_alt);
            dev.finish();
            std::vector<double> ours, blas, alt;
            for (int r = 0; r < reps + 1; ++r) {
                t0 = now_s();
                host_im2col(hx, nbr, n, koff, cin, col);
                cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)cout, (int)kc, (int)n,
                            1.0f, hdy.data(), (int)cout, col.data(), (int)kc, 0.0f, rdw.data(),
                            (int)kc);
                for (int64_t key = 0; key < n * koff; ++key) {
                    float* d = &s[key * cout];
                    std::fill(d, d + cout, 0.0f);
                    for (int32_t p = hoff[key]; p < hoff[key + 1]; ++p)
                        for (int64_t o = 0; o < cout; ++o) d[o] += hdy[hrows[p] * cout + o];
                }
                for (int64_t o = 0; o < cout; ++o)
                    for (int64_t k = 0; k < koff; ++k)
                        std::copy(&hw[(o * koff + k) * cin], &hw[(o * koff + k) * cin] + cin,
                                  &wt[(k * cout + o) * cin]);
                cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, (int)n, (int)cin,
                            (int)(koff * cout), 1.0f, s.data(), (int)(koff * cout), wt.data(),
                            (int)cin, 0.0f, rdx.data(), (int)cin);
                double tb = now_s() - t0;
                pause_ms(300);
                t0 = now_s();
                double ta = time_gemm_variant(dev, run_alt);
                pause_ms(50);
                t0 = now_s();
                dx = ops::sparse_conv_bwd(x, nb, &csr, w, dy, &dw, &db, true, 0.0f);
                dev.finish();
                double to = now_s() - t0;
                pause_ms(50);
                if (r > 0) ours.push_back(to), blas.push_back(tb), alt.push_back(ta);
            }
            double rx = 0, rw = 0;
            double ex = max_err(dx.to_host(), rdx, &rx), ew = max_err(dw.to_host(), rdw, &rw);
            bool ok = ex <= 1e-5 * rx * std::sqrt((double)koff * cout) + 1e-4 &&
                      ew <= 1e-5 * rw * std::sqrt((double)n) + 1e-4;
            if (!ok) rc = 1;
            double ms = *std::min_element(ours.begin(), ours.end()) * 1e3;
            double bms = *std::min_element(blas.begin(), blas.end()) * 1e3;
            std::printf(
                "{\"bench\":\"sparse_conv\",\"case\":\"bwd:%s\",\"op\":\"dx, dw, db\","
                "\"variant\":\"dx direct, dw %s\","
                "\"device\":\"%s\",\"ms\":%.3f,\"ms_median\":%.3f,\"gflops\":%.1f,"
                "\"gflops_present\":%.1f,\"csr_build_ms\":%.3f,\"flop_count\":\"2 "
                "GEMMs: 4*N*K*Cin*Cout (dense) or 4*pairs*Cin*Cout (present)\","
                "\"gemm_variant_ms\":%.3f,"
                "\"baseline\":\"openblas: host im2col + sgemm (dW), host transpose "
                "gather + sgemm (dX)\",\"baseline_ms\":%.3f,\"baseline_ms_median\":%.3f,"
                "\"baseline_gflops\":%.1f,\"ratio\":%.3f,\"stat\":\"min of %d rounds\","
                "\"openblas_env_unset\":%s,\"max_abs_err\":%.3g,\"ok\":%s}\n",
                name.c_str(), cin % 16 == 0 ? "direct" : "im2col+gemm", dev.info().name.c_str(), ms,
                median(ours) * 1e3, 2 * flop_all / ms * 1e-6, 2 * flop_present / ms * 1e-6, csr_ms,
                *std::min_element(alt.begin(), alt.end()) * 1e3, bms, median(blas) * 1e3,
                2 * flop_all / bms * 1e-6, bms / ms, reps, env_unset ? "true" : "false",
                std::max(ex, ew), ok ? "true" : "false");
            std::fflush(stdout);
        }
    }
    return rc;
}

RPF_BENCH("sparse_conv", "submanifold sparse conv fwd/bwd vs OpenBLAS on host im2col",
          bench_sparse_conv);

}  // namespace rpf::bench
