// Index ops against the double references: gather with repeated and out-of-range indices,
// deterministic scatter-add (bitwise equal to ascending-order float sums), segment sum/mean/max
// with argmax (ties: first in segment order) over unequal segments (length 1 and empty ones
// included), with and without a row permutation, forward and backward, guard bands.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>
#include <random>

#include "host/ops/gather_scatter.hpp"
#include "tests/ref/gather_scatter.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::at_offset;
using test::dot;
using test::Tol;
using Vec = std::vector<double>;
using Idx = std::vector<int32_t>;

namespace {

// Offsets of unequal segments over positions [lead, n - tail): lengths 0..9, with length-1 and
// empty segments guaranteed when there is room.
Idx make_offsets(int n, int lead, int tail, uint64_t seed) {
    std::mt19937_64 rng(seed);
    Idx off = {lead};
    int pos = lead, end = n - tail, k = 0;
    while (pos < end) {
        int len = k == 0 ? 1 : k == 1 ? 0 : static_cast<int>(rng() % 10);
        len = std::min(len, end - pos);
        pos += len;
        off.push_back(pos);
        ++k;
    }
    if (off.size() == 1) off.push_back(lead);  // at least one (empty) segment
    return off;
}

struct Case {
    int n, c;
};
const Case kCases[] = {{1, 3}, {7, 64}, {93, 5}, {513, 16}, {5000, 32}};

}  // namespace

TEST_CASE("gather_rows and its backward scatter_add_rows (deterministic CSR)") {
    Device& dev = test::device();
    for (auto [n, c] : kCases) {
        CAPTURE(n);
        CAPTURE(c);
        int m = n * 2 + 3;
        std::mt19937_64 rng(900 + n);
        Idx idx(m);
        for (auto& v : idx) v = static_cast<int32_t>(rng() % n);  // repeats
        auto src = test::randn(size_t(n) * c, 901 + n);
        Tensor st = at_offset(dev, {n, c}, src);
        // out-of-range indices give zero rows in the forward
        Idx idx_oob = idx;
        idx_oob[0] = -1;
        idx_oob[m - 1] = n;
        test::Guarded out(dev, {m, c});
        ops::gather_rows_into(st, Tensor::from_host_i32(dev, {m}, idx_oob), out.tensor());
        Vec sd = test::to_double(src);
        RPF_CHECK_CLOSE(out.tensor().to_host(), ref::gather_rows(sd, n, c, idx_oob), (Tol{0, 0}),
                        "gather");
        CHECK(out.guards_intact());

        // backward: scatter-add of dy by idx, through a reusable CSR
        auto dy = test::randn(size_t(m) * c, 902 + n);
        Tensor it = Tensor::from_host_i32(dev, {m}, idx);
        ops::IndexCsr csr = ops::index_csr(it, n);
        test::Guarded dx(dev, {n, c});
        ops::scatter_add_rows_into(at_offset(dev, {m, c}, dy), csr, dx.tensor(), 0.0f);
        auto got = dx.tensor().to_host();
        Vec want = ref::scatter_add_rows(test::to_double(dy), c, idx, n);
        RPF_CHECK_CLOSE(got, want, (Tol{1e-5, 1e-5}), "scatter_add");
        CHECK(dx.guards_intact());
        // ascending source order in float, bitwise
        std::vector<float> emu(size_t(n) * c, 0.0f);
        for (int mm = 0; mm < m; ++mm)
            for (int j = 0; j < c; ++j) emu[size_t(idx[mm]) * c + j] += dy[size_t(mm) * c + j];
        CHECK(std::memcmp(emu.data(), got.data(), emu.size() * sizeof(float)) == 0);
        // accumulate with beta = 1 onto the previous result
        ops::scatter_add_rows_into(at_offset(dev, {m, c}, dy), csr, dx.tensor(), 1.0f);
        for (auto& v : want) v *= 2;
        RPF_CHECK_CLOSE(dx.tensor().to_host(), want, (Tol{1e-5, 1e-5}), "scatter_add beta 1");
        // the convenience form builds the same CSR
        RPF_CHECK_CLOSE(ops::scatter_add_rows(Tensor::from_host(dev, {m, c}, dy), it, n).to_host(),
                        ref::scatter_add_rows(test::to_double(dy), c, idx, n), (Tol{1e-5, 1e-5}),
                        "scatter_add (idx)");
    }
    {  // reference: gradient of <w, gather(x)> is scatter_add(w), by finite differences
        int n = 5, c = 2;
        Idx idx = {4, 0, 4, 2, 2, 2};
        Vec x = test::to_double(test::randn(n * c, 1)), w = test::to_double(test::randn(12, 2));
        auto fd = test::finite_diff(
            [&](const Vec& v) { return dot(w, ref::gather_rows(v, n, c, idx)); }, x);
        RPF_CHECK_CLOSE(test::to_float(ref::scatter_add_rows(w, c, idx, n)), fd, (Tol{1e-7, 1e-6}),
                        "ref scatter = d gather");
    }
    CHECK_THROWS_WITH_AS(ops::index_csr(Tensor::from_host_i32(dev, {3}, {0, 5, 1}), 4),
                         doctest::Contains("index 5 at position 1"), Error);
    CHECK_THROWS_WITH_AS(ops::gather_rows(Tensor::zeros(dev, {4, 2}), Tensor::zeros(dev, {3})),
                         doctest::Contains("gather_rows"), Error);
}

TEST_CASE("segment sum, mean and max (argmax) with and without a permutation") {
    Device& dev = test::device();
    const ops::SegReduce kinds[] = {ops::SegReduce::kSum, ops::SegReduce::kMean,
                                    ops::SegReduce::kMax};
    for (auto [n, c] : kCases) {
        for (bool use_perm : {false, true}) {
            CAPTURE(n);
            CAPTURE(c);
            CAPTURE(use_perm);
            int lead = n > 10 ? 3 : 0, tail = n > 10 ? 2 : 0;
            Idx perm;
            if (use_perm) {
                perm.resize(n);
                std::iota(perm.begin(), perm.end(), 0);
                std::shuffle(perm.begin(), perm.end(), std::mt19937_64(950 + n));
            }
            Idx off = make_offsets(n, lead, tail, 951 + n);
            int nseg = int(off.size()) - 1;
            auto x = test::randn(size_t(n) * c, 952 + n, 2.0f);
            for (auto& v : x) v = std::round(v * 2.0f) / 2.0f;  // many ties for max
            Vec xd = test::to_double(x);
            Tensor xt = at_offset(dev, {n, c}, x);
            Tensor ot = Tensor::from_host_i32(dev, {nseg + 1}, off);
            Tensor pt = use_perm ? Tensor::from_host_i32(dev, {n}, perm) : Tensor();
            for (auto kind : kinds) {
                int mode = static_cast<int>(kind);
                CAPTURE(mode);
                test::Guarded y(dev, {nseg, c}), am(dev, {nseg, c}, DType::I32);
                ops::segment_reduce_into(xt, ot, kind, pt, y.tensor(),
                                         kind == ops::SegReduce::kMax ? &am.tensor() : nullptr);
                Idx ram;
                Vec ry = ref::segment_reduce(xd, n, c, off, perm, mode, &ram);
                RPF_CHECK_CLOSE(y.tensor().to_host(), ry, (Tol{1e-5, 1e-5}), "y");
                CHECK(y.guards_intact());
                if (kind == ops::SegReduce::kMax) {
                    CHECK(am.tensor().to_host_i32() == ram);
                    CHECK(am.guards_intact());
                }
                auto dy = test::randn(size_t(nseg) * c, 953 + n + mode);
                test::Guarded dx(dev, {n, c});
                ops::segment_reduce_bwd_into(at_offset(dev, {nseg, c}, dy), ot, kind, am.tensor(),
                                             pt, dx.tensor());
                RPF_CHECK_CLOSE(
                    dx.tensor().to_host(),
                    ref::segment_reduce_bwd(test::to_double(dy), c, off, perm, mode, ram, n),
                    (Tol{1e-6, 1e-6}), "dx");
                CHECK(dx.guards_intact());
            }
        }
    }
    {  // reference backward by finite differences (distinct values: max is differentiable)
        int n = 9, c = 2;
        Idx off = {0, 1, 1, 4, 9}, perm = {3, 8, 0, 1, 7, 2, 6, 4, 5};
        Vec x = test::to_double(test::randn(n * c, 3));
        for (int mode = 0; mode < 3; ++mode) {
            for (const Idx& pr : {Idx{}, perm}) {
                CAPTURE(mode);
                Vec w = test::to_double(test::randn(4 * c, 4 + mode));
                Idx am;
                ref::segment_reduce(x, n, c, off, pr, mode, &am);
                Vec dx = ref::segment_reduce_bwd(w, c, off, pr, mode, am, n);
                auto fd = test::finite_diff(
                    [&](const Vec& v) {
                        return dot(w, ref::segment_reduce(v, n, c, off, pr, mode, nullptr));
                    },
                    x);
                RPF_CHECK_CLOSE(test::to_float(dx), fd, (Tol{1e-7, 1e-6}), "ref dx");
            }
        }
    }
    Tensor x = Tensor::zeros(dev, {4, 2}), off = Tensor::from_host_i32(dev, {3}, {0, 2, 4});
    Tensor y = Tensor::empty(dev, {2, 2});
    CHECK_THROWS_WITH_AS(
        ops::segment_reduce_into(x, off, ops::SegReduce::kMax, Tensor(), y, nullptr),
        doctest::Contains("argmax"), Error);
    CHECK_THROWS_WITH_AS(ops::segment_reduce(x, Tensor::zeros(dev, {3}), ops::SegReduce::kSum),
                         doctest::Contains("segment_reduce"), Error);
}
