// Varlen multi-head attention against the double reference in tests/ref/attention.*: forward
// (O, logsumexp) on unequal segments (lengths 0, 1, 7, ..., 2000; T = 1 .. 5000), head dims 16
// and 64 on long segments and every head dim of the sweep (1, 3, 8, 16, 17, 24, 32, 48, 64,
// 80, 96, 128, 256) on short ones with tails in every blocked dimension, packed qkv and
// separately strided q/k/v, all kernel variants (CPU lanes, CPU lanes with the fused backward,
// GPU local memory) on whatever device runs the tests, guard bands, NaN propagation; the
// reference backward by finite differences; the device backward against the reference
// backward; the device gradient by finite differences of the device forward at odd head dims.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>

#include "host/ops/attention.hpp"
#include "host/ops/kernel_params.hpp"
#include "tests/op_cases.hpp"
#include "tests/ref/attention.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::at_offset;
using test::dot;
using test::Tol;
using Vec = std::vector<double>;
using ops::AttnVariant;

namespace {

struct Case {
    std::vector<int32_t> lens;
    int H, D;
};
// T = 1, 7, 93, 513, 5000 with segments of unequal length, including 0 and 1.
const Case kCases[] = {
    {{1}, 2, 16},           {{7}, 3, 64},
    {{40, 1, 52}, 2, 16},   {{93, 0, 1, 7, 412}, 2, 64},
    {{17, 33, 463}, 1, 16}, {{1, 2000, 999, 2000}, 1, 16},
    {{600, 33}, 1, 64},  // fused backward: 5 key groups of one 128-key pass on the long segment
};
const AttnVariant kVariants[] = {AttnVariant::kCpu, AttnVariant::kCpuFused, AttnVariant::kGpu};
const char* variant_name(AttnVariant v) {
    return v == AttnVariant::kCpu ? "cpu" : v == AttnVariant::kGpu ? "gpu" : "cpu-fused";
}

std::vector<int32_t> offsets(const std::vector<int32_t>& lens) {
    std::vector<int32_t> cu{0};
    for (int32_t l : lens) cu.push_back(cu.back() + l);
    return cu;
}

// Column block [c0, c0 + w) of a row-major (T, width) host matrix, as doubles.
Vec columns(const std::vector<float>& m, int T, int width, int c0, int w) {
    Vec out(size_t(T) * w);
    for (int t = 0; t < T; ++t)
        for (int c = 0; c < w; ++c) out[size_t(t) * w + c] = m[size_t(t) * width + c0 + c];
    return out;
}

// Packed qkv (T, 3*H*D) with queries and keys scaled like QK-normed DiT inputs.
std::vector<float> make_qkv(int T, int H, int D, uint64_t seed) {
    auto qkv = test::randn(size_t(T) * 3 * H * D, seed, 1.5f);
    for (int t = 0; t < T; ++t)  // v at unit scale
        for (int c = 2 * H * D; c < 3 * H * D; ++c) qkv[size_t(t) * 3 * H * D + c] /= 1.5f;
    return qkv;
}

int total(const std::vector<int32_t>& lens) { return offsets(lens).back(); }

// One forward/backward problem on packed qkv: segments of `lens` tokens, H heads of D, scale
// 1/sqrt(D); qkv = make_qkv(seed) and dO = randn(seed + 100) on the host and on the device (at a
// non-zero buffer offset with `offset`, else from_host), the segments, and the double reference:
// dq, dk, dv, and O, logsumexp when `with_fwd`.
struct Problem {
    std::vector<int32_t> cu;
    int T, H, D, W;
    float scale;
    std::vector<float> qkv, dout;
    Tensor tqkv, tdo;
    ops::AttnSegments seg;
    Vec ro, rl, rdq, rdk, rdv;
    Tensor q() const { return tqkv.narrow(1, 0, W); }
    Tensor k() const { return tqkv.narrow(1, W, W); }
    Tensor v() const { return tqkv.narrow(1, 2 * W, W); }
};

Problem make_problem(Device& dev, const std::vector<int32_t>& lens, int H, int D, uint64_t seed,
                     bool offset, bool with_fwd) {
    Problem p;
    p.cu = offsets(lens);
    p.T = p.cu.back(), p.H = H, p.D = D, p.W = H * D;
    const int T = p.T, W = p.W;
    p.scale = 1.0f / std::sqrt(float(D));
    p.qkv = make_qkv(T, H, D, seed);
    p.dout = test::randn(size_t(T) * W, seed + 100);
    p.tqkv = offset ? at_offset(dev, {T, 3 * W}, p.qkv) : Tensor::from_host(dev, {T, 3 * W}, p.qkv);
    p.tdo = offset ? at_offset(dev, {T, W}, p.dout) : Tensor::from_host(dev, {T, W}, p.dout);
    p.seg = ops::attention_segments(dev, p.cu);
    const Vec q = columns(p.qkv, T, 3 * W, 0, W), k = columns(p.qkv, T, 3 * W, W, W),
              v = columns(p.qkv, T, 3 * W, 2 * W, W);
    if (with_fwd) ref::attention_fwd(q, k, v, p.cu, H, D, p.scale, &p.ro, &p.rl);
    ref::attention_bwd(q, k, v, test::to_double(p.dout), p.cu, H, D, p.scale, &p.rdq, &p.rdk,
                       &p.rdv);
    return p;
}

}  // namespace

TEST_CASE("attention forward matches the reference on packed qkv, all variants") {
    Device& dev = test::device();
    for (const auto& c : kCases) {
        const auto cu = offsets(c.lens);
        const int T = cu.back(), H = c.H, D = c.D, W = H * D;
        const float scale = 1.0f / std::sqrt(float(D));
        auto qkv = make_qkv(T, H, D, 100 + T);
        Tensor tqkv = at_offset(dev, {T, 3 * W}, qkv);
        auto seg = ops::attention_segments(dev, cu);
        Vec ro, rl;
        ref::attention_fwd(columns(qkv, T, 3 * W, 0, W), columns(qkv, T, 3 * W, W, W),
                           columns(qkv, T, 3 * W, 2 * W, W), cu, H, D, scale, &ro, &rl);
        for (AttnVariant var : kVariants) {
            CAPTURE(T);
            CAPTURE(H);
            CAPTURE(D);
            CAPTURE(variant_name(var));
            test::Guarded o(dev, {T, W}), lse(dev, {T, H});
            ops::attention_fwd_into(tqkv.narrow(1, 0, W), tqkv.narrow(1, W, W),
                                    tqkv.narrow(1, 2 * W, W), seg, H, scale, o.tensor(),
                                    lse.tensor(), var);
            RPF_CHECK_CLOSE(o.tensor().to_host(), ro, (Tol{2e-5, 2e-4}), "o");
            RPF_CHECK_CLOSE(lse.tensor().to_host(), rl, (Tol{2e-5, 1e-5}), "lse");
            CHECK(o.guards_intact());
            CHECK(lse.guards_intact());
        }
    }
}

TEST_CASE("attention forward on separately strided q, k, v into a strided output") {
    Device& dev = test::device();
    const std::vector<int32_t> cu = offsets({5, 1, 30, 64});
    const int T = cu.back(), H = 2;
    for (int D : {16, 64}) {
        const int W = H * D;
        const float scale = 0.37f;  // any scale, not only 1/sqrt(D)
        auto hq = test::randn(size_t(T) * W, 1), hk = test::randn(size_t(T) * (W + 3), 2);
        auto hv = test::randn(size_t(T) * 2 * W, 3);
        Tensor q = Tensor::from_host(dev, {T, W}, hq);
        Tensor k = Tensor::from_host(dev, {T, W + 3}, hk).narrow(1, 3, W);
        Tensor v = Tensor::from_host(dev, {T, 2 * W}, hv).narrow(1, W, W);
        auto seg = ops::attention_segments(dev, cu);
        Vec ro, rl;
        ref::attention_fwd(columns(hq, T, W, 0, W), columns(hk, T, W + 3, 3, W),
                           columns(hv, T, 2 * W, W, W), cu, H, D, scale, &ro, &rl);
        for (AttnVariant var : kVariants) {
            CAPTURE(D);
            CAPTURE(variant_name(var));
            test::Guarded big(dev, {T, 3 * W});  // o written into its middle column block
            big.tensor().zero_();
            Tensor o = big.tensor().narrow(1, W, W);
            test::Guarded lse(dev, {T, H});
            ops::attention_fwd_into(q, k, v, seg, H, scale, o, lse.tensor(), var);
            RPF_CHECK_CLOSE(o.to_host(), ro, (Tol{2e-5, 2e-4}), "o");
            RPF_CHECK_CLOSE(lse.tensor().to_host(), rl, (Tol{2e-5, 1e-5}), "lse");
            auto all = big.tensor().to_host();  // the other column blocks stay zero
            bool untouched = true;
            for (int t = 0; t < T; ++t)
                for (int cc = 0; cc < 3 * W; ++cc)
                    if ((cc < W || cc >= 2 * W) && all[size_t(t) * 3 * W + cc] != 0.0f)
                        untouched = false;
            CHECK(untouched);
            CHECK(big.guards_intact());
            CHECK(lse.guards_intact());
        }
    }
}

TEST_CASE("attention propagates NaN to the affected segment and head only") {
    Device& dev = test::device();
    const std::vector<int32_t> cu = offsets({20, 37, 9});
    const int T = cu.back(), H = 2, D = 16, W = H * D;
    auto qkv = make_qkv(T, H, D, 7);
    qkv[size_t(30) * 3 * W + W + 5] = std::numeric_limits<float>::quiet_NaN();  // k, row 30, head 0
    Tensor t = Tensor::from_host(dev, {T, 3 * W}, qkv);
    auto seg = ops::attention_segments(dev, cu);
    for (AttnVariant var : kVariants) {
        CAPTURE(variant_name(var));
        Tensor o = Tensor::empty(dev, {T, W}), lse = Tensor::empty(dev, {T, H});
        ops::attention_fwd_into(t.narrow(1, 0, W), t.narrow(1, W, W), t.narrow(1, 2 * W, W), seg, H,
                                0.25f, o, lse, var);
        auto ho = o.to_host();
        int nan_in = 0, nan_out = 0;
        for (int r = 0; r < T; ++r)
            for (int cc = 0; cc < W; ++cc) {
                const bool affected = r >= 20 && r < 57 && cc < D;
                const bool is_nan = std::isnan(ho[size_t(r) * W + cc]);
                nan_in += affected && is_nan;
                nan_out += !affected && !std::isfinite(ho[size_t(r) * W + cc]);
            }
        CHECK(nan_in == 37 * D);
        CHECK(nan_out == 0);
    }
}

TEST_CASE("attention reference backward matches finite differences") {
    const std::vector<int32_t> cu = offsets({1, 3, 5});
    const int T = cu.back(), H = 2, D = 3, W = H * D;
    const double scale = 0.7;
    Vec q = test::to_double(test::randn(size_t(T) * W, 1, 1.2f));
    Vec k = test::to_double(test::randn(size_t(T) * W, 2, 1.2f));
    Vec v = test::to_double(test::randn(size_t(T) * W, 3));
    Vec w = test::to_double(test::randn(size_t(T) * W, 4));  // L = sum w * O
    Vec dq, dk, dv;
    ref::attention_bwd(q, k, v, w, cu, H, D, scale, &dq, &dk, &dv);
    auto loss = [&](const Vec& qq, const Vec& kk, const Vec& vv) {
        Vec o, l;
        ref::attention_fwd(qq, kk, vv, cu, H, D, scale, &o, &l);
        return dot(w, o);
    };
    auto check = [&](const Vec& x, const Vec& analytic, int which, const char* what) {
        auto fd = test::finite_diff(
            [&](const Vec& xx) {
                return loss(which == 0 ? xx : q, which == 1 ? xx : k, which == 2 ? xx : v);
            },
            x);
        RPF_CHECK_CLOSE(test::to_float(analytic), fd, (Tol{1e-6, 1e-5}), what);
    };
    check(q, dq, 0, "ref dq");
    check(k, dk, 1, "ref dk");
    check(v, dv, 2, "ref dv");
    // the logsumexp too: d lse_i / d q equals sum_j P_ij k_j * scale (spot check one row)
    Vec o, lse;
    ref::attention_fwd(q, k, v, cu, H, D, scale, &o, &lse);
    auto fd = test::finite_diff(
        [&](const Vec& qq) {
            Vec oo, ll;
            ref::attention_fwd(qq, k, v, cu, H, D, scale, &oo, &ll);
            return ll[size_t(6) * H + 1];  // row 6 (segment 2), head 1
        },
        q, {size_t(6) * W + D, size_t(6) * W + D + 1, size_t(6) * W + D + 2});
    Vec want(3, 0.0);
    double mx = -INFINITY;
    std::vector<double> s(5);
    for (int j = 0; j < 5; ++j) {
        double a = 0;
        for (int d = 0; d < D; ++d) a += q[size_t(6) * W + D + d] * k[size_t(4 + j) * W + D + d];
        s[j] = a * scale;
        mx = std::max(mx, s[j]);
    }
    double z = 0;
    for (double x : s) z += std::exp(x - mx);
    for (int j = 0; j < 5; ++j)
        for (int d = 0; d < D; ++d)
            want[d] += std::exp(s[j] - mx) / z * k[size_t(4 + j) * W + D + d] * scale;
    RPF_CHECK_CLOSE(test::to_float(fd), want, (Tol{1e-6, 1e-5}), "d lse / d q");
}

TEST_CASE("attention device backward matches the reference backward, all variants") {
    Device& dev = test::device();
    for (const auto& c : kCases) {
        const Problem p = make_problem(dev, c.lens, c.H, c.D, 300 + total(c.lens), true, false);
        const int T = p.T, H = p.H, D = p.D, W = p.W;
        auto fwd = ops::attention_qkv_fwd(p.tqkv, p.seg, H, p.scale);
        for (AttnVariant var : kVariants) {
            for (float beta : {0.0f, 0.5f}) {
                CAPTURE(T);
                CAPTURE(H);
                CAPTURE(D);
                CAPTURE(variant_name(var));
                CAPTURE(beta);
                test::Guarded g(dev, {T, 3 * W});
                auto prev = test::randn(size_t(T) * 3 * W, 500 + T);
                g.tensor().write_host(prev);
                Tensor dq = g.tensor().narrow(1, 0, W), dk = g.tensor().narrow(1, W, W),
                       dv = g.tensor().narrow(1, 2 * W, W);
                ops::attention_bwd_into(p.q(), p.k(), p.v(), fwd.o, fwd.lse, p.tdo, p.seg, H,
                                        p.scale, dq, dk, dv, beta, var);
                auto with_prev = [&](const Vec& r, int block) {
                    Vec out = r;
                    for (int t = 0; t < T; ++t)
                        for (int cc = 0; cc < W; ++cc)
                            out[size_t(t) * W + cc] +=
                                beta * prev[size_t(t) * 3 * W + block * W + cc];
                    return out;
                };
                RPF_CHECK_CLOSE(dq.to_host(), with_prev(p.rdq, 0), (Tol{1e-4, 1e-3}), "dq");
                RPF_CHECK_CLOSE(dk.to_host(), with_prev(p.rdk, 1), (Tol{1e-4, 1e-3}), "dk");
                RPF_CHECK_CLOSE(dv.to_host(), with_prev(p.rdv, 2), (Tol{1e-4, 1e-3}), "dv");
                CHECK(g.guards_intact());
            }
        }
        // the packed convenience form gives the same gradient
        Tensor dqkv = ops::attention_qkv_bwd(p.tqkv, fwd.o, fwd.lse, p.tdo, p.seg, H, p.scale);
        auto hg = dqkv.to_host();
        RPF_CHECK_CLOSE(test::to_float(columns(hg, T, 3 * W, W, W)), p.rdk, (Tol{1e-4, 1e-3}),
                        "packed dk");
    }
}

// Forward and backward of every variant on problem p against its double reference, the outputs
// written between guard zones (nothing outside them touched).
void check_every_variant(Device& dev, const Problem& p) {
    const int T = p.T, H = p.H, W = p.W;
    for (AttnVariant var : kVariants) {
        CAPTURE(variant_name(var));
        test::Guarded o(dev, {T, W}), lse(dev, {T, H});
        ops::attention_fwd_into(p.q(), p.k(), p.v(), p.seg, H, p.scale, o.tensor(), lse.tensor(),
                                var);
        RPF_CHECK_CLOSE(o.tensor().to_host(), p.ro, (Tol{2e-5, 2e-4}), "o");
        RPF_CHECK_CLOSE(lse.tensor().to_host(), p.rl, (Tol{2e-5, 1e-5}), "lse");
        CHECK(o.guards_intact());
        CHECK(lse.guards_intact());
        test::Guarded g(dev, {T, 3 * W});
        Tensor dq = g.tensor().narrow(1, 0, W), dk = g.tensor().narrow(1, W, W),
               dv = g.tensor().narrow(1, 2 * W, W);
        ops::attention_bwd_into(p.q(), p.k(), p.v(), o.tensor(), lse.tensor(), p.tdo, p.seg, H,
                                p.scale, dq, dk, dv, 0.0f, var);
        RPF_CHECK_CLOSE(dq.to_host(), p.rdq, (Tol{1e-4, 1e-3}), "dq");
        RPF_CHECK_CLOSE(dk.to_host(), p.rdk, (Tol{1e-4, 1e-3}), "dk");
        RPF_CHECK_CLOSE(dv.to_host(), p.rdv, (Tol{1e-4, 1e-3}), "dv");
        CHECK(g.guards_intact());
    }
}

// Every head dim is its own program with its own block sizes: segment lengths 1, 17 (a vector
// of 16 lanes + 1), 40 (a 32-row chunk + 8, a 16-key block + 8), 0 and 130 (a 128-query
// work-item group + 2, five 32-key fused blocks over several key groups), head dims with tails
// of the 4-dim register blocks (1, 3, 17) and the large ones with fewer blocks per work-item.
TEST_CASE("attention forward and backward at any head dim, all variants") {
    Device& dev = test::device();
    for (int D : {1, 3, 8, 16, 17, 24, 32, 48, 64, 80, 96, 128, 256}) {
        const Problem p =
            make_problem(dev, {1, 17, 40, 0, 130}, D <= 64 ? 2 : 1, D, 700 + D, true, true);
        CAPTURE(D);
        check_every_variant(dev, p);
    }
}

// Segments just under and over every block size of the CPU kernels (tests/op_cases.hpp:
// attention_tails), forward and backward, every variant, at the device's pairing.
TEST_CASE("attention at segment lengths around every block size, all variants") {
    Device& dev = test::device();
    for (const auto& c : cases::attention_tails()) {
        const Problem p =
            make_problem(dev, c.lens, c.heads, c.head_dim, 1300 + c.head_dim, true, true);
        CAPTURE(p.D);
        check_every_variant(dev, p);
    }
}

// The CPU kernels pair lane blocks (qv 2) where the device has 32 vector registers and not
// elsewhere; the sweep above runs this device's choice, this case the other one (forced with
// RPF_ATTN_QV) at a few head dims, with odd block counts (130 = 8 blocks + 2 lanes; 40).
TEST_CASE("attention CPU kernels with the other lane-block pairing") {
    Device& dev = test::device();
    const int other = ops::kernel_params(dev).attn_qv == 2 ? 1 : 2;
    setenv("RPF_ATTN_QV", other == 2 ? "2" : "1", 1);
    for (int D : {3, 16, 64}) {
        const Problem p = make_problem(dev, {40, 130, 17}, 2, D, 1100 + D, false, true);
        const int T = p.T, H = p.H, W = p.W;
        for (AttnVariant var : {AttnVariant::kCpu, AttnVariant::kCpuFused}) {
            CAPTURE(D);
            CAPTURE(other);
            CAPTURE(variant_name(var));
            Tensor o = Tensor::empty(dev, {T, W}), lse = Tensor::empty(dev, {T, H});
            ops::attention_fwd_into(p.q(), p.k(), p.v(), p.seg, H, p.scale, o, lse, var);
            RPF_CHECK_CLOSE(o.to_host(), p.ro, (Tol{2e-5, 2e-4}), "o");
            RPF_CHECK_CLOSE(lse.to_host(), p.rl, (Tol{2e-5, 1e-5}), "lse");
            Tensor g = Tensor::empty(dev, {T, 3 * W});
            Tensor dq = g.narrow(1, 0, W), dk = g.narrow(1, W, W), dv = g.narrow(1, 2 * W, W);
            ops::attention_bwd_into(p.q(), p.k(), p.v(), o, lse, p.tdo, p.seg, H, p.scale, dq, dk,
                                    dv, 0.0f, var);
            RPF_CHECK_CLOSE(dq.to_host(), p.rdq, (Tol{1e-4, 1e-3}), "dq");
            RPF_CHECK_CLOSE(dk.to_host(), p.rdk, (Tol{1e-4, 1e-3}), "dk");
            RPF_CHECK_CLOSE(dv.to_host(), p.rdv, (Tol{1e-4, 1e-3}), "dv");
        }
    }
    unsetenv("RPF_ATTN_QV");
}

// The device backward against central differences of the device forward (float32, so a large
// step and a loose tolerance), independent of the double reference, at odd head dims.
TEST_CASE("attention device gradient matches finite differences of the device forward") {
    Device& dev = test::device();
    const auto cu = offsets({5, 19});
    const int T = cu.back();
    for (int D : {3, 17, 24}) {
        const int H = 2, W = H * D;
        const float scale = 1.0f / std::sqrt(float(D));
        auto qkv = make_qkv(T, H, D, 900 + D);
        auto w = test::randn(size_t(T) * W, 950 + D);  // L = sum w * O
        auto seg = ops::attention_segments(dev, cu);
        Tensor tw = Tensor::from_host(dev, {T, W}, w);
        auto loss = [&](const std::vector<double>& x) {
            Tensor t = Tensor::from_host(dev, {T, 3 * W}, test::to_float(x));
            return dot(test::to_double(w),
                       test::to_double(ops::attention_qkv_fwd(t, seg, H, scale).o.to_host()));
        };
        Tensor tqkv = Tensor::from_host(dev, {T, 3 * W}, qkv);
        auto fwd = ops::attention_qkv_fwd(tqkv, seg, H, scale);
        for (AttnVariant var : kVariants) {
            CAPTURE(D);
            CAPTURE(variant_name(var));
            Tensor g = Tensor::empty(dev, {T, 3 * W});
            Tensor dq = g.narrow(1, 0, W), dk = g.narrow(1, W, W), dv = g.narrow(1, 2 * W, W);
            ops::attention_bwd_into(tqkv.narrow(1, 0, W), tqkv.narrow(1, W, W),
                                    tqkv.narrow(1, 2 * W, W), fwd.o, fwd.lse, tw, seg, H, scale, dq,
                                    dk, dv, 0.0f, var);
            auto hg = g.to_host();
            // rows 0, 4 (segment 0), 5, 23 (segment 1); q, k and v columns of both heads
            std::vector<size_t> idx;
            for (int t : {0, 4, 5, 23})
                for (int c : {0, D - 1, W + D, 2 * W + 2 * D - 1})
                    idx.push_back(size_t(t) * 3 * W + c);
            auto fd = test::finite_diff(loss, test::to_double(qkv), idx, 1e-2);
            std::vector<float> got;
            for (size_t i : idx) got.push_back(hg[i]);
            RPF_CHECK_CLOSE(got, fd, (Tol{2e-3, 2e-2}), "d sum(w*O) / d qkv");
        }
    }
}

TEST_CASE("attention rejects bad input with clear errors") {
    Device& dev = test::device();
    CHECK_THROWS_WITH_AS(ops::attention_segments(dev, {0}), doctest::Contains("at least 2"), Error);
    CHECK_THROWS_WITH_AS(ops::attention_segments(dev, {1, 4}), doctest::Contains("must be 0"),
                         Error);
    CHECK_THROWS_WITH_AS(ops::attention_segments(dev, {0, 5, 3}),
                         doctest::Contains("non-decreasing"), Error);
    CHECK_THROWS_WITH_AS(ops::attention_segments(dev, {0, 0}), doctest::Contains("no tokens"),
                         Error);
    auto seg = ops::attention_segments(dev, {0, 3, 8});
    Tensor x = Tensor::zeros(dev, {8, 64});
    Tensor wide = Tensor::zeros(dev, {8, 1025});
    CHECK_THROWS_WITH_AS(ops::attention_fwd(wide, wide, wide, seg, 1, 0.1f),  // head dim 1025
                         doctest::Contains("head dim 1025"), Error);
    CHECK_THROWS_WITH_AS(ops::attention_fwd(x, x, x, seg, 3, 0.1f),
                         doctest::Contains("not a multiple"), Error);
    Tensor y = Tensor::zeros(dev, {9, 64});
    CHECK_THROWS_WITH_AS(ops::attention_fwd(y, y, y, seg, 1, 0.1f),
                         doctest::Contains("cover 8 tokens"), Error);
    Tensor k7 = Tensor::zeros(dev, {7, 64});
    CHECK_THROWS_WITH_AS(ops::attention_fwd(x, k7, x, seg, 1, 0.1f),
                         doctest::Contains("attention_fwd: k expected shape"), Error);
    Tensor xt = Tensor::zeros(dev, {64, 8}).transpose(0, 1);
    CHECK_THROWS_WITH_AS(ops::attention_fwd(x, xt, x, seg, 1, 0.1f),
                         doctest::Contains("unit column stride"), Error);
    Tensor qkv5 = Tensor::zeros(dev, {8, 5});
    CHECK_THROWS_WITH_AS(ops::attention_qkv_fwd(qkv5, seg, 1, 0.1f),
                         doctest::Contains("(T, 3*H*D)"), Error);
    Tensor cu_f = Tensor::zeros(dev, {3});
    CHECK_THROWS_AS(ops::attention_segments(cu_f), Error);
    // offsets already on the device are checked the same way
    Tensor cu_bad = Tensor::from_host_i32(dev, {3}, {0, 4, 2});
    CHECK_THROWS_WITH_AS(ops::attention_segments(cu_bad), doctest::Contains("non-decreasing"),
                         Error);
    auto ok = ops::attention_segments(Tensor::from_host_i32(dev, {3}, {0, 3, 8}));
    CHECK(ok.max_len == 5);
    CHECK(ok.count == 2);
}

TEST_CASE("attention at the benchmarked shapes (tests/op_cases.hpp): forward and backward") {
    // rpf-bench attention runs these segment counts, heads and head dims at the bench's
    // segment lengths; the test at test_len tokens per segment, with the default variant.
    Device& dev = test::device();
    for (const auto& c : cases::attention()) {
        CAPTURE(c.name);
        const std::vector<int32_t> lens(c.lens.size(), c.test_len);
        const Problem p =
            make_problem(dev, lens, c.heads, c.head_dim, 700 + total(lens), true, true);
        const int T = p.T, H = p.H, W = p.W;
        auto fwd = ops::attention_qkv_fwd(p.tqkv, p.seg, H, p.scale);
        const auto to = c.tol_out(), tg = c.tol_grad();
        INFO(to.why);
        RPF_CHECK_CLOSE(fwd.o.to_host(), p.ro, (Tol{to.atol, to.rtol}), "o");
        INFO(tg.why);
        auto hg =
            ops::attention_qkv_bwd(p.tqkv, fwd.o, fwd.lse, p.tdo, p.seg, H, p.scale).to_host();
        const Tol tol{tg.atol, tg.rtol};
        RPF_CHECK_CLOSE(test::to_float(columns(hg, T, 3 * W, 0, W)), p.rdq, tol, "dq");
        RPF_CHECK_CLOSE(test::to_float(columns(hg, T, 3 * W, W, W)), p.rdk, tol, "dk");
        RPF_CHECK_CLOSE(test::to_float(columns(hg, T, 3 * W, 2 * W, W)), p.rdv, tol, "dv");
    }
}
