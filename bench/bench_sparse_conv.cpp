// Sparse conv benchmark: ops::sparse_conv_fwd / sparse_conv_bwd on rule-R1 neighbour tables of
// voxelised sphere surfaces (5000-point objects, like RPF's stage 0) vs an OpenBLAS baseline in
// the same process: host im2col gather + cblas_sgemm (forward), and host gathers + two sgemms
// for dW and dX (backward), gather times included. Rounds alternate the two with short sleeps;
// the minimum over rounds is reported. GFLOP/s are given both for the dense-equivalent count
// 2*N*K*Cin*Cout ("gflops", what both sides execute) and for present neighbours only.
// gemm_variant_ms: the same op through the im2col/gather + GEMM paths (RPF_SPCONV_FWD/DW/DX=
// gemm), timed in the same rounds, for the choice between the two implementations.
#include <cblas.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/ops/sparse_conv.hpp"

namespace rpf::bench {

namespace {

struct ConvCase {
    int64_t n, cin, cout;
    int ks;
    int points_per_object;  // objects of this many points, each its own sphere
    double radius;          // sphere radius in voxels
    bool unique;            // one point per voxel (pooled stages), else duplicates as sampled
};

// R1 table (centre = self, other offsets = lowest index in the neighbour voxel of the same
// object) for `n` points on spheres of `radius` voxels, `per_obj` points per object; with
// `unique`, points are redrawn until every voxel holds one (as after pooling). *dup_fraction
// receives the fraction of points that share their voxel with a lower index.
std::vector<int32_t> sphere_table(int64_t n, int per_obj, double radius, int ks, bool unique,
                                  uint64_t seed, double* dup_fraction) {
    int64_t dups = 0;
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> nd(0.0, 1.0);
    const int koff = ks * ks * ks, r = ks / 2;
    std::vector<int32_t> nbr(static_cast<size_t>(n) * koff, -1);
    for (int64_t o0 = 0; o0 < n; o0 += per_obj) {
        const int64_t m = std::min<int64_t>(per_obj, n - o0);
        std::vector<std::array<int, 3>> g(m);
        std::map<std::array<int, 3>, int32_t> first;
        for (int64_t i = 0; i < m; ++i) {
            for (int tries = 0;; ++tries) {
                double v[3] = {nd(rng), nd(rng), nd(rng)};
                double len = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) + 1e-12;
                for (int a = 0; a < 3; ++a)
                    g[i][a] = static_cast<int>(std::floor(radius * (1.0 + v[a] / len)));
                bool fresh = first.emplace(g[i], static_cast<int32_t>(o0 + i)).second;
                RPF_CHECK(tries < 100000, "sparse_conv bench: sphere of radius ", radius,
                          " has too few voxels for ", m, " unique points");
                if (fresh || !unique) {
                    dups += !fresh;
                    break;
                }
            }
        }
        for (int64_t i = 0; i < m; ++i)
            for (int a = 0; a < ks; ++a)
                for (int b = 0; b < ks; ++b)
                    for (int c = 0; c < ks; ++c) {
                        int k = ks * ks * a + ks * b + c;
                        int32_t j = -1;
                        if (a == r && b == r && c == r) {
                            j = static_cast<int32_t>(o0 + i);
                        } else {
                            auto it =
                                first.find({g[i][0] + a - r, g[i][1] + b - r, g[i][2] + c - r});
                            if (it != first.end()) j = it->second;
                        }
                        nbr[static_cast<size_t>(o0 + i) * koff + k] = j;
                    }
    }
    *dup_fraction = static_cast<double>(dups) / static_cast<double>(std::max<int64_t>(n, 1));
    return nbr;
}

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

std::string case_name(const ConvCase& c) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "N%lld_Cin%lld_Cout%lld_K%d", (long long)c.n, (long long)c.cin,
                  (long long)c.cout, c.ks * c.ks * c.ks);
    return buf;
}

}  // namespace

int bench_sparse_conv(int argc, char** argv) {
    int reps = 5, device_index = -1;
    bool fwd = true, bwd = true, custom = false;
    std::vector<ConvCase> cases = {
        {5000, 32, 32, 3, 5000, 20.0, false},
        {40000, 32, 32, 3, 5000, 20.0, false},
        {5000, 6, 32, 5, 5000, 20.0, false},
        {1500, 256, 256, 3, 1500, 12.0, true},
    };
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
            cases.push_back({n, ci, co, ks, uniq ? (int)std::min<long long>(n, 1500) : 5000,
                             uniq ? 12.0 : 20.0, uniq});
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
    std::uniform_real_distribution<float> u(-1.0f, 1.0f);
    for (const ConvCase& c : cases) {
        const int64_t n = c.n, cin = c.cin, cout = c.cout, koff = c.ks * c.ks * c.ks;
        const int64_t kc = koff * cin;
        double dup = 0;
        std::vector<int32_t> nbr =
            sphere_table(n, c.points_per_object, c.radius, c.ks, c.unique, 17, &dup);
        int64_t pairs = 0;
        for (int32_t v : nbr) pairs += v >= 0;
        std::vector<float> hx(n * cin), hw(cout * kc), hb(cout), hdy(n * cout);
        for (auto& v : hx) v = u(rng);
        for (auto& v : hw) v = u(rng) / std::sqrt((float)kc);
        for (auto& v : hb) v = u(rng);
        for (auto& v : hdy) v = u(rng);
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
