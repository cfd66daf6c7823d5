// GEMM family against the double reference: raw strided gemm() at awkward sizes (1, 7, 93, 513,
// 5000) with both transposes, general strides, batches, alpha/beta and bias, K split over
// launches, guard bands and untouched row padding; both kernel variants (CPU and,
// forced, GPU); Tensor-level matmul; linear forward and backward (reference backward checked
// by finite differences first, then the device backward against it); the packed-weight cache
// (a parameter is packed once per write: every write path invalidates it); bad-input errors.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdlib>
#include <cstring>

#include "host/autograd.hpp"
#include "host/derived_cache.hpp"
#include "host/ops/elementwise.hpp"
#include "host/ops/matmul.hpp"
#include "host/ops/optim.hpp"
#include "host/ops/random.hpp"
#include "tests/op_cases.hpp"
#include "tests/ref/matmul.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using namespace rpf::test;

namespace {

constexpr uint32_t kPatternBits = 0x7fa5a5a5u;  // ref_support's guard fill (a NaN)

struct Case {
    int64_t batch, m, n, k;
    bool ta, tb;    // A stored (K, M) / B stored (N, K)
    int a_general;  // 1: A read with two non-unit strides
    bool share_b;   // b_bs = 0
    float alpha, beta;
    bool bias;
};

std::string case_str(const Case& c, ops::GemmVariant v) {
    return detail::concat_message(v == ops::GemmVariant::kGpu ? "gpu" : "cpu", " b", c.batch, " m",
                                  c.m, " n", c.n, " k", c.k, c.ta ? " tA" : "", c.tb ? " tB" : "",
                                  c.a_general ? " genA" : "", c.share_b ? " sharedB" : "", " alpha",
                                  c.alpha, " beta", c.beta, c.bias ? " bias" : "");
}

void run_case(const Case& c, ops::GemmVariant variant, uint64_t seed) {
    Device& dev = device();
    const int64_t pad = 3;  // padding of every leading dimension
    // A: (M, K) rows of K+pad, or stored (K, M) rows of M+pad; general: every 2nd element.
    int64_t a_rs, a_ks, a_bs, a_n;
    if (c.a_general) {
        a_rs = 2 * (c.k + pad);
        a_ks = 2;
        a_bs = c.m * a_rs;
    } else if (c.ta) {
        a_rs = 1;
        a_ks = c.m + pad;
        a_bs = c.k * a_ks;
    } else {
        a_rs = c.k + pad;
        a_ks = 1;
        a_bs = c.m * a_rs;
    }
    a_n = c.batch * a_bs;
    int64_t b_ks, b_ns, b_bs;
    if (c.tb) {
        b_ks = 1;
        b_ns = c.k + pad;
        b_bs = c.n * b_ns;
    } else {
        b_ks = c.n + pad;
        b_ns = 1;
        b_bs = c.k * b_ks;
    }
    int64_t b_n = (c.share_b ? 1 : c.batch) * b_bs;
    if (c.share_b) b_bs = 0;
    int64_t c_rs = c.n + pad, c_bs = c.m * c_rs, c_n = c.batch * c_bs;

    auto ha = randu(a_n, seed), hb = randu(b_n, seed + 1), hbias = randu(c.n, seed + 2);
    Tensor ta = Tensor::from_host(dev, {a_n}, ha), tb = Tensor::from_host(dev, {b_n}, hb);
    Tensor tbias = Tensor::from_host(dev, {c.n}, hbias);
    Guarded out(dev, {c_n});
    // C starts as the guard pattern (NaN) in the padding; data columns get values if beta != 0.
    std::vector<float> hc(c_n);
    {
        float pat;
        std::memcpy(&pat, &kPatternBits, 4);
        std::fill(hc.begin(), hc.end(), pat);
        if (c.beta != 0.0f) {
            auto init = randu(c_n, seed + 3);
            for (int64_t z = 0; z < c.batch; ++z)
                for (int64_t i = 0; i < c.m; ++i)
                    for (int64_t j = 0; j < c.n; ++j) {
                        int64_t o = z * c_bs + i * c_rs + j;
                        hc[o] = init[o];
                    }
        }
        out.tensor().write_host(hc);
    }
    ops::GemmArgs g;
    g.batch = c.batch;
    g.m = c.m;
    g.n = c.n;
    g.k = c.k;
    g.a = ta.buffer();
    g.a_rs = a_rs;
    g.a_ks = a_ks;
    g.a_bs = a_bs;
    g.b = tb.buffer();
    g.b_ks = b_ks;
    g.b_ns = b_ns;
    g.b_bs = b_bs;
    g.c = out.tensor().buffer();
    g.c_off = out.tensor().offset();
    g.c_rs = c_rs;
    g.c_bs = c_bs;
    if (c.bias) g.bias = tbias.buffer();
    g.alpha = c.alpha;
    g.beta = c.beta;
    g.variant = variant;
    ops::gemm(dev, g);

    std::vector<double> ref_c = to_double(hc);
    std::vector<double> no_bias;
    ref::gemm(c.batch, c.m, c.n, c.k, to_double(ha), a_rs, a_ks, a_bs, to_double(hb), b_ks, b_ns,
              b_bs, ref_c, c_rs, c_bs, c.bias ? to_double(hbias) : no_bias, c.alpha, c.beta);
    std::vector<float> got = out.tensor().to_host();
    std::vector<float> got_data;
    std::vector<double> ref_data;
    bool pad_intact = true;
    for (int64_t z = 0; z < c.batch; ++z)
        for (int64_t i = 0; i < c.m; ++i)
            for (int64_t j = 0; j < c_rs; ++j) {
                int64_t o = z * c_bs + i * c_rs + j;
                if (j < c.n) {
                    got_data.push_back(got[o]);
                    ref_data.push_back(ref_c[o]);
                } else {
                    uint32_t bits;
                    std::memcpy(&bits, &got[o], 4);
                    pad_intact = pad_intact && bits == kPatternBits;
                }
            }
    double kk = static_cast<double>(c.k);
    Tol tol{1e-5 + 2e-7 * kk * std::fabs(c.alpha), 1e-4};
    std::string what = case_str(c, variant);
    RPF_CHECK_CLOSE(got_data, ref_data, tol, what);
    INFO(what);
    CHECK(pad_intact);
    CHECK(out.guards_intact());
}

const ops::GemmVariant kVariants[] = {ops::GemmVariant::kCpu, ops::GemmVariant::kGpu};

}  // namespace

TEST_CASE("gemm: awkward sizes, transposes, strides, both variants") {
    const int64_t sizes[][3] = {{1, 1, 1},    {7, 7, 7},    {93, 7, 513}, {513, 93, 7},
                                {7, 513, 93}, {93, 93, 93}, {1, 93, 7},   {5000, 17, 33}};
    uint64_t seed = 10;
    for (auto v : kVariants)
        for (auto& s : sizes)
            for (int t = 0; t < 4; ++t) {
                Case c{1, s[0], s[1], s[2], (t & 1) != 0, (t & 2) != 0,
                       0, false, 1.0f, 0.0f, false};
                run_case(c, v, seed++);
            }
}

TEST_CASE("gemm: general A strides, batches, shared B") {
    uint64_t seed = 100;
    for (auto v : kVariants) {
        run_case({1, 93, 37, 45, false, false, 1, false, 1.0f, 0.0f, false}, v, seed++);
        run_case({3, 29, 40, 17, false, false, 0, false, 1.0f, 0.0f, false}, v, seed++);
        run_case({3, 29, 40, 17, true, true, 0, true, 1.0f, 0.0f, false}, v, seed++);
        run_case({2, 7, 513, 9, false, true, 1, true, 1.0f, 0.0f, false}, v, seed++);
    }
}

TEST_CASE("gemm: A read in place through its strides (RPF_GEMM_A=direct)") {
    // By default a transposed or general A is packed first; the in-place modes stay correct.
    setenv("RPF_GEMM_A", "direct", 1);
    uint64_t seed = 150;
    try {
        run_case({2, 29, 40, 17, true, false, 0, false, 1.0f, 0.0f, true},
                 ops::GemmVariant::kCpu, seed++);
        run_case({1, 93, 37, 45, false, true, 1, false, 0.5f, 1.0f, false},
                 ops::GemmVariant::kCpu, seed++);
    } catch (...) {
        unsetenv("RPF_GEMM_A");
        throw;
    }
    unsetenv("RPF_GEMM_A");
}

TEST_CASE("gemm: alpha, beta accumulate, bias epilogue, K split") {
    uint64_t seed = 200;
    for (auto v : kVariants)
        for (bool bias : {false, true}) {
            run_case({1, 93, 45, 37, false, true, 0, false, 1.0f, 0.0f, bias}, v, seed++);
            run_case({2, 13, 40, 29, true, false, 0, false, 0.5f, 1.0f, bias}, v, seed++);
            run_case({2, 9, 20, 1025, true, false, 0, false, 0.5f, 1.0f, bias}, v, seed++);
        }
    // K > 768 makes the CPU variant split K over launches: beta applies on the first chunk only,
    // the bias on the last only.
    for (auto v : kVariants) {
        run_case({1, 37, 45, 1700, false, false, 0, false, 1.0f, 0.0f, false}, v, seed++);
        run_case({1, 37, 45, 1700, true, true, 0, false, -0.7f, 0.5f, true}, v, seed++);
        run_case({2, 9, 20, 1025, false, true, 0, false, 1.0f, 1.0f, true}, v, seed++);
    }
    // ... and with K chunks of ~570, N is split into launches of 768 columns as well.
    run_case({1, 9, 1601, 1700, false, true, 0, false, 1.0f, 0.5f, true}, ops::GemmVariant::kCpu,
             seed++);
}

TEST_CASE("gemm: the AVX-512 register block (float16, 12x32) computes the same") {
    // Forced on any CPU device through RPF_GEMM_VW; on AVX2 it spills (slow to build and run)
    // but must be exact. One case covers batch, partial tiles, K split, beta and bias; the
    // second a transposed A (dy^T of dW), packed by gemm_pack_a's full-tile vector copy for
    // MR = 12 (two full tiles of 25 rows, one partial).
    setenv("RPF_GEMM_VW", "16", 1);
    uint64_t seed = 250;
    try {
        run_case({2, 25, 70, 1100, false, true, 0, true, 0.5f, 1.0f, true},
                 ops::GemmVariant::kCpu, seed++);
        run_case({2, 25, 70, 1100, true, false, 0, false, 0.5f, 1.0f, true},
                 ops::GemmVariant::kCpu, seed++);
    } catch (...) {
        unsetenv("RPF_GEMM_VW");
        throw;
    }
    unsetenv("RPF_GEMM_VW");
}

TEST_CASE("matmul on tensors: transposes, views and batches") {
    Device& dev = device();
    struct MCase {
        Shape a, b;
        bool ta, tb;
    };
    std::vector<MCase> cases = {
        {{7, 93}, {93, 5}, false, false},       {{93, 7}, {93, 5}, true, false},
        {{7, 93}, {5, 93}, false, true},        {{93, 7}, {5, 93}, true, true},
        {{3, 13, 9}, {3, 9, 11}, false, false}, {{3, 9, 13}, {9, 11}, true, false},
        {{2, 13, 9}, {2, 11, 9}, false, true}};
    uint64_t seed = 300;
    for (auto& c : cases) {
        auto ha = randn(shape_numel(c.a), seed++), hb = randn(shape_numel(c.b), seed++);
        Tensor a = Tensor::from_host(dev, c.a, ha), b = Tensor::from_host(dev, c.b, hb);
        Tensor out = ops::matmul(a, b, c.ta, c.tb);
        int da = static_cast<int>(c.a.size()), db = static_cast<int>(c.b.size());
        int64_t batch = da == 3 ? c.a[0] : 1;
        int64_t m = c.ta ? c.a[da - 1] : c.a[da - 2], k = c.ta ? c.a[da - 2] : c.a[da - 1];
        int64_t n = c.tb ? c.b[db - 2] : c.b[db - 1];
        int64_t a_rs = c.ta ? 1 : k, a_ks = c.ta ? m : 1;
        int64_t b_ks = c.tb ? 1 : n, b_ns = c.tb ? k : 1;
        std::vector<double> ref(batch * m * n, 0.0), none;
        ref::gemm(batch, m, n, k, to_double(ha), a_rs, a_ks, m * k, to_double(hb), b_ks, b_ns,
                  db == 3 ? k * n : 0, ref, n, m * n, none, 1.0, 0.0);
        Shape want = da == 3 ? Shape{batch, m, n} : Shape{m, n};
        CHECK(out.shape() == want);
        RPF_CHECK_CLOSE(out.to_host(), ref, (Tol{1e-5, 1e-4}),
                        "matmul " << shape_str(c.a) << (c.ta ? "^T" : "") << " @ " << shape_str(c.b)
                                  << (c.tb ? "^T" : ""));
    }
    // a transposed view as input (strides (1, 7)) equals the explicit transpose flag
    auto h = randn(93 * 7, 7);
    Tensor a = Tensor::from_host(dev, {93, 7}, h);
    Tensor b = Tensor::from_host(dev, {93, 4}, randn(93 * 4, 8));
    auto r1 = ops::matmul(a.transpose(0, 1), b).to_host();
    auto r2 = ops::matmul(a, b, true, false).to_host();
    CHECK(r1 == r2);
}

TEST_CASE("linear forward with bias") {
    Device& dev = device();
    const int64_t dims[][3] = {{1, 7, 1}, {93, 513, 7}, {513, 93, 93}, {5000, 64, 48}};
    uint64_t seed = 400;
    for (auto& d : dims) {
        int64_t m = d[0], k = d[1], n = d[2];
        auto hx = randn(m * k, seed++), hw = randn(n * k, seed++, 0.1f), hb = randn(n, seed++);
        Tensor x = Tensor::from_host(dev, {m, k}, hx), w = Tensor::from_host(dev, {n, k}, hw),
               b = Tensor::from_host(dev, {n}, hb);
        Tensor y = ops::linear_fwd(x, w, b);
        CHECK(y.shape() == Shape{m, n});
        auto ref = ref::linear_fwd(to_double(hx), to_double(hw), to_double(hb), m, k, n);
        RPF_CHECK_CLOSE(y.to_host(), ref, (Tol{1e-5, 1e-4}),
                        "linear " << m << "x" << k << "x" << n);
    }
    // leading batch dims and no bias
    auto hx = randn(2 * 3 * 5, 1), hw = randn(4 * 5, 2);
    Tensor y = ops::linear_fwd(Tensor::from_host(dev, {2, 3, 5}, hx),
                               Tensor::from_host(dev, {4, 5}, hw), Tensor());
    CHECK(y.shape() == Shape{2, 3, 4});
    RPF_CHECK_CLOSE(y.to_host(), ref::linear_fwd(to_double(hx), to_double(hw), {}, 6, 5, 4),
                    (Tol{1e-5, 1e-4}), "linear 3-D input");
}

TEST_CASE("linear backward: reference by finite differences, device against reference") {
    // 1) the reference backward matches finite differences of L = sum(r * linear(x)).
    {
        int64_t m = 7, k = 5, n = 3;
        auto x = to_double(randn(m * k, 500)), w = to_double(randn(n * k, 501)),
             b = to_double(randn(n, 502)), r = to_double(randn(m * n, 503));
        auto loss = [&](const std::vector<double>& xx, const std::vector<double>& ww,
                        const std::vector<double>& bb) {
            auto y = ref::linear_fwd(xx, ww, bb, m, k, n);
            double s = 0;
            for (size_t i = 0; i < y.size(); ++i) s += y[i] * r[i];
            return s;
        };
        auto g = ref::linear_bwd(x, w, r, m, k, n);
        auto fx = finite_diff([&](const std::vector<double>& v) { return loss(v, w, b); }, x);
        auto fw = finite_diff([&](const std::vector<double>& v) { return loss(x, v, b); }, w);
        auto fb = finite_diff([&](const std::vector<double>& v) { return loss(x, w, v); }, b);
        RPF_CHECK_CLOSE(to_float(g.dx), fx, (Tol{1e-6, 1e-5}), "ref dx vs finite differences");
        RPF_CHECK_CLOSE(to_float(g.dw), fw, (Tol{1e-6, 1e-5}), "ref dw vs finite differences");
        RPF_CHECK_CLOSE(to_float(g.db), fb, (Tol{1e-6, 1e-5}), "ref db vs finite differences");
    }
    // 2) device dx, accumulated dw and db against the reference at awkward sizes.
    Device& dev = device();
    const int64_t dims[][3] = {
        {1, 7, 1}, {93, 7, 513}, {513, 93, 7}, {5000, 33, 20}, {1000, 24, 40}};
    uint64_t seed = 600;
    for (auto& d : dims) {
        int64_t m = d[0], k = d[1], n = d[2];
        auto hx = randn(m * k, seed++), hw = randn(n * k, seed++), hdy = randn(m * n, seed++);
        auto hdw0 = randn(n * k, seed++), hdb0 = randn(n, seed++);
        Tensor x = Tensor::from_host(dev, {m, k}, hx), w = Tensor::from_host(dev, {n, k}, hw),
               dy = Tensor::from_host(dev, {m, n}, hdy);
        Tensor dw = Tensor::from_host(dev, {n, k}, hdw0), db = Tensor::from_host(dev, {n}, hdb0);
        Tensor dx = ops::linear_bwd(x, w, dy, &dw, &db);
        auto g = ref::linear_bwd(to_double(hx), to_double(hw), to_double(hdy), m, k, n);
        for (int64_t i = 0; i < n * k; ++i) g.dw[i] += hdw0[i];
        for (int64_t i = 0; i < n; ++i) g.db[i] += hdb0[i];
        std::string what = detail::concat_message(m, "x", k, "x", n);
        double tm = static_cast<double>(m);
        RPF_CHECK_CLOSE(dx.to_host(), g.dx, (Tol{1e-5, 1e-4}), "dx " << what);
        RPF_CHECK_CLOSE(dw.to_host(), g.dw, (Tol{1e-5 + 3e-7 * tm, 1e-4}), "dw " << what);
        RPF_CHECK_CLOSE(db.to_host(), g.db, (Tol{1e-5 + 3e-7 * tm, 1e-4}), "db " << what);
    }
    // grad_beta = 0 overwrites (no accumulation), want_dx = false returns nothing
    Tensor x = Tensor::from_host(dev, {9, 4}, randn(36, 700));
    Tensor w = Tensor::from_host(dev, {3, 4}, randn(12, 701));
    auto hdy = randn(27, 702);
    Tensor dy = Tensor::from_host(dev, {9, 3}, hdy);
    Tensor dw = Tensor::full(dev, {3, 4}, 1e6f), db = Tensor::full(dev, {3}, 1e6f);
    Tensor dx = ops::linear_bwd(x, w, dy, &dw, &db, false, 0.0f);
    CHECK(!dx.defined());
    auto g =
        ref::linear_bwd(to_double(x.to_host()), to_double(w.to_host()), to_double(hdy), 9, 4, 3);
    RPF_CHECK_CLOSE(dw.to_host(), g.dw, (Tol{1e-5, 1e-4}), "dw overwrite");
    RPF_CHECK_CLOSE(db.to_host(), g.db, (Tol{1e-5, 1e-4}), "db overwrite");
}

TEST_CASE("linear: a parameter's packed B is reused until the weight is written") {
    Device& dev = device();
    const bool cpu =
        ops::gemm_default_variant(dev) == ops::GemmVariant::kCpu && derived_cache::enabled();
    const int64_t m = 93, k = 37, n = 45;  // tails in every dim of both register blocks
    auto hx = randn(m * k, 900), hdy = randn(m * n, 901);
    Tensor x = Tensor::from_host(dev, {m, k}, hx), dy = Tensor::from_host(dev, {m, n}, hdy);
    const size_t base = derived_cache::entries();
    // y = x w^T and dx = dy w against the double reference of the weights now on the device.
    auto check = [&](const Tensor& w, const char* what) {
        auto hw = to_double(w.to_host());
        RPF_CHECK_CLOSE(ops::linear_fwd(x, w, Tensor()).to_host(),
                        ref::linear_fwd(to_double(hx), hw, {}, m, k, n), (Tol{1e-5, 1e-4}),
                        "linear fwd, " << what);
        auto g = ref::linear_bwd(to_double(hx), hw, to_double(hdy), m, k, n);
        RPF_CHECK_CLOSE(ops::linear_bwd(x, w, dy, nullptr, nullptr).to_host(), g.dx,
                        (Tol{1e-5, 1e-4}), "linear dx, " << what);
    };
    {
        ag::ParamStore ps;
        Tensor& w = ps.add("w", Tensor::from_host(dev, {n, k}, randn(n * k, 902)))->value;
        CHECK(derived_cache::marked(w.buffer()) == derived_cache::enabled());
        check(w, "first call");
        if (cpu) CHECK(derived_cache::entries() == base + 2);  // x w^T and dy w layouts
        const uint64_t v0 = derived_cache::version(w.buffer());
        check(w, "cached");
        if (cpu) CHECK(derived_cache::entries() == base + 2);
        CHECK(derived_cache::version(w.buffer()) == v0);
        w.write_host(randn(n * k, 903));
        if (cpu) CHECK(derived_cache::entries() == base);
        CHECK(derived_cache::version(w.buffer()) == v0 + (cpu ? 1 : 0));
        check(w, "after write_host");
        // an optimizer step (large lr, so the weights move)
        Tensor g = Tensor::from_host(dev, {n, k}, randn(n * k, 904));
        Tensor m1 = Tensor::zeros(dev, {n, k}), m2 = Tensor::zeros(dev, {n, k});
        auto before = w.to_host();
        ops::adamw_step(w, g, m1, m2, ops::AdamWConfig{}, 0.5f, 1);
        CHECK(w.to_host() != before);
        if (cpu) CHECK(derived_cache::entries() == base);
        check(w, "after adamw_step");
        w.copy_from(Tensor::from_host(dev, {n, k}, randn(n * k, 905)));
        check(w, "after copy_from");
        Tensor wt = Tensor::from_host(dev, {k, n}, randn(n * k, 906)).transpose(0, 1);
        w.copy_from(wt);  // strided source: the other copy kernel
        check(w, "after a strided copy_from");
        dev.fill_zero(w.buffer(), 0, 4 * 5);  // first five weights
        check(w, "after fill_zero");
        ops::axpy_(w, 0.5f, Tensor::from_host(dev, {n, k}, randn(n * k, 909)));  // EMA update
        check(w, "after axpy_");
        ops::rand_normal_(w, 7, 0, 0.0f, 1.0f);  // re-initialization
        check(w, "after rand_normal_");
    }
    // released: the entries go; a fresh weight that gets the same pooled cl_mem is repacked.
    CHECK(derived_cache::entries() == base);
    {
        ag::ParamStore ps;
        Tensor& w = ps.add("w", Tensor::from_host(dev, {n, k}, randn(n * k, 907)))->value;
        check(w, "a new parameter in a reused buffer");
    }
    // a tensor that is not a parameter is never cached
    Tensor plain = Tensor::from_host(dev, {n, k}, randn(n * k, 908));
    check(plain, "not a parameter");
    CHECK(derived_cache::entries() == base);
    CHECK_FALSE(derived_cache::marked(plain.buffer()));
}

TEST_CASE("gemm and linear reject bad input with messages naming the op and shapes") {
    Device& dev = device();
    Tensor a = Tensor::zeros(dev, {4, 5}), b = Tensor::zeros(dev, {6, 7});
    CHECK_THROWS_WITH_AS(ops::matmul(a, b), doctest::Contains("matmul: inner sizes differ"), Error);
    Tensor w = Tensor::zeros(dev, {3, 6});
    CHECK_THROWS_WITH_AS(ops::linear_fwd(a, w, Tensor()), doctest::Contains("linear_fwd"), Error);
    Tensor w2 = Tensor::zeros(dev, {3, 5}), bias = Tensor::zeros(dev, {4});
    CHECK_THROWS_WITH_AS(ops::linear_fwd(a, w2, bias), doctest::Contains("bias must be (3)"),
                         Error);
    ops::GemmArgs g;
    g.m = 0;
    g.n = 3;
    g.k = 2;
    CHECK_THROWS_WITH_AS(ops::gemm(dev, g), doctest::Contains("gemm: every size must be >= 1"),
                         Error);
    Tensor buf = Tensor::zeros(dev, {64});
    ops::GemmArgs o;
    o.batch = 2;
    o.m = o.n = o.k = 2;
    o.a = o.b = o.c = buf.buffer();
    o.a_rs = o.b_ks = o.c_rs = 2;
    o.c_bs = 2;  // second batch's C overlaps the first
    CHECK_THROWS_WITH_AS(ops::gemm(dev, o), doctest::Contains("overlap"), Error);
    Tensor dy = Tensor::zeros(dev, {5, 3});
    CHECK_THROWS_WITH_AS(ops::linear_bwd(a, w2, dy, nullptr, nullptr),
                         doctest::Contains("different row counts"), Error);
}

TEST_CASE("gemm at the benchmarked shapes (tests/op_cases.hpp): linear forward and backward") {
    // rpf-bench gemm runs these (K, N) at the bench's M; the test at test_m rows.
    Device& dev = device();
    uint64_t seed = 900;
    for (const auto& c : cases::gemm()) {
        const int64_t m = c.test_m, k = c.k, n = c.n;
        CAPTURE(c.name);
        auto hx = randu(m * k, seed++, -1.0f, 1.0f), hw = randu(n * k, seed++, -1.0f, 1.0f),
             hdy = randu(m * n, seed++, -1.0f, 1.0f);
        Tensor x = Tensor::from_host(dev, {m, k}, hx), w = Tensor::from_host(dev, {n, k}, hw),
               dy = Tensor::from_host(dev, {m, n}, hdy);
        const auto ty = cases::Gemm::tol(k), tdx = cases::Gemm::tol(n), tdw = cases::Gemm::tol(m);
        INFO(ty.why);
        RPF_CHECK_CLOSE(ops::linear_fwd(x, w, Tensor()).to_host(),
                        ref::linear_fwd(to_double(hx), to_double(hw), {}, m, k, n),
                        (Tol{ty.atol, ty.rtol}), c.name << " y = x w^T");
        Tensor dw = Tensor::zeros(dev, {n, k});
        Tensor dx = ops::linear_bwd(x, w, dy, &dw, nullptr);
        auto rg = ref::linear_bwd(to_double(hx), to_double(hw), to_double(hdy), m, k, n);
        RPF_CHECK_CLOSE(dx.to_host(), rg.dx, (Tol{tdx.atol, tdx.rtol}), c.name << " dx = dy w");
        RPF_CHECK_CLOSE(dw.to_host(), rg.dw, (Tol{tdw.atol, tdw.rtol}), c.name << " dw = dy^T x");
    }
}
