// The PTv3 autograd wrappers (host/autograd_sparse.hpp) through a Tape: forward against double
// references and every gradient against finite differences of the double forward, for
// sparse_conv (two convs sharing one NbrTable, asymmetric R1-like table), batch_norm (train
// and eval; running stats against PyTorch's update formula), gather_rows, segment_max (ties go
// to the first position in segment order) and drop_path (mask against the host Philox, keep
// rate statistics, determinism across runs and launch sizes, identity cases).
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <numeric>
#include <random>

#include "host/autograd_ops.hpp"
#include "host/autograd_sparse.hpp"
#include "tests/grad_support.hpp"
#include "tests/ref/gather_scatter.hpp"
#include "tests/ref/norm.hpp"
#include "tests/ref/random.hpp"
#include "tests/ref/sparse_conv_ref.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::Tol;
using Vec = std::vector<double>;
using Idx = std::vector<int32_t>;

namespace {

using test::check_grad;
using test::weighted_sum;

// Random table: each entry -1 with probability 0.3, else a random row; the centre k is self.
Idx random_nbr(int n, int koff, uint64_t seed) {
    std::mt19937_64 rng(seed);
    Idx nbr(static_cast<size_t>(n) * koff);
    for (auto& v : nbr) v = rng() % 10 < 3 ? -1 : static_cast<int32_t>(rng() % n);
    for (int i = 0; i < n; ++i) nbr[static_cast<size_t>(i) * koff + koff / 2] = i;
    // duplicate-voxel-like asymmetry: rows 1.. point at row 0 instead of their own voxel mate
    for (int i = 1; i < n; i += 3) nbr[static_cast<size_t>(i) * koff] = 0;
    return nbr;
}

}  // namespace

TEST_CASE("ag::sparse_conv: two convs share one NbrTable; grads vs finite differences") {
    Device& dev = test::device();
    const int n = 41, c0 = 5, c1 = 7, c2 = 3, koff = 27;
    Idx nbr = random_nbr(n, koff, 5);
    auto x = test::randn(size_t(n) * c0, 6);
    auto w1 = test::randu(size_t(c1) * koff * c0, 7, -0.2f, 0.2f);
    auto w2 = test::randu(size_t(c2) * koff * c1, 8, -0.2f, 0.2f);
    auto b1 = test::randn(c1, 9), b2 = test::randn(c2, 10);
    auto g = test::randn(size_t(n) * c2, 11);
    ref::SpConvDims d1{n, n, koff, c0, c1}, d2{n, n, koff, c1, c2};
    auto fwd = [&](const Vec& xx, const Vec& ww1, const Vec& bb1, const Vec& ww2, const Vec& bb2) {
        return ref::sparse_conv_fwd(ref::sparse_conv_fwd(xx, nbr, ww1, bb1, d1), nbr, ww2, bb2, d2);
    };
    Vec xd = test::to_double(x), w1d = test::to_double(w1), w2d = test::to_double(w2);
    Vec b1d = test::to_double(b1), b2d = test::to_double(b2), gd = test::to_double(g);

    ag::Tape tape;
    ag::NbrTable table{Tensor::from_host_i32(dev, {n, koff}, nbr)};
    ag::Var vx = ag::leaf(Tensor::from_host(dev, {n, c0}, x), "x");
    ag::Var vw1 = ag::leaf(Tensor::from_host(dev, {c1, koff, c0}, w1), "w1");
    ag::Var vw2 = ag::leaf(Tensor::from_host(dev, {c2, 3, 3, 3, c1}, w2), "w2");  // spconv 5-D
    ag::Var vb1 = ag::leaf(Tensor::from_host(dev, {c1}, b1), "b1");
    ag::Var vb2 = ag::leaf(Tensor::from_host(dev, {c2}, b2), "b2");
    ag::NbrTable copy = table;  // copies share the transpose cache
    ag::Var y = ag::sparse_conv(tape, ag::sparse_conv(tape, vx, table, vw1, vb1), copy, vw2, vb2);
    RPF_CHECK_CLOSE(y->value.to_host(), fwd(xd, w1d, b1d, w2d, b2d), (Tol{2e-5, 2e-4}), "forward");
    CHECK_FALSE(table.has_transpose());
    tape.backward(weighted_sum(tape, y, g));
    CHECK(table.has_transpose());
    CHECK(&table.transpose(n) == &copy.transpose(n));
    check_grad([&](const Vec& v) { return fwd(v, w1d, b1d, w2d, b2d); }, xd, gd, vx->grad.to_host(),
               "dx");
    check_grad([&](const Vec& v) { return fwd(xd, v, b1d, w2d, b2d); }, w1d, gd,
               vw1->grad.to_host(), "dw1");
    check_grad([&](const Vec& v) { return fwd(xd, w1d, v, w2d, b2d); }, b1d, gd,
               vb1->grad.to_host(), "db1");
    check_grad([&](const Vec& v) { return fwd(xd, w1d, b1d, v, b2d); }, w2d, gd,
               vw2->grad.to_host(), "dw2");
    check_grad([&](const Vec& v) { return fwd(xd, w1d, b1d, w2d, v); }, b2d, gd,
               vb2->grad.to_host(), "db2");

    // without bias, and with x constant (no transpose needed): only dw
    ag::Tape t2;
    ag::NbrTable fresh{table.nbr};
    ag::Var cx = ag::constant(vx->value);
    ag::Var vw = ag::leaf(vw1->value, "w");
    ag::Var y2 = ag::sparse_conv(t2, cx, fresh, vw, nullptr);
    t2.backward(weighted_sum(t2, y2, test::randn(size_t(n) * c1, 12)));
    CHECK_FALSE(fresh.has_transpose());
    Vec g2 = test::to_double(test::randn(size_t(n) * c1, 12));
    check_grad([&](const Vec& v) { return ref::sparse_conv_fwd(xd, nbr, v, {}, d1); }, w1d, g2,
               vw->grad.to_host(), "dw (no bias)");
}

TEST_CASE("ag::batch_norm train and eval: forward, running stats, grads") {
    Device& dev = test::device();
    const int n = 37, c = 6;
    const double mom = 0.01, eps = 1e-3;
    auto x = test::randn(size_t(n) * c, 21, 1.5f);
    for (size_t i = 0; i < x.size(); ++i) x[i] += 0.3f * static_cast<float>(i % c);
    auto gm = test::randn(c, 22, 0.3f), bt = test::randn(c, 23);
    for (auto& v : gm) v += 1.0f;
    auto rm0 = test::randn(c, 24), rv0 = test::randu(c, 25, 0.5f, 2.0f);
    auto g = test::randn(size_t(n) * c, 26);
    Vec xd = test::to_double(x), gmd = test::to_double(gm), btd = test::to_double(bt);
    Vec gd = test::to_double(g);
    for (bool training : {true, false}) {
        CAPTURE(training);
        Tensor rm = Tensor::from_host(dev, {c}, rm0), rv = Tensor::from_host(dev, {c}, rv0);
        ag::Tape tape;
        ag::Var vx = ag::leaf(Tensor::from_host(dev, {n, c}, x));
        ag::Var vg = ag::leaf(Tensor::from_host(dev, {c}, gm));
        ag::Var vb = ag::leaf(Tensor::from_host(dev, {c}, bt));
        ag::Var y = ag::batch_norm(tape, vx, vg, vb, rm, rv, training);
        auto fwd = [&](const Vec& xx, const Vec& gg, const Vec& bb) {
            Vec m = test::to_double(rm0), v = test::to_double(rv0);
            return ref::batch_norm_fwd(xx, n, c, gg, bb, m, v, training, mom, eps);
        };
        RPF_CHECK_CLOSE(y->value.to_host(), fwd(xd, gmd, btd), (Tol{1e-5, 1e-4}), "forward");
        // running stats: PyTorch's r = (1 - m) r + m * stat with the unbiased batch variance,
        // written out here independently of the reference; unchanged in eval
        Vec want_m(c), want_v(c);
        for (int j = 0; j < c; ++j) {
            double mean = 0, ss = 0;
            for (int i = 0; i < n; ++i) mean += xd[size_t(i) * c + j];
            mean /= n;
            for (int i = 0; i < n; ++i) ss += std::pow(xd[size_t(i) * c + j] - mean, 2);
            want_m[j] = training ? (1 - mom) * rm0[j] + mom * mean : rm0[j];
            want_v[j] = training ? (1 - mom) * rv0[j] + mom * ss / (n - 1) : rv0[j];
        }
        RPF_CHECK_CLOSE(rm.to_host(), want_m, (Tol{1e-6, 1e-5}), "running_mean");
        RPF_CHECK_CLOSE(rv.to_host(), want_v, (Tol{1e-6, 1e-5}), "running_var");
        tape.backward(weighted_sum(tape, y, g));
        check_grad([&](const Vec& v) { return fwd(v, gmd, btd); }, xd, gd, vx->grad.to_host(),
                   "dx");
        check_grad([&](const Vec& v) { return fwd(xd, v, btd); }, gmd, gd, vg->grad.to_host(),
                   "dgamma");
        check_grad([&](const Vec& v) { return fwd(xd, gmd, v); }, btd, gd, vb->grad.to_host(),
                   "dbeta");
    }
    // a second training step keeps integrating the running stats
    Tensor rm = Tensor::from_host(dev, {c}, rm0), rv = Tensor::from_host(dev, {c}, rv0);
    ag::Tape tape;
    ag::Var vx = ag::constant(Tensor::from_host(dev, {n, c}, x));
    ag::Var vg = ag::constant(Tensor::from_host(dev, {c}, gm));
    ag::Var vb = ag::constant(Tensor::from_host(dev, {c}, bt));
    ag::batch_norm(tape, vx, vg, vb, rm, rv, true);
    ag::batch_norm(tape, vx, vg, vb, rm, rv, true);
    Vec m = test::to_double(rm0), v = test::to_double(rv0);
    ref::batch_norm_fwd(xd, n, c, gmd, btd, m, v, true, mom, eps);
    ref::batch_norm_fwd(xd, n, c, gmd, btd, m, v, true, mom, eps);
    RPF_CHECK_CLOSE(rm.to_host(), m, (Tol{1e-6, 1e-5}), "running_mean after 2 steps");
    RPF_CHECK_CLOSE(rv.to_host(), v, (Tol{1e-6, 1e-5}), "running_var after 2 steps");
    CHECK(tape.size() == 0);  // constants: nothing recorded
}

TEST_CASE("ag::gather_rows: repeated indices, backward scatter-add (own and given CSR)") {
    Device& dev = test::device();
    const int n = 29, c = 5, m = 71;
    std::mt19937_64 rng(31);
    Idx idx(m);
    for (auto& v : idx) v = static_cast<int32_t>(rng() % n);
    idx[3] = idx[4] = idx[5] = 7;
    auto src = test::randn(size_t(n) * c, 32);
    auto g = test::randn(size_t(m) * c, 33);
    Vec sd = test::to_double(src), gd = test::to_double(g);
    Tensor it = Tensor::from_host_i32(dev, {m}, idx);
    for (bool given : {false, true}) {
        CAPTURE(given);
        ag::Tape tape;
        ag::Var vs = ag::leaf(Tensor::from_host(dev, {n, c}, src));
        ag::Var y = given ? ag::gather_rows(tape, vs, it, ops::index_csr(it, n))
                          : ag::gather_rows(tape, vs, it);
        RPF_CHECK_CLOSE(y->value.to_host(), ref::gather_rows(sd, n, c, idx), (Tol{0, 0}),
                        "forward");
        tape.backward(weighted_sum(tape, y, g));
        auto got = vs->grad.to_host();
        RPF_CHECK_CLOSE(got, ref::scatter_add_rows(gd, c, idx, n), (Tol{1e-6, 1e-6}), "dsrc");
        check_grad([&](const Vec& v) { return ref::gather_rows(v, n, c, idx); }, sd, gd, got,
                   "dsrc vs FD");
    }
    Idx bad = idx;
    bad[0] = n;
    ag::Tape tape;
    ag::Var vs = ag::leaf(Tensor::from_host(dev, {n, c}, src));
    ag::Var y = ag::gather_rows(tape, vs, Tensor::from_host_i32(dev, {m}, bad));
    CHECK_THROWS_WITH_AS(tape.backward(weighted_sum(tape, y, g)), doctest::Contains("index_csr"),
                         Error);
}

TEST_CASE("ag::segment_max through a permutation: forward, ties to the first in segment order") {
    Device& dev = test::device();
    const int n = 30, c = 4;
    Idx offsets = {0, 1, 1, 5, 12, 20, 27};  // a length-1 and an empty segment; rows 27.. unused
    Idx perm(27);
    std::iota(perm.begin(), perm.end(), 0);
    std::mt19937_64 rng(41);
    std::shuffle(perm.begin(), perm.end(), rng);
    auto x = test::randn(size_t(n) * c, 42);
    // ties in segment 3 (positions 5..11): the max value twice, with the LATER position holding
    // the LOWER row, so "first in segment order" differs from "lowest row index"
    int pa = 6, pb = 10;
    if (perm[pa] < perm[pb]) std::swap(perm[pa], perm[pb]);
    for (int j = 0; j < c; ++j) x[size_t(perm[pa]) * c + j] = x[size_t(perm[pb]) * c + j] = 9.0f;
    auto g = test::randn(size_t(offsets.size() - 1) * c, 43);
    Vec xd = test::to_double(x), gd = test::to_double(g);
    ag::Tape tape;
    ag::Var vx = ag::leaf(Tensor::from_host(dev, {n, c}, x));
    ag::Var y =
        ag::segment_max(tape, vx, Tensor::from_host_i32(dev, {int64_t(offsets.size())}, offsets),
                        Tensor::from_host_i32(dev, {27}, perm));
    Idx am;
    Vec want = ref::segment_reduce(xd, n, c, offsets, perm, 2, &am);
    RPF_CHECK_CLOSE(y->value.to_host(), want, (Tol{0, 0}), "forward");
    tape.backward(weighted_sum(tape, y, g));
    auto dx = vx->grad.to_host();
    RPF_CHECK_CLOSE(dx, ref::segment_reduce_bwd(gd, c, offsets, perm, 2, am, n), (Tol{0, 0}), "dx");
    for (int j = 0; j < c; ++j) {
        CHECK(dx[size_t(perm[pa]) * c + j] == g[3 * c + j]);  // first in segment order
        CHECK(dx[size_t(perm[pb]) * c + j] == 0.0f);
    }
    for (int r = 27; r < n; ++r)  // rows outside every segment get no gradient
        for (int j = 0; j < c; ++j) CHECK(dx[size_t(r) * c + j] == 0.0f);
    // away from ties the max is differentiable: finite differences on a tie-free copy
    for (int j = 0; j < c; ++j) x[size_t(perm[pb]) * c + j] = -9.0f;
    Vec xf = test::to_double(x);
    ag::Tape t2;
    ag::Var vx2 = ag::leaf(Tensor::from_host(dev, {n, c}, x));
    ag::Var y2 =
        ag::segment_max(t2, vx2, Tensor::from_host_i32(dev, {int64_t(offsets.size())}, offsets),
                        Tensor::from_host_i32(dev, {27}, perm));
    t2.backward(weighted_sum(t2, y2, g));
    check_grad(
        [&](const Vec& v) { return ref::segment_reduce(v, n, c, offsets, perm, 2, nullptr); }, xf,
        gd, vx2->grad.to_host(), "dx vs FD", Tol{1e-6, 1e-5});
}

TEST_CASE("ag::drop_path: Philox mask, keep rate, determinism, identity cases, backward") {
    Device& dev = test::device();
    const int n = 20000, c = 3;
    const float p = 0.3f;
    const uint64_t seed = 1234, stream = 5;
    auto x = test::randn(size_t(n) * c, 51);
    ag::Var vx = ag::leaf(Tensor::from_host(dev, {n, c}, x));
    {
        ag::Tape tape;
        CHECK(ag::drop_path(tape, vx, 0.0f, true, seed, stream) == vx);
        CHECK(ag::drop_path(tape, vx, p, false, seed, stream) == vx);
        CHECK(tape.size() == 0);
    }
    // the mask against the host Philox: row r kept iff U_r >= p, U from (seed, stream << 32)
    Vec u = ref::philox_uniform(n, seed, stream << 32);
    ag::Tape tape;
    ag::Var y = ag::drop_path(tape, vx, p, true, seed, stream);
    auto yh = y->value.to_host();
    int kept = 0;
    Vec want(yh.size());
    for (int r = 0; r < n; ++r) {
        bool keep = u[r] >= p;
        kept += keep;
        for (int j = 0; j < c; ++j)
            want[size_t(r) * c + j] = keep ? x[size_t(r) * c + j] / (1.0 - p) : 0.0;
    }
    RPF_CHECK_CLOSE(yh, want, (Tol{1e-6, 1e-6}), "forward");
    // keep rate within 5 sigma of 1 - p
    double sigma = std::sqrt(n * p * (1 - p));
    CHECK(std::fabs(kept - n * (1 - p)) < 5 * sigma);
    // same (seed, stream) -> same mask; another stream or seed -> a different one; a shorter
    // draw (another global size, so other work-group splits) is the prefix of the longer one
    auto m1 = ag::drop_path_mask(dev, n, p, seed, stream).to_host();
    auto m2 = ag::drop_path_mask(dev, n, p, seed, stream).to_host();
    auto m3 = ag::drop_path_mask(dev, n, p, seed, stream + 1).to_host();
    auto m4 = ag::drop_path_mask(dev, n, p, seed + 1, stream).to_host();
    auto m5 = ag::drop_path_mask(dev, 777, p, seed, stream).to_host();
    CHECK(m1 == m2);
    CHECK(m1 != m3);
    CHECK(m1 != m4);
    CHECK(std::equal(m5.begin(), m5.end(), m1.begin()));
    int agree = 0;
    for (int r = 0; r < n; ++r) agree += (m1[r] != 0) == (m3[r] != 0);
    CHECK(agree < n * 0.7);  // independent masks agree on ~ p^2 + (1-p)^2 = 58 % of rows
    // backward: dx = dy * mask
    auto g = test::randn(size_t(n) * c, 52);
    tape.backward(weighted_sum(tape, y, g));
    auto dx = vx->grad.to_host();
    Vec wdx(dx.size());
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j)
            wdx[size_t(r) * c + j] = (u[r] >= p ? 1.0 / (1.0 - p) : 0.0) * g[size_t(r) * c + j];
    RPF_CHECK_CLOSE(dx, wdx, (Tol{1e-6, 1e-6}), "dx");
    // p == 1 drops everything; bad p throws
    auto z = ag::drop_path_mask(dev, 100, 1.0f, seed, stream).to_host();
    CHECK(std::all_of(z.begin(), z.end(), [](float v) { return v == 0.0f; }));
    CHECK_THROWS_AS(ag::drop_path(tape, vx, 1.5f, true, seed, stream), Error);
}
