// Normalisation ops against the double-precision references in tests/ref/norm.*: LayerNorm
// (with and without affine), AdaLN modulation, QK-norm on packed qkv blocks (in place too),
// BatchNorm1d train/eval. Forward at awkward sizes with guard bands, reference backward
// checked by finite differences, device backward against the reference backward.
#include <doctest/doctest.h>

#include <cmath>
#include <functional>

#include "host/ops/norm.hpp"
#include "tests/ref/norm.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::at_offset;
using test::dot;
using test::Tol;
using Vec = std::vector<double>;

namespace {

// Finite differences of L(x) = sum w * fwd(x) at sampled coordinates against `analytic`.
void check_fd(const std::function<Vec(const Vec&)>& fwd, const Vec& x, const Vec& w,
              const Vec& analytic, const char* what, Tol tol = {1e-6, 1e-5}) {
    auto idx = test::sample_indices(x.size(), 40, 99);
    auto fd = test::finite_diff([&](const Vec& xx) { return dot(w, fwd(xx)); }, x, idx);
    std::vector<float> got;
    Vec want;
    for (size_t k = 0; k < idx.size(); ++k) {
        got.push_back(static_cast<float>(analytic[idx[k]]));
        want.push_back(fd[k]);
    }
    // analytic is double; compare in double through a tolerance that dominates float rounding
    RPF_CHECK_CLOSE(got, want, (Tol{tol.atol + 1e-6, tol.rtol + 1e-6}), what);
}

struct RowCase {
    int rows, c;
};
const RowCase kRowCases[] = {{1, 512}, {7, 7}, {93, 64}, {513, 33}, {5000, 64}};

}  // namespace

TEST_CASE("layer_norm forward matches the reference, with and without affine") {
    Device& dev = test::device();
    for (bool affine : {true, false}) {
        for (auto [rows, c] : kRowCases) {
            CAPTURE(rows);
            CAPTURE(c);
            CAPTURE(affine);
            auto x = test::randn(size_t(rows) * c, 11 + rows, 2.0f);
            for (auto& v : x) v += 0.7f;
            auto g = test::randn(c, 12, 0.5f), b = test::randn(c, 13, 0.5f);
            for (auto& v : g) v += 1.0f;
            Tensor xt = at_offset(dev, {rows, c}, x);
            Tensor gt, bt;
            if (affine) gt = at_offset(dev, {c}, g), bt = at_offset(dev, {c}, b);
            test::Guarded y(dev, {rows, c}), m(dev, {rows}), r(dev, {rows});
            ops::LayerNormOut out{y.tensor(), m.tensor(), r.tensor()};
            ops::layer_norm_fwd_into(xt, gt, bt, 1e-5f, out);
            Vec mean, rstd;
            Vec ref = ref::layer_norm_fwd(test::to_double(x), rows, c,
                                          affine ? test::to_double(g) : Vec{},
                                          affine ? test::to_double(b) : Vec{}, 1e-5, &mean, &rstd);
            RPF_CHECK_CLOSE(y.tensor().to_host(), ref, (Tol{2e-5, 1e-4}), "y");
            RPF_CHECK_CLOSE(m.tensor().to_host(), mean, (Tol{1e-5, 1e-5}), "mean");
            RPF_CHECK_CLOSE(r.tensor().to_host(), rstd, (Tol{1e-6, 1e-5}), "rstd");
            CHECK(y.guards_intact());
            CHECK(m.guards_intact());
            CHECK(r.guards_intact());
        }
    }
}

TEST_CASE("layer_norm backward: reference vs finite differences, device vs reference") {
    Device& dev = test::device();
    {  // reference gradients by finite differences
        int rows = 5, c = 9;
        Vec x = test::to_double(test::randn(rows * c, 1, 1.5f));
        Vec g = test::to_double(test::randn(c, 2, 0.5f)), b = test::to_double(test::randn(c, 3));
        Vec w = test::to_double(test::randn(rows * c, 4));
        Vec dg, db;
        Vec dx = ref::layer_norm_bwd(x, w, rows, c, g, 1e-5, &dg, &db);
        check_fd([&](const Vec& xx) { return ref::layer_norm_fwd(xx, rows, c, g, b, 1e-5); }, x, w,
                 dx, "ref dx");
        check_fd([&](const Vec& gg) { return ref::layer_norm_fwd(x, rows, c, gg, b, 1e-5); }, g, w,
                 dg, "ref dgamma");
        check_fd([&](const Vec& bb) { return ref::layer_norm_fwd(x, rows, c, g, bb, 1e-5); }, b, w,
                 db, "ref dbeta");
        Vec dx0 = ref::layer_norm_bwd(x, w, rows, c, {}, 1e-5, nullptr, nullptr);
        check_fd([&](const Vec& xx) { return ref::layer_norm_fwd(xx, rows, c, {}, {}, 1e-5); }, x,
                 w, dx0, "ref dx (no affine)");
    }
    for (bool affine : {true, false}) {
        for (auto [rows, c] : kRowCases) {
            CAPTURE(rows);
            CAPTURE(c);
            CAPTURE(affine);
            auto x = test::randn(size_t(rows) * c, 21 + rows, 1.5f);
            auto dy = test::randn(size_t(rows) * c, 22 + rows);
            auto g = test::randn(c, 23, 0.5f), b = test::randn(c, 24);
            Tensor xt = at_offset(dev, {rows, c}, x), dyt = at_offset(dev, {rows, c}, dy);
            Tensor gt = affine ? Tensor::from_host(dev, {c}, g) : Tensor();
            Tensor bt = affine ? Tensor::from_host(dev, {c}, b) : Tensor();
            auto fwd = ops::layer_norm_fwd(xt, gt, bt, 1e-5f);
            test::Guarded dx(dev, {rows, c}), dg(dev, {c}), db(dev, {c});
            // accumulate onto existing values with beta 0.5
            auto prev_g = test::randn(c, 25), prev_b = test::randn(c, 26);
            dg.tensor().write_host(prev_g);
            db.tensor().write_host(prev_b);
            ops::layer_norm_bwd_into(xt, dyt, fwd.mean, fwd.rstd, gt, dx.tensor(),
                                     affine ? &dg.tensor() : nullptr,
                                     affine ? &db.tensor() : nullptr, 0.5f);
            Vec rdg, rdb;
            Vec rdx = ref::layer_norm_bwd(test::to_double(x), test::to_double(dy), rows, c,
                                          affine ? test::to_double(g) : Vec{}, 1e-5, &rdg, &rdb);
            RPF_CHECK_CLOSE(dx.tensor().to_host(), rdx, (Tol{1e-4, 1e-4}), "dx");
            CHECK(dx.guards_intact());
            if (affine) {
                for (int j = 0; j < c; ++j) rdg[j] += 0.5 * prev_g[j], rdb[j] += 0.5 * prev_b[j];
                RPF_CHECK_CLOSE(dg.tensor().to_host(), rdg, (Tol{1e-4, 1e-4}), "dgamma");
                RPF_CHECK_CLOSE(db.tensor().to_host(), rdb, (Tol{1e-4, 1e-4}), "dbeta");
                CHECK(dg.guards_intact());
                CHECK(db.guards_intact());
            }
        }
    }
}

TEST_CASE("adaln_modulate forward and backward with scale/shift as halves of (B, 2C)") {
    Device& dev = test::device();
    struct Case {
        int b, n, c;
    };
    for (auto [b, n, c] :
         {Case{1, 1, 512}, Case{2, 7, 7}, Case{3, 93, 64}, Case{2, 513, 33}, Case{1, 5000, 64}}) {
        CAPTURE(b);
        CAPTURE(n);
        CAPTURE(c);
        auto x = test::randn(size_t(b) * n * c, 31 + n);
        auto ss = test::randn(size_t(b) * 2 * c, 32 + n, 0.5f);  // [scale, shift] per object
        auto dy = test::randn(size_t(b) * n * c, 33 + n);
        Vec scale(size_t(b) * c), shift(size_t(b) * c);
        for (int o = 0; o < b; ++o)
            for (int j = 0; j < c; ++j) {
                scale[size_t(o) * c + j] = ss[size_t(o) * 2 * c + j];
                shift[size_t(o) * c + j] = ss[size_t(o) * 2 * c + c + j];
            }
        Tensor xt = at_offset(dev, {b, n, c}, x);
        Tensor sst = at_offset(dev, {b, 2 * c}, ss);
        Tensor st = sst.narrow(1, 0, c), sht = sst.narrow(1, c, c);
        test::Guarded y(dev, {b, n, c});
        ops::adaln_modulate_fwd_into(xt, st, sht, y.tensor());
        Vec xd = test::to_double(x);
        RPF_CHECK_CLOSE(y.tensor().to_host(), ref::adaln_modulate_fwd(xd, scale, shift, b, n, c),
                        (Tol{1e-5, 1e-5}), "y");
        CHECK(y.guards_intact());

        test::Guarded dx(dev, {b, n, c}), dss(dev, {b, 2 * c});
        auto prev = test::randn(size_t(b) * 2 * c, 34);
        dss.tensor().write_host(prev);
        Tensor ds = dss.tensor().narrow(1, 0, c), dsh = dss.tensor().narrow(1, c, c);
        ops::adaln_modulate_bwd_into(xt, st, at_offset(dev, {b, n, c}, dy), dx.tensor(), ds, dsh,
                                     1.0f);
        Vec rdx, rds, rdsh;
        ref::adaln_modulate_bwd(xd, scale, test::to_double(dy), b, n, c, &rdx, &rds, &rdsh);
        Vec rdss(size_t(b) * 2 * c);
        for (int o = 0; o < b; ++o)
            for (int j = 0; j < c; ++j) {
                size_t k = size_t(o) * 2 * c + j;
                rdss[k] = rds[size_t(o) * c + j] + prev[k];
                rdss[size_t(o) * 2 * c + c + j] =
                    rdsh[size_t(o) * c + j] + prev[size_t(o) * 2 * c + c + j];
            }
        RPF_CHECK_CLOSE(dx.tensor().to_host(), rdx, (Tol{1e-5, 1e-5}), "dx");
        RPF_CHECK_CLOSE(dss.tensor().to_host(), rdss, (Tol{1e-4, 1e-4}), "dscale|dshift");
        CHECK(dx.guards_intact());
        CHECK(dss.guards_intact());
    }
    {  // reference gradients by finite differences
        int b = 2, n = 3, c = 4;
        Vec x = test::to_double(test::randn(b * n * c, 41));
        Vec w = test::to_double(test::randn(b * n * c, 42));
        Vec s = test::to_double(test::randn(b * c, 43));
        Vec t = test::to_double(test::randn(b * c, 44));
        Vec dx, ds, dt;
        ref::adaln_modulate_bwd(x, s, w, b, n, c, &dx, &ds, &dt);
        check_fd([&](const Vec& v) { return ref::adaln_modulate_fwd(v, s, t, b, n, c); }, x, w, dx,
                 "ref dx");
        check_fd([&](const Vec& v) { return ref::adaln_modulate_fwd(x, v, t, b, n, c); }, s, w, ds,
                 "ref dscale");
        check_fd([&](const Vec& v) { return ref::adaln_modulate_fwd(x, s, v, b, n, c); }, t, w, dt,
                 "ref dshift");
    }
    CHECK_THROWS_WITH_AS(
        ops::adaln_modulate_fwd(Tensor::zeros(dev, {2, 3, 4}), Tensor::zeros(dev, {3, 4}),
                                Tensor::zeros(dev, {2, 4})),
        doctest::Contains("adaln_modulate_fwd"), Error);
}

TEST_CASE("qk_norm on q/k blocks of a packed qkv tensor, in place and into new tensors") {
    Device& dev = test::device();
    struct Case {
        int t, h, d;
    };
    for (auto [t, h, d] :
         {Case{1, 8, 64}, Case{7, 8, 64}, Case{93, 2, 16}, Case{513, 3, 5}, Case{5000, 2, 16}}) {
        CAPTURE(t);
        CAPTURE(h);
        CAPTURE(d);
        int hd = h * d, w = 3 * hd;
        auto qkv = test::randn(size_t(t) * w, 51 + t, 3.0f);
        for (int j = 0; j < hd; ++j) qkv[size_t(t / 2) * w + j] = 0.0f;  // a zero q row: clamp
        auto gamma = test::randn(size_t(hd), 52, 0.3f);
        for (auto& v : gamma) v += 1.0f;
        Vec q(size_t(t) * hd), k(size_t(t) * hd);
        for (int r = 0; r < t; ++r)
            for (int j = 0; j < hd; ++j) {
                q[size_t(r) * hd + j] = qkv[size_t(r) * w + j];
                k[size_t(r) * hd + j] = qkv[size_t(r) * w + hd + j];
            }
        Vec gd = test::to_double(gamma);
        Vec rq = ref::qk_norm_fwd(q, gd, t, h, d, 1e-6);
        Vec rk = ref::qk_norm_fwd(k, gd, t, h, d, 1e-6);
        Tensor qkvt = at_offset(dev, {t, w}, qkv);
        Tensor gt = Tensor::from_host(dev, {h, d}, gamma);
        // q into a new guarded tensor
        test::Guarded qo(dev, {t, hd});
        ops::qk_norm_fwd_into(qkvt.narrow(1, 0, hd), gt, qo.tensor());
        RPF_CHECK_CLOSE(qo.tensor().to_host(), rq, (Tol{1e-5, 1e-5}), "q normalised");
        CHECK(qo.guards_intact());
        // k in place: the q and v blocks must stay untouched
        Tensor kv = qkvt.narrow(1, hd, hd);
        ops::qk_norm_fwd_into(kv, gt, kv);
        auto after = qkvt.to_host();
        Vec want(after.size());
        for (int r = 0; r < t; ++r)
            for (int j = 0; j < w; ++j)
                want[size_t(r) * w + j] =
                    j >= hd && j < 2 * hd ? rk[size_t(r) * hd + j - hd] : qkv[size_t(r) * w + j];
        RPF_CHECK_CLOSE(after, want, (Tol{1e-5, 1e-5}), "k normalised in place");

        // backward: dx written into the q block of a guarded (t, 3hd) gradient
        auto dy = test::randn(size_t(t) * hd, 53 + t);
        Tensor xq = at_offset(dev, {t, w}, qkv).narrow(1, 0, hd);
        test::Guarded dqkv(dev, {t, w}), dg(dev, {h, d});
        dqkv.tensor().zero_();
        auto prev = test::randn(size_t(hd), 54);
        dg.tensor().write_host(prev);
        Tensor dq = dqkv.tensor().narrow(1, 0, hd);
        ops::qk_norm_bwd_into(xq, gt, at_offset(dev, {t, hd}, dy), dq, &dg.tensor(), 2.0f);
        Vec rdx, rdg;
        ref::qk_norm_bwd(q, gd, test::to_double(dy), t, h, d, 1e-6, &rdx, &rdg);
        Vec want_d(size_t(t) * w, 0.0);
        for (int r = 0; r < t; ++r)
            for (int j = 0; j < hd; ++j) want_d[size_t(r) * w + j] = rdx[size_t(r) * hd + j];
        for (int j = 0; j < hd; ++j) rdg[j] += 2.0 * prev[j];
        RPF_CHECK_CLOSE(dqkv.tensor().to_host(), want_d, (Tol{1e-4, 1e-4}), "dq");
        RPF_CHECK_CLOSE(dg.tensor().to_host(), rdg, (Tol{1e-4, 1e-4}), "dgamma");
        CHECK(dqkv.guards_intact());
        CHECK(dg.guards_intact());
    }
    {  // reference gradients by finite differences (rows with |x| well above eps)
        int t = 3, h = 2, d = 5;
        Vec x = test::to_double(test::randn(t * h * d, 61));
        Vec w = test::to_double(test::randn(t * h * d, 62));
        Vec g = test::to_double(test::randn(h * d, 63));
        Vec dx, dg;
        ref::qk_norm_bwd(x, g, w, t, h, d, 1e-6, &dx, &dg);
        check_fd([&](const Vec& v) { return ref::qk_norm_fwd(v, g, t, h, d, 1e-6); }, x, w, dx,
                 "ref dx");
        check_fd([&](const Vec& v) { return ref::qk_norm_fwd(x, v, t, h, d, 1e-6); }, g, w, dg,
                 "ref dgamma");
        // below eps the divisor is the constant eps: y is linear in x
        Vec xs(h * d, 1e-8);
        Vec ws = test::to_double(test::randn(h * d, 64));
        Vec dxs;
        ref::qk_norm_bwd(xs, g, ws, 1, h, d, 1e-6, &dxs, nullptr);
        auto fd = test::finite_diff(
            [&](const Vec& v) { return dot(ws, ref::qk_norm_fwd(v, g, 1, h, d, 1e-6)); }, xs, {},
            1e-9);
        RPF_CHECK_CLOSE(test::to_float(dxs), fd, (Tol{1e-3, 1e-6}), "ref dx below eps");
    }
    CHECK_THROWS_WITH_AS(ops::qk_norm_fwd(Tensor::zeros(dev, {4, 10}), Tensor::zeros(dev, {2, 4})),
                         doctest::Contains("qk_norm_fwd"), Error);
}

TEST_CASE("batch_norm train and eval forward, running statistics, backward") {
    Device& dev = test::device();
    const float eps = ops::kPtv3BnEps, mom = ops::kPtv3BnMomentum;
    for (bool training : {true, false}) {
        for (auto [n, c] : kRowCases) {
            if (training && n < 2) continue;
            CAPTURE(n);
            CAPTURE(c);
            CAPTURE(training);
            auto x = test::randn(size_t(n) * c, 71 + n, 2.0f);
            for (auto& v : x) v -= 1.5f;
            auto g = test::randn(c, 72, 0.3f), b = test::randn(c, 73);
            for (auto& v : g) v += 1.0f;
            auto rm = test::randn(c, 74), rv = test::randu(c, 75, 0.5f, 2.0f);
            Tensor xt = at_offset(dev, {n, c}, x);
            Tensor gt = Tensor::from_host(dev, {c}, g), bt = Tensor::from_host(dev, {c}, b);
            Tensor rmt = Tensor::from_host(dev, {c}, rm), rvt = Tensor::from_host(dev, {c}, rv);
            test::Guarded y(dev, {n, c}), m(dev, {c}), r(dev, {c});
            ops::BatchNormOut out{y.tensor(), m.tensor(), r.tensor()};
            ops::batch_norm_fwd_into(xt, gt, bt, rmt, rvt, training, mom, eps, out);
            Vec xd = test::to_double(x), gd = test::to_double(g), bd = test::to_double(b);
            Vec rmd = test::to_double(rm), rvd = test::to_double(rv);
            Vec rmd0 = rmd, rvd0 = rvd;
            Vec ref = ref::batch_norm_fwd(xd, n, c, gd, bd, rmd, rvd, training, mom, eps);
            RPF_CHECK_CLOSE(y.tensor().to_host(), ref, (Tol{2e-5, 1e-4}), "y");
            RPF_CHECK_CLOSE(rmt.to_host(), rmd, (Tol{1e-6, 1e-5}), "running_mean");
            RPF_CHECK_CLOSE(rvt.to_host(), rvd, (Tol{1e-6, 1e-5}), "running_var");
            CHECK(y.guards_intact());
            CHECK(m.guards_intact());
            CHECK(r.guards_intact());

            auto dy = test::randn(size_t(n) * c, 76 + n);
            test::Guarded dx(dev, {n, c}), dg(dev, {c}), db(dev, {c});
            ops::batch_norm_bwd_into(xt, at_offset(dev, {n, c}, dy), m.tensor(), r.tensor(), gt,
                                     training, dx.tensor(), &dg.tensor(), &db.tensor(), 0.0f);
            Vec rdx, rdg, rdb;
            ref::batch_norm_bwd(xd, test::to_double(dy), n, c, gd, rmd0, rvd0, training, eps, &rdx,
                                &rdg, &rdb);
            RPF_CHECK_CLOSE(dx.tensor().to_host(), rdx, (Tol{1e-4, 1e-4}), "dx");
            RPF_CHECK_CLOSE(dg.tensor().to_host(), rdg, (Tol{2e-4, 1e-4}), "dgamma");
            RPF_CHECK_CLOSE(db.tensor().to_host(), rdb, (Tol{2e-4, 1e-4}), "dbeta");
            CHECK(dx.guards_intact());
            CHECK(dg.guards_intact());
            CHECK(db.guards_intact());
        }
    }
    for (bool training : {true, false}) {  // reference gradients by finite differences
        CAPTURE(training);
        int n = 6, c = 3;
        Vec x = test::to_double(test::randn(n * c, 81, 2.0f));
        Vec w = test::to_double(test::randn(n * c, 82));
        Vec g = test::to_double(test::randn(c, 83)), b = test::to_double(test::randn(c, 84));
        Vec rm = test::to_double(test::randn(c, 85));
        Vec rv = test::to_double(test::randu(c, 86, 0.5f, 2.0f));
        Vec dx, dg, db;
        ref::batch_norm_bwd(x, w, n, c, g, rm, rv, training, 1e-3, &dx, &dg, &db);
        auto f = [&](const Vec& xx, const Vec& gg, const Vec& bb) {
            Vec m2 = rm, v2 = rv;
            return ref::batch_norm_fwd(xx, n, c, gg, bb, m2, v2, training, 0.01, 1e-3);
        };
        check_fd([&](const Vec& v) { return f(v, g, b); }, x, w, dx, "ref dx");
        check_fd([&](const Vec& v) { return f(x, v, b); }, g, w, dg, "ref dgamma");
        check_fd([&](const Vec& v) { return f(x, g, v); }, b, w, db, "ref dbeta");
    }
    Tensor rm = Tensor::zeros(dev, {4}), rv = Tensor::full(dev, {4}, 1.0f);
    CHECK_THROWS_WITH_AS(ops::batch_norm_fwd(Tensor::zeros(dev, {1, 4}), Tensor::zeros(dev, {4}),
                                             Tensor::zeros(dev, {4}), rm, rv, true, mom, eps),
                         doctest::Contains("more than 1 value"), Error);
    CHECK_THROWS_WITH_AS(ops::batch_norm_fwd(Tensor::zeros(dev, {3, 4}), Tensor::zeros(dev, {5}),
                                             Tensor::zeros(dev, {4}), rm, rv, true, mom, eps),
                         doctest::Contains("batch_norm_fwd"), Error);
}
