// Submanifold sparse conv (host/ops/sparse_conv.hpp) against the plain-loop double reference:
// forward on geometric rule-R1 tables (duplicate voxels, so the tables are asymmetric) and on
// random tables with absent (-1) entries, N in {1, 7, 93, 513, 5000}, the official channel
// shapes (6->32 with 125 offsets, 32->32, 48->16, 64->64), several chunk sizes, guard bands;
// the reference backward against finite differences; device dX, dW, db against the reference
// backward (accumulation included) for both forward variants and both dW variants (direct
// kernel, chunked GEMM), run-to-run bitwise determinism, input validation, and the cases that
// rpf-bench sparse_conv runs (tests/op_cases.hpp: its tables, channels and kernel sizes).
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <map>
#include <random>
#include <string>

#include "host/ops/sparse_conv.hpp"
#include "tests/op_cases.hpp"
#include "tests/ref/sparse_conv_ref.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::Tol;
using Vec = std::vector<double>;
using Idx = std::vector<int32_t>;

namespace {

// Rule R1 of the spec (§5) on random voxels of a small cube (~1.5 points per occupied voxel,
// so many duplicates): centre = self, every other offset = the lowest index in the neighbour
// voxel, -1 when the voxel is empty. Offset k = ks^2 a + ks b + c for (a - r, b - r, c - r).
Idx r1_table(int n, int ks, uint64_t seed) {
    std::mt19937_64 rng(seed);
    int side = std::max(2, static_cast<int>(std::cbrt(n / 1.5)) + 1);
    std::vector<std::array<int, 3>> g(n);
    std::map<std::array<int, 3>, int> first;
    for (int i = 0; i < n; ++i) {
        for (auto& v : g[i]) v = static_cast<int>(rng() % side);
        first.emplace(g[i], i);  // keeps the lowest index
    }
    int r = ks / 2, koff = ks * ks * ks;
    Idx nbr(static_cast<size_t>(n) * koff, -1);
    for (int i = 0; i < n; ++i)
        for (int a = 0; a < ks; ++a)
            for (int b = 0; b < ks; ++b)
                for (int c = 0; c < ks; ++c) {
                    int k = ks * ks * a + ks * b + c;
                    std::array<int, 3> q = {g[i][0] + a - r, g[i][1] + b - r, g[i][2] + c - r};
                    int j = -1;
                    if (a == r && b == r && c == r) j = i;
                    else if (auto it = first.find(q); it != first.end()) j = it->second;
                    nbr[static_cast<size_t>(i) * koff + k] = j;
                }
    return nbr;
}

// Uniform random sources in [0, n_src), each entry absent with probability 0.3.
Idx random_table(int n_dst, int n_src, int koff, uint64_t seed) {
    std::mt19937_64 rng(seed);
    Idx nbr(static_cast<size_t>(n_dst) * koff);
    for (auto& v : nbr) v = rng() % 10 < 3 ? -1 : static_cast<int32_t>(rng() % n_src);
    return nbr;
}

// True when some pair (i, k) -> j has no mirror (j, K-1-k) -> i.
bool asymmetric(const Idx& nbr, int n, int koff) {
    for (int i = 0; i < n; ++i)
        for (int k = 0; k < koff; ++k) {
            int j = nbr[static_cast<size_t>(i) * koff + k];
            if (j >= 0 && nbr[static_cast<size_t>(j) * koff + (koff - 1 - k)] != i) return true;
        }
    return false;
}

struct Problem {
    ref::SpConvDims d;
    Idx nbr;
    std::vector<float> x, w, b;
};

Problem make_problem(int n_dst, int n_src, int ks, int cin, int cout, bool geometric,
                     uint64_t seed) {
    Problem p;
    int koff = ks * ks * ks;
    p.d = {n_src, n_dst, koff, cin, cout};
    p.nbr = geometric ? r1_table(n_dst, ks, seed) : random_table(n_dst, n_src, koff, seed);
    p.x = test::randn(static_cast<size_t>(n_src) * cin, seed + 1);
    float ws = 1.0f / std::sqrt(static_cast<float>(koff * cin) * 0.4f);
    p.w = test::randu(static_cast<size_t>(cout) * koff * cin, seed + 2, -ws, ws);
    p.b = test::randn(cout, seed + 3);
    return p;
}

struct Shapes {
    int ks, cin, cout;
};
const Shapes kShapes[] = {{5, 6, 32}, {3, 32, 32}, {3, 48, 16}, {3, 64, 64}};
const int kNs[] = {1, 7, 93, 513, 5000};

// Sets an environment variable for one scope (empty value: unset).
struct ScopedEnv {
    ScopedEnv(const char* name, const std::string& value) : name_(name) {
        if (!value.empty()) setenv(name, value.c_str(), 1);
        else unsetenv(name);
    }
    ~ScopedEnv() { unsetenv(name_); }
    const char* name_;
};
std::string chunk_str(int rows) { return rows > 0 ? std::to_string(rows) : std::string(); }

}  // namespace

TEST_CASE("sparse_conv forward matches the double reference (R1 and random tables)") {
    Device& dev = test::device();
    for (auto s : kShapes)
        for (int n : kNs)
            for (bool geometric : {true, false}) {
                if (n == 5000 && !geometric && s.cin != 32) continue;  // keep the suite quick
                CAPTURE(n);
                CAPTURE(s.ks);
                CAPTURE(s.cin);
                CAPTURE(s.cout);
                CAPTURE(geometric);
                Problem p =
                    make_problem(n, n, s.ks, s.cin, s.cout, geometric, 1000 + n * 7 + s.cin);
                if (geometric && n >= 93) CHECK(asymmetric(p.nbr, n, p.d.koff));
                int koff = p.d.koff;
                Tensor x = test::at_offset(dev, {n, s.cin}, p.x);
                Tensor nb = Tensor::from_host_i32(dev, {n, koff}, p.nbr);
                Tensor w = test::at_offset(dev, {s.cout, koff, s.cin}, p.w);
                Tensor b = test::at_offset(dev, {s.cout}, p.b);
                bool with_bias = (n % 2) == 1 || s.ks == 3;
                Vec want = ref::sparse_conv_fwd(test::to_double(p.x), p.nbr, test::to_double(p.w),
                                                with_bias ? test::to_double(p.b) : Vec(), p.d);
                // the direct kernel (default), and im2col + GEMM with automatic chunking and
                // with a small chunk that splits every N > 37 unevenly
                // (variant 0), the direct kernels forced: panel (3) and unpacked "nt" (4, needs
                // Cin % 8 == 0)
                for (int variant : {0, 1, 2, 3, 4}) {
                    CAPTURE(variant);
                    if (variant == 4 && s.cin % 8 != 0) continue;
                    const bool direct = variant == 0 || variant >= 3;
                    ScopedEnv fv("RPF_SPCONV_FWD", direct ? "direct" : "gemm");
                    ScopedEnv cr("RPF_SPCONV_CHUNK_ROWS", chunk_str(variant == 2 ? 37 : 0));
                    ScopedEnv nt("RPF_SPCONV_NT_ROWS", variant == 3   ? "0"
                                                       : variant == 4 ? "1000000000"
                                                                      : "");
                    test::Guarded y(dev, {n, s.cout});
                    ops::sparse_conv_fwd_into(x, nb, w, with_bias ? b : Tensor(), y.tensor());
                    RPF_CHECK_CLOSE(y.tensor().to_host(), want, (Tol{2e-4, 2e-4}), "forward");
                    CHECK(y.guards_intact());
                    if (koff > 62) continue;
                    // rows taken in neighbour-mask order: the same values, bit for bit
                    Tensor ro = ops::sparse_conv_row_order(nb, n);
                    test::Guarded yo(dev, {n, s.cout});
                    ops::sparse_conv_fwd_into(x, nb, w, with_bias ? b : Tensor(), yo.tensor(), ro);
                    RPF_CHECK_CLOSE(yo.tensor().to_host(), want, (Tol{2e-4, 2e-4}),
                                    "forward, mask row order");
                    CHECK(yo.guards_intact());
                    if (direct) CHECK(yo.tensor().to_host() == y.tensor().to_host());
                }
            }
}

TEST_CASE("sparse_conv_row_order: stable sort of the rows by neighbour-presence mask") {
    Device& dev = test::device();
    for (bool geometric : {true, false}) {
        CAPTURE(geometric);
        const int n = 700, n_src = geometric ? 700 : 650;
        Problem p = make_problem(n, n_src, 3, 4, 4, geometric, 555);
        Tensor nb = Tensor::from_host_i32(dev, {n, 27}, p.nbr);
        auto order = ops::sparse_conv_row_order(nb, n_src).to_host_i32();
        REQUIRE(order.size() == size_t(n));
        auto mask = [&](int i) {
            uint64_t m = 0;
            for (int k = 0; k < 27; ++k) {
                int j = p.nbr[size_t(i) * 27 + k];
                if (j >= 0 && j < n_src) m |= uint64_t(1) << k;
            }
            return m;
        };
        std::vector<int> want(n);
        for (int i = 0; i < n; ++i) want[i] = i;
        std::stable_sort(want.begin(), want.end(), [&](int a, int b) { return mask(a) < mask(b); });
        CHECK(std::equal(want.begin(), want.end(), order.begin()));
    }
    CHECK_THROWS_AS(ops::sparse_conv_row_order(Tensor::zeros(dev, {4, 125}, DType::I32), 4), Error);
}

TEST_CASE("sparse_conv: N_src != N_dst, 5-D spconv weight, no neighbours, empty input") {
    Device& dev = test::device();
    Problem p = make_problem(93, 50, 3, 16, 24, false, 77);
    Tensor x = Tensor::from_host(dev, {50, 16}, p.x);
    Tensor nb = Tensor::from_host_i32(dev, {93, 27}, p.nbr);
    Tensor w5 = Tensor::from_host(dev, {24, 3, 3, 3, 16}, p.w);  // (Cout, kx, ky, kz, Cin)
    Tensor y = ops::sparse_conv_fwd(x, nb, w5, Tensor());
    Vec want = ref::sparse_conv_fwd(test::to_double(p.x), p.nbr, test::to_double(p.w), {}, p.d);
    RPF_CHECK_CLOSE(y.to_host(), want, (Tol{2e-4, 2e-4}), "forward 5-D weight");
    {  // Cout = 10: partial output blocks of both direct kernels, with and without row order
        Problem q = make_problem(41, 30, 3, 8, 10, false, 79);
        Tensor xq = Tensor::from_host(dev, {30, 8}, q.x),
               nq = Tensor::from_host_i32(dev, {41, 27}, q.nbr);
        Tensor wq = Tensor::from_host(dev, {10, 27, 8}, q.w),
               bq = Tensor::from_host(dev, {10}, q.b);
        Vec wantq = ref::sparse_conv_fwd(test::to_double(q.x), q.nbr, test::to_double(q.w),
                                         test::to_double(q.b), q.d);
        ScopedEnv fv("RPF_SPCONV_FWD", "direct");
        for (const char* nt : {"0", "1000000000"}) {
            CAPTURE(nt);
            ScopedEnv ntv("RPF_SPCONV_NT_ROWS", nt);
            RPF_CHECK_CLOSE(ops::sparse_conv_fwd(xq, nq, wq, bq).to_host(), wantq,
                            (Tol{2e-4, 2e-4}), "forward, Cout 10");
            RPF_CHECK_CLOSE(
                ops::sparse_conv_fwd(xq, nq, wq, bq, ops::sparse_conv_row_order(nq, 30)).to_host(),
                wantq, (Tol{2e-4, 2e-4}), "forward, Cout 10, row order");
        }
    }

    // a table with no neighbour at all: y = bias, dx = 0, dw = 0, db = colsum(dy)
    Idx none(93 * 27, -1);
    Tensor nn = Tensor::from_host_i32(dev, {93, 27}, none);
    Tensor bias = Tensor::from_host(dev, {24}, p.b);
    Vec wb = ref::sparse_conv_fwd(test::to_double(p.x), none, test::to_double(p.w),
                                  test::to_double(p.b), p.d);
    for (const char* v : {"direct", "gemm"}) {
        CAPTURE(v);
        ScopedEnv fv("RPF_SPCONV_FWD", v), dv("RPF_SPCONV_DW", v), xv("RPF_SPCONV_DX", v);
        RPF_CHECK_CLOSE(ops::sparse_conv_fwd(x, nn, w5, bias).to_host(), wb, (Tol{1e-6, 1e-6}),
                        "forward, no neighbours");
        ops::SparseConvCsr csr = ops::sparse_conv_transpose(nn, 50);
        CHECK(csr.pairs == 0);
        auto g = test::randn(93 * 24, 78);
        Tensor dw = Tensor::full(dev, {24, 3, 3, 3, 16}, 5.0f), db = Tensor::zeros(dev, {24});
        Tensor dx = ops::sparse_conv_bwd(x, nn, &csr, w5, Tensor::from_host(dev, {93, 24}, g), &dw,
                                         &db, true, 0.0f);
        Vec zx(50 * 16, 0.0), zw(p.w.size(), 0.0), cs(24, 0.0);
        for (int i = 0; i < 93; ++i)
            for (int o = 0; o < 24; ++o) cs[o] += g[i * 24 + o];
        RPF_CHECK_CLOSE(dx.to_host(), zx, (Tol{0, 0}), "dx, no neighbours");
        RPF_CHECK_CLOSE(dw.to_host(), zw, (Tol{0, 0}), "dw, no neighbours");
        RPF_CHECK_CLOSE(db.to_host(), cs, (Tol{1e-5, 1e-5}), "db, no neighbours");
    }

    Tensor e = ops::sparse_conv_fwd(Tensor::empty(dev, {0, 16}),
                                    Tensor::empty(dev, {0, 27}, DType::I32), w5, Tensor());
    CHECK(e.shape() == Shape{0, 24});
}

TEST_CASE("sparse_conv reference backward matches finite differences") {
    // Small asymmetric case in double: f = sum(y * g) for a fixed g.
    for (bool geometric : {true, false}) {
        CAPTURE(geometric);
        const int n = geometric ? 20 : 9, n_src = geometric ? 20 : 6, cin = 3, cout = 2;
        Problem p = make_problem(n, n_src, 3, cin, cout, geometric, 4242);
        if (geometric) CHECK(asymmetric(p.nbr, n, 27));
        Vec x = test::to_double(p.x), w = test::to_double(p.w), b = test::to_double(p.b);
        Vec g = test::to_double(test::randn(static_cast<size_t>(n) * cout, 4243));
        Vec dx, dw, db;
        ref::sparse_conv_bwd(x, p.nbr, w, g, p.d, &dx, &dw, &db);
        auto loss = [&](const Vec& xx, const Vec& ww, const Vec& bb) {
            return test::dot(ref::sparse_conv_fwd(xx, p.nbr, ww, bb, p.d), g);
        };
        Vec fx = test::finite_diff([&](const Vec& v) { return loss(v, w, b); }, x);
        Vec fw = test::finite_diff([&](const Vec& v) { return loss(x, v, b); }, w,
                                   test::sample_indices(w.size(), 200, 5));
        Vec fb = test::finite_diff([&](const Vec& v) { return loss(x, w, v); }, b);
        auto pick = [](const Vec& v, const std::vector<size_t>& idx) {
            Vec o;
            for (size_t i : idx) o.push_back(v[i]);
            return o;
        };
        auto widx = test::sample_indices(w.size(), 200, 5);
        RPF_CHECK_CLOSE(test::to_float(dx), fx, (Tol{1e-6, 1e-5}), "dx vs FD");
        RPF_CHECK_CLOSE(test::to_float(pick(dw, widx)), pick(fw, widx), (Tol{1e-6, 1e-5}),
                        "dw vs FD");
        RPF_CHECK_CLOSE(test::to_float(db), fb, (Tol{1e-6, 1e-5}), "db vs FD");
    }
}

TEST_CASE("sparse_conv device backward matches the reference backward") {
    Device& dev = test::device();
    struct Case {
        int n, n_src;
        Shapes s;
        bool geometric;
        int chunk;
        const char* dw;  // RPF_SPCONV_DW: "" automatic, "direct", "gemm" (gemm: dX too)
    };
    const Case cases[] = {
        {1, 1, {3, 32, 32}, true, 0, ""},           {7, 7, {5, 6, 32}, true, 0, ""},
        {7, 7, {5, 6, 32}, true, 0, "direct"},      {93, 93, {3, 48, 16}, true, 0, ""},
        {93, 93, {3, 48, 16}, true, 0, "gemm"},     {93, 50, {3, 16, 24}, false, 0, ""},
        {93, 50, {3, 20, 7}, false, 0, "direct"},   {513, 513, {3, 64, 64}, true, 0, ""},
        {513, 513, {3, 32, 32}, false, 0, ""},      {513, 513, {5, 6, 32}, true, 100, ""},
        {513, 513, {5, 6, 32}, true, 0, "direct"},  {5000, 5000, {3, 32, 32}, true, 0, ""},
        {5000, 5000, {3, 32, 32}, true, 0, "gemm"}, {5000, 5000, {5, 6, 32}, true, 0, ""},
        {5000, 5000, {3, 48, 16}, true, 777, ""},
    };
    for (const Case& c : cases) {
        CAPTURE(c.n);
        CAPTURE(c.n_src);
        CAPTURE(c.s.cin);
        CAPTURE(c.s.cout);
        CAPTURE(c.s.ks);
        CAPTURE(c.chunk);
        CAPTURE(c.dw);
        ScopedEnv cr("RPF_SPCONV_CHUNK_ROWS", chunk_str(c.chunk));
        ScopedEnv dv("RPF_SPCONV_DW", c.dw);
        ScopedEnv xv("RPF_SPCONV_DX", std::string(c.dw) == "gemm" ? "gemm" : "");
        Problem p = make_problem(c.n, c.n_src, c.s.ks, c.s.cin, c.s.cout, c.geometric,
                                 2000 + c.n + c.s.cin);
        const int koff = p.d.koff, cin = c.s.cin, cout = c.s.cout;
        auto g = test::randn(static_cast<size_t>(c.n) * cout, 2001 + c.n);
        Vec rdx, rdw, rdb;
        ref::sparse_conv_bwd(test::to_double(p.x), p.nbr, test::to_double(p.w), test::to_double(g),
                             p.d, &rdx, &rdw, &rdb);
        Tensor x = test::at_offset(dev, {c.n_src, cin}, p.x);
        Tensor nb = Tensor::from_host_i32(dev, {c.n, koff}, p.nbr);
        Tensor w = test::at_offset(dev, {cout, koff, cin}, p.w);
        Tensor dy = test::at_offset(dev, {c.n, cout}, g);
        ops::SparseConvCsr csr = ops::sparse_conv_transpose(nb, c.n_src);
        // accumulate onto existing grads: dw = 1 * old + new
        auto dw0 = test::randn(p.w.size(), 2002), db0 = test::randn(cout, 2003);
        test::Guarded dw(dev, {cout, koff, cin}), db(dev, {cout});
        dw.tensor().write_host(dw0);
        db.tensor().write_host(db0);
        Tensor dx = ops::sparse_conv_bwd(x, nb, &csr, w, dy, &dw.tensor(), &db.tensor());
        for (size_t i = 0; i < rdw.size(); ++i) rdw[i] += dw0[i];
        for (int o = 0; o < cout; ++o) rdb[o] += db0[o];
        double sq = std::sqrt(static_cast<double>(c.n) / 50.0 + 1.0);
        RPF_CHECK_CLOSE(dx.to_host(), rdx, (Tol{2e-4, 2e-4}), "dx");
        RPF_CHECK_CLOSE(dw.tensor().to_host(), rdw, (Tol{2e-4 * sq, 2e-4}), "dw");
        RPF_CHECK_CLOSE(db.tensor().to_host(), rdb, (Tol{2e-4 * sq, 2e-4}), "db");
        CHECK(dw.guards_intact());
        CHECK(db.guards_intact());

        // grad_beta 0 overwrites; a second run is bitwise identical (fixed summation order)
        Tensor dw2 = Tensor::full(dev, {cout, koff, cin}, 7.0f);
        Tensor dw3 = Tensor::full(dev, {cout, koff, cin}, -3.0f);
        Tensor dx2 = ops::sparse_conv_bwd(x, nb, &csr, w, dy, &dw2, nullptr, true, 0.0f);
        Tensor dx3 = ops::sparse_conv_bwd(x, nb, &csr, w, dy, &dw3, nullptr, true, 0.0f);
        CHECK(dx2.to_host() == dx3.to_host());
        CHECK(dx2.to_host() == dx.to_host());
        CHECK(dw2.to_host() == dw3.to_host());
        for (size_t i = 0; i < rdw.size(); ++i) rdw[i] -= dw0[i];
        RPF_CHECK_CLOSE(dw2.to_host(), rdw, (Tol{2e-4 * sq, 2e-4}), "dw (grad_beta 0)");
    }
}

TEST_CASE("sparse_conv_transpose lists every pair once, sorted; bad inputs throw") {
    Device& dev = test::device();
    const int n = 93;
    Idx nbr = r1_table(n, 3, 31);
    ops::SparseConvCsr csr =
        ops::sparse_conv_transpose(Tensor::from_host_i32(dev, {n, 27}, nbr), n);
    Idx off = csr.offsets.to_host_i32(), rows = csr.rows.to_host_i32();
    int64_t present = 0;
    for (int32_t v : nbr) present += v >= 0;
    CHECK(csr.pairs == present);
    REQUIRE(static_cast<int64_t>(off.size()) == int64_t(n) * 27 + 1);
    for (int j = 0; j < n; ++j)
        for (int k = 0; k < 27; ++k) {
            int key = j * 27 + k;
            for (int p = off[key]; p < off[key + 1]; ++p) {
                CHECK(nbr[static_cast<size_t>(rows[p]) * 27 + k] == j);
                if (p > off[key]) CHECK(rows[p] > rows[p - 1]);
            }
        }

    Idx bad = nbr;
    bad[5 * 27 + 3] = n;  // out of range
    CHECK_THROWS_WITH_AS(ops::sparse_conv_transpose(Tensor::from_host_i32(dev, {n, 27}, bad), n),
                         doctest::Contains("nbr[5, 3]"), Error);
    bad[5 * 27 + 3] = -2;
    CHECK_THROWS_AS(ops::sparse_conv_transpose(Tensor::from_host_i32(dev, {n, 27}, bad), n), Error);
    Tensor x = Tensor::zeros(dev, {n, 8});
    Tensor nb = Tensor::from_host_i32(dev, {n, 27}, nbr);
    CHECK_THROWS_WITH_AS(ops::sparse_conv_fwd(x, nb, Tensor::zeros(dev, {4, 26, 8}), Tensor()),
                         doctest::Contains("sparse_conv_fwd"), Error);
    CHECK_THROWS_AS(ops::sparse_conv_fwd(x, nb, Tensor::zeros(dev, {4, 27, 7}), Tensor()), Error);
    CHECK_THROWS_AS(
        ops::sparse_conv_fwd(x, nb, Tensor::zeros(dev, {4, 27, 8}), Tensor::zeros(dev, {5})),
        Error);
    Tensor dy = Tensor::zeros(dev, {n, 4});
    CHECK_THROWS_WITH_AS(ops::sparse_conv_bwd(x, nb, nullptr, Tensor::zeros(dev, {4, 27, 8}), dy,
                                              nullptr, nullptr, true),
                         doctest::Contains("transpose CSR"), Error);
}

TEST_CASE("sparse_conv at the benchmarked shapes (tests/op_cases.hpp): forward and backward") {
    // rpf-bench sparse_conv runs these channels, kernel sizes and table kinds at the bench's
    // point counts; the test at test_n points on spheres of the same surface density (so the
    // same neighbours per point and duplicate fraction), default variants, against the reference.
    Device& dev = test::device();
    std::mt19937 rng(3);
    for (const auto& c : cases::sparse_conv()) {
        CAPTURE(c.name);
        const int n = static_cast<int>(c.test_n), koff = c.koff();
        const int cin = static_cast<int>(c.cin), cout = static_cast<int>(c.cout);
        const cases::SparseConvData p =
            cases::sparse_conv_data(c, n, c.test_points_per_object, rng);
        const ref::SpConvDims d{n, n, koff, cin, cout};
        const Vec x = test::to_double(p.x), w = test::to_double(p.w);
        Vec rdx, rdw, rdb;
        ref::sparse_conv_bwd(x, p.nbr, w, test::to_double(p.dy), d, &rdx, &rdw, &rdb);
        Tensor tx = test::at_offset(dev, {n, cin}, p.x);
        Tensor nb = Tensor::from_host_i32(dev, {n, koff}, p.nbr);
        Tensor tw = test::at_offset(dev, {cout, koff, cin}, p.w);
        Tensor tb = test::at_offset(dev, {cout}, p.b);
        Tensor tdy = test::at_offset(dev, {n, cout}, p.dy);
        const auto ty = c.tol_y(), tdx = c.tol_dx(), tdw = c.tol_dw_db(n);
        INFO(ty.why);
        RPF_CHECK_CLOSE(ops::sparse_conv_fwd(tx, nb, tw, tb).to_host(),
                        ref::sparse_conv_fwd(x, p.nbr, w, test::to_double(p.b), d),
                        (Tol{ty.atol, ty.rtol}), c.name << " y");
        ops::SparseConvCsr csr = ops::sparse_conv_transpose(nb, n);
        Tensor dw = Tensor::zeros(dev, {cout, koff, cin}), db = Tensor::zeros(dev, {cout});
        Tensor dx = ops::sparse_conv_bwd(tx, nb, &csr, tw, tdy, &dw, &db, true, 0.0f);
        INFO(tdx.why);
        RPF_CHECK_CLOSE(dx.to_host(), rdx, (Tol{tdx.atol, tdx.rtol}), c.name << " dx");
        INFO(tdw.why);
        RPF_CHECK_CLOSE(dw.to_host(), rdw, (Tol{tdw.atol, tdw.rtol}), c.name << " dw");
        RPF_CHECK_CLOSE(db.to_host(), rdb, (Tol{tdw.atol, tdw.rtol}), c.name << " db");
    }
}
