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
// Every line also carries the machine's peak and ceiling measured at the start of the run
// (bench_peak.hpp), our GEMM's rate on a DiT shape (5000x512x1536) measured just before each
// case and pass (gemm_gflops: the target the attention kernels are held to; the start-of-run
// rate is gemm_gflops_run_start), the same two in GFLOP per process CPU-second
// (gflops_per_cpu_s, gemm_gflops_per_cpu_s, gemm_share_cpu: on a shared machine the steadier
// comparison, as neither counts time spent descheduled) and, with --torch, the PyTorch CPU
// attention of the same case (bench/attention_torch.py: scaled_dot_product_attention in PyTorch 2,
// matmul-softmax-matmul in 1.x; --torch-python or RPF_BENCH_TORCH_PYTHON picks the interpreter,
// default python3 on PATH), run without OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE just before our rounds
// of the case.
#include "bench/bench_attention.hpp"

#include <cblas.h>

#include <sys/resource.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "bench/bench_peak.hpp"
#include "bench/bench_util.hpp"
#include "bench/registry.hpp"
#include "host/ops/attention.hpp"
#include "host/ops/kernel_params.hpp"
#include "host/ops/matmul.hpp"
#include "tests/op_cases.hpp"

namespace rpf::bench {

namespace {

struct AttnCase {
    std::string name;
    std::vector<int32_t> lens;
    int H, D;
};
// The cases of tests/op_cases.hpp (also tested, test_core_attention).
std::vector<AttnCase> all_cases() {
    std::vector<AttnCase> v;
    for (const auto& c : cases::attention()) v.push_back({c.name, c.lens, c.heads, c.head_dim});
    return v;
}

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
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, scale, q, R, k, R,
                                0.0f, S.data(), n);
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
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, m, D, n, 1.0f, S.data(),
                                n, v, R, 0.0f, &o[size_t(b + i0) * W + h * D], W);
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
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, scale, q, R, k, R,
                                0.0f, S.data(), n);
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, m, n, D, 1.0f, go, W, v, R,
                                0.0f, dP.data(), n);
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
                    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, n, D, m, 1.0f, S.data(), n,
                                go, W, 1.0f, &dqkv[size_t(b) * R + 2 * W + h * D], R);
                    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, n, D, m, 1.0f, dP.data(),
                                n, q, R, 1.0f, &dqkv[size_t(b) * R + W + h * D], R);
                    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, m, D, n, 1.0f, dP.data(),
                                n, k, R, 0.0f, &dqkv[size_t(b + i0) * R + h * D], R);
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

struct TorchResult {
    double ms = -1;
    std::string impl, version;
};

// bench/attention_torch.py for one case (equal segments) and pass; ms < 0 when it failed.
TorchResult run_torch(const std::string& python, const AttnCase& c, const std::string& pass,
                      int reps) {
    TorchResult r;
    const std::string cmd = "env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE " + python + " " +
                            RPF_SOURCE_DIR + "/bench/attention_torch.py --segments " +
                            std::to_string(c.lens.size()) + " --len " + std::to_string(c.lens[0]) +
                            " --heads " + std::to_string(c.H) + " --dim " + std::to_string(c.D) +
                            " --pass " + pass + " --reps " + std::to_string(reps) + " --threads " +
                            std::to_string(std::max(1u, std::thread::hardware_concurrency())) +
                            " 2>/dev/null";
    FILE* f = popen(cmd.c_str(), "r");
    if (!f) return r;
    char line[4096];
    std::string out;
    while (std::fgets(line, sizeof line, f)) out += line;
    pclose(f);
    auto field = [&](const char* key) -> std::string {
        const std::string k = std::string("\"") + key + "\": ";
        const size_t p = out.find(k);
        if (p == std::string::npos) return "";
        size_t b = p + k.size(), e = b;
        if (out[b] == '"') {
            e = out.find('"', ++b);
        } else {
            while (e < out.size() && out[e] != ',' && out[e] != '}') ++e;
        }
        return e == std::string::npos ? "" : out.substr(b, e - b);
    };
    const std::string ms = field("ms");
    if (!ms.empty()) r.ms = std::atof(ms.c_str());
    r.impl = field("impl");
    r.version = field("torch");
    return r;
}

// Our GEMM's best GFLOP/s on x (M, K) @ W (N, K)^T, min time of `reps` calls.
// Our GEMM on a DiT shape: GFLOP/s of the fastest of `reps` calls (wall) and GFLOP per
// process CPU-second of the least-CPU call (steadier on a shared machine: time spent
// descheduled is not counted).
struct GemmRate {
    double wall = 0, cpu = 0;
};
GemmRate gemm_rate(Device& dev, int64_t m, int64_t k, int64_t n, int reps) {
    Tensor x = Tensor::full(dev, {m, k}, 0.5f), w = Tensor::full(dev, {n, k}, 0.25f);
    ops::linear_fwd(x, w, Tensor());
    dev.finish();
    double best = 1e30, best_cpu = 1e30;
    for (int r = 0; r < reps; ++r) {
        const double t0 = now_s(), c0 = cpu_s();
        ops::linear_fwd(x, w, Tensor());
        dev.finish();
        best = std::min(best, now_s() - t0);
        best_cpu = std::min(best_cpu, cpu_s() - c0);
    }
    const double flop = 2.0 * m * k * n;
    return {flop / best * 1e-9, flop / best_cpu * 1e-9};
}

// --tune: for the head dim of each case, the forward's (qv, nqb) and then the backward's nkb
// that run the case fastest (min of `reps` calls), each candidate checked against the
// OpenBLAS attention before it can win; the winners go to the tuned file (kernel_params.hpp).
int tune_attention(Device& dev, const std::vector<AttnCase>& cases, int reps) {
    ops::KernelParams kp = ops::kernel_params(dev);
    const ops::KernelParams base_kp = kp;
    int rc = 0;
    std::mt19937 rng(9);
    std::normal_distribution<float> nd(0.0f, 1.0f);
    for (const auto& c : cases) {
        std::vector<int32_t> cu{0};
        for (int32_t l : c.lens) cu.push_back(cu.back() + l);
        const int T = cu.back(), H = c.H, D = c.D, W = H * D;
        const float scale = 1.0f / std::sqrt(float(D));
        std::vector<float> hqkv(size_t(T) * 3 * W), hdo(size_t(T) * W);
        for (auto& x : hqkv) x = nd(rng);
        for (auto& x : hdo) x = nd(rng);
        Tensor qkv = Tensor::from_host(dev, {T, 3 * W}, hqkv),
               tdo = Tensor::from_host(dev, {T, W}, hdo);
        Tensor q = qkv.narrow(1, 0, W), k = qkv.narrow(1, W, W), v = qkv.narrow(1, 2 * W, W);
        auto seg = ops::attention_segments(dev, cu);
        Baseline base{cu, H, D, scale, {}, {}, {}};
        std::vector<float> bo(size_t(T) * W), blse(size_t(T) * H), bdqkv(size_t(T) * 3 * W);
        base.fwd(hqkv, bo, blse);
        base.bwd(hqkv, bo, blse, hdo, bdqkv);
        Tensor o = Tensor::empty(dev, {T, W}), lse = Tensor::empty(dev, {T, H});
        Tensor dqkv = Tensor::empty(dev, {T, 3 * W});
        Tensor dq = dqkv.narrow(1, 0, W), dk = dqkv.narrow(1, W, W), dv = dqkv.narrow(1, 2 * W, W);
        double ref_o = 0, ref_g = 0;
        for (float x : bo) ref_o = std::max(ref_o, double(std::fabs(x)));
        for (float x : bdqkv) ref_g = std::max(ref_g, double(std::fabs(x)));
        // min time of reps calls of f, or -1 when the result disagrees with the baseline
        auto timed = [&](bool bwd) {
            auto call = [&] {
                if (bwd) ops::attention_bwd_into(q, k, v, o, lse, tdo, seg, H, scale, dq, dk, dv);
                else ops::attention_fwd_into(q, k, v, seg, H, scale, o, lse);
                dev.finish();
            };
            call();  // builds the program
            double best = 1e30;
            for (int r = 0; r < reps; ++r) {
                const double t0 = now_s();
                call();
                best = std::min(best, now_s() - t0);
            }
            auto d = bwd ? max_diff(dqkv.to_host(), bdqkv) : max_diff(o.to_host(), bo);
            const bool ok = d.second && d.first <= 1e-4 * std::max(1.0, bwd ? ref_g : ref_o);
            return ok ? best * 1e3 : -1.0;
        };
        auto report = [&](const char* pass, const ops::KernelParams& p, double ms) {
            (void)p;
            std::printf(
                "{\"bench\":\"attention-tune\",\"case\":\"%s\",\"pass\":\"%s\","
                "\"head_dim\":%d,\"params\":\"%s\",\"ms\":%.3f,\"ok\":%s,"
                "\"load1\":%.2f}\n",
                c.name.c_str(), pass, D, ops::attention_params_desc(dev, D).c_str(), ms,
                ms > 0 ? "true" : "false", load_average());
            std::fflush(stdout);
        };
        // The fastest checked candidate of `cands` for one pass becomes kp.
        auto pick = [&](bool bwd, const std::vector<ops::KernelParams>& cands) {
            double best = 1e30;
            ops::KernelParams win = kp;
            for (const auto& t : cands) {
                ops::set_kernel_params(dev, t);
                const double ms = timed(bwd);
                report(bwd ? "bwd" : "fwd", t, ms);
                if (ms < 0) rc = 1;
                if (ms > 0 && ms < best) best = ms, win = t;
            }
            kp = win;
            ops::set_kernel_params(dev, kp);
        };
        std::vector<ops::KernelParams> fwd_cands, bwd_cands;
        for (int qv : {1, 2})
            for (int nqb : {4, 8, 16}) {
                fwd_cands.push_back(kp);
                fwd_cands.back().attn_qv = qv;
                fwd_cands.back().attn_nqb[D] = nqb;
            }
        pick(false, fwd_cands);
        ops::attention_fwd_into(q, k, v, seg, H, scale, o, lse);  // the backward's O and lse
        dev.finish();
        for (int nkb : {2, 4, 8}) {
            bwd_cands.push_back(kp);
            bwd_cands.back().attn_nkb[D] = nkb;
        }
        pick(true, bwd_cands);
    }
    const std::string path = ops::store_tuned_params(dev, kp);
    std::printf(
        "{\"bench\":\"attention-tune\",\"winner\":true,\"qv\":%d,\"table_qv\":%d,"
        "\"stored\":\"%s\",\"load1\":%.2f}\n",
        kp.attn_qv, base_kp.attn_qv, path.c_str(), load_average());
    return rc;
}

}  // namespace

int bench_attention(int argc, char** argv) {
    std::vector<AttnCase> cases;
    std::vector<std::string> passes;
    int reps = 3, device_index = -1;
    bool quick = false, torch = false, tune = false, cold = false;
    std::string torch_python = "python3";
    if (const auto e = env::text(env::Knob::kBenchTorchPython)) torch_python = *e;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--reps" && i + 1 < argc) {
            reps = std::max(1, std::atoi(argv[++i]));
        } else if (a == "--quick") {
            quick = true;
        } else if (a == "--device" && i + 1 < argc) {
            device_index = std::atoi(argv[++i]);
        } else if (a == "--torch") {
            torch = true;
        } else if (a == "--tune") {
            tune = true;
        } else if (a == "--cold") {
            cold = true;
        } else if (a == "--torch-python" && i + 1 < argc) {
            torch = true;
            torch_python = argv[++i];
        } else if (a == "--pass" && i + 1 < argc) {
            std::string p = argv[++i];
            RPF_CHECK(p == "fwd" || p == "bwd", "attention bench: --pass wants fwd or bwd, got '",
                      p, "'");
            passes.push_back(p);
        } else if (a == "--case" && i + 1 < argc) {
            std::string c = argv[++i];
            bool found = false;
            for (const auto& k : all_cases())
                if (k.name == c) cases.push_back(k), found = true;
            RPF_CHECK(found, "attention bench: unknown case '", c,
                      "' (cases: global, global-h2, global-h8, part, ptv3-h2, ptv3-h32)");
        } else {
            RPF_CHECK(
                false, "attention bench: unknown option '", a,
                "' (options: --case NAME, --pass fwd|bwd, --reps N, --quick, --device N, --torch, "
                "--torch-python PATH, --tune, --cold)");
        }
    }
    if (cases.empty()) cases = all_cases();
    if (passes.empty()) passes = {"fwd", "bwd"};
    if (cold) {  // first calls from source: no rpf-cl binary cache, no PoCL kernel cache
        setenv("RPF_CL_CACHE_DIR", "off", 1);
        setenv("POCL_KERNEL_CACHE", "0", 1);
    }
    Device dev(device_index);
    const bool env_unset = openblas_env_unset();
    const ops::AttnVariant var = ops::attention_default_variant(dev);
    const char* variant = var == ops::AttnVariant::kGpu   ? "gpu"
                          : var == ops::AttnVariant::kCpu ? "cpu"
                                                          : "cpu-fused";
    if (tune) {
        if (cases.size() == all_cases().size()) {  // default: one case per head dim
            cases.clear();
            for (const auto& k : all_cases())
                if (k.name == "global-h8" || k.name == "ptv3-h2") cases.push_back(k);
        }
        return tune_attention(dev, cases, reps);
    }
    const Peak peak = measure_peak(dev);
    const GemmRate gemm_start = gemm_rate(dev, 5000, 512, 1536, 3);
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
        const std::string shape = std::to_string(c.lens.size()) + "x" + std::to_string(c.lens[0]) +
                                  "x" + std::to_string(H) + "x" + std::to_string(D);
        Tensor o = Tensor::empty(dev, {T, W}), lse = Tensor::empty(dev, {T, H});
        Tensor dqkv = Tensor::empty(dev, {T, 3 * W});
        Tensor dq = dqkv.narrow(1, 0, W), dk = dqkv.narrow(1, W, W), dv = dqkv.narrow(1, 2 * W, W);
        dev.finish();
        bool have_base_fwd = false;
        for (const auto& pass : passes) {
            const bool bwd = pass == "bwd";
            const double flop = (bwd ? 10.0 : 4.0) * sum_len2 * D * H;
            auto run_ours = [&] {
                if (bwd) ops::attention_bwd_into(q, k, v, o, lse, tdo, seg, H, scale, dq, dk, dv);
                else ops::attention_fwd_into(q, k, v, seg, H, scale, o, lse);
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
            const TorchResult tr = torch ? run_torch(torch_python, c, pass, reps) : TorchResult{};
            // our GEMM in the same minute as this case (the start-of-run rate is in gemm_start)
            const GemmRate gr = gemm_rate(dev, 5000, 512, 1536, 2);
            const double gemm_gflops = gr.wall;
            const int built0 = dev.programs_compiled();
            double t0 = now_s();
            run_ours();
            const double first = now_s() - t0;
            const int first_built = dev.programs_compiled() - built0;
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
            const double cpu_rate = flop / *std::min_element(cpu.begin(), cpu.end()) * 1e-9;
            std::printf(
                "{\"bench\":\"attention\",\"case\":\"%s-%s\",\"pass\":\"%s\",\"shape\":\"%s\","
                "\"T\":%d,\"heads\":%d,\"head_dim\":%d,\"device\":\"%s\",\"variant\":\"%s\","
                "\"params\":\"%s\","
                "\"ms\":%.3f,\"gflops\":%.1f,\"ms_median\":%.3f,\"cpu_ms\":%.3f,\"first_ms\":%.3f,"
                "\"first_call_programs_compiled\":%d,\"first_call_cache\":\"%s\","
                "\"baseline\":\"openblas-attention\",\"baseline_ms\":%.3f,"
                "\"baseline_gflops\":%.1f,\"baseline_ms_median\":%.3f,\"ratio\":%.3f,"
                "\"flops\":\"%s\",\"stat\":\"min of %d rounds%s\",\"openblas_env_unset\":%s,"
                "\"max_abs_err\":%.3g,\"ok\":%s,\"gemm_gflops\":%.1f,\"gemm_share\":%.3f,"
                "\"gflops_per_cpu_s\":%.1f,\"gemm_gflops_per_cpu_s\":%.1f,\"gemm_share_cpu\":%.3f,"
                "\"gemm_gflops_run_start\":%.1f,"
                "\"torch_impl\":\"%s\",\"torch_version\":\"%s\",\"torch_ms\":%.3f,"
                "\"torch_ratio\":%.3f%s}\n",
                c.name.c_str(), pass.c_str(), pass.c_str(), shape.c_str(), T, H, D,
                dev.info().name.c_str(), variant, ops::attention_params_desc(dev, D).c_str(), ms,
                flop / ms * 1e-6, median(ours) * 1e3,
                *std::min_element(cpu.begin(), cpu.end()) * 1e3, first * 1e3, first_built,
                cold ? "off (cold)" : "as found", bms, flop / bms * 1e-6, median(blas) * 1e3,
                bms / ms, bwd ? "10*sum(len^2)*D*H" : "4*sum(len^2)*D*H", reps,
                quick ? ", baseline once" : "", env_unset ? "true" : "false", err,
                ok ? "true" : "false", gemm_gflops, flop / ms * 1e-6 / gemm_gflops, cpu_rate,
                gr.cpu, cpu_rate / gr.cpu, gemm_start.wall, tr.impl.c_str(), tr.version.c_str(),
                tr.ms, tr.ms > 0 ? tr.ms / ms : -1.0, peak_fields(peak, flop / ms * 1e-6).c_str());
            std::fflush(stdout);
        }
    }
    return rc;
}

RPF_BENCH("attention", "varlen multi-head attention fwd/bwd vs OpenBLAS attention",
          bench_attention);

}  // namespace rpf::bench
