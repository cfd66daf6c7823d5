// The row-wise ops the PTv3 encoder leans on (they were PTv3-only copies until folded into the
// generic ops): the erf GELU of ops::activation_fwd/bwd at its tails, ops::row_scale_add (the
// DropPath residual), the float4 path of ops::gather_rows, and their autograd wrappers (ag::gelu,
// ag::drop_path_add): forwards against double references (erf GELU, y + h * mask with the mask
// from the host Philox), device backwards against the analytic double derivative and against
// central finite differences of the double forward, non-zero buffer offsets, identity cases
// and bad arguments.
#include <doctest/doctest.h>

#include <cmath>
#include <functional>

#include "host/autograd_ops.hpp"
#include "host/autograd_sparse.hpp"
#include "host/ops/elementwise.hpp"
#include "host/ops/gather_scatter.hpp"
#include "tests/grad_support.hpp"
#include "tests/ref/random.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::Tol;
using Vec = std::vector<double>;

namespace {

double gelu_ref(double x) { return 0.5 * x * std::erfc(-x / std::sqrt(2.0)); }
double gelu_grad_ref(double x) {
    return 0.5 * std::erfc(-x / std::sqrt(2.0)) + x * std::exp(-0.5 * x * x) / std::sqrt(2 * M_PI);
}

using test::weighted_sum;
constexpr uint64_t kFdSeed = 23;  // the finite-difference coordinates this suite samples

void check_grad(const std::function<Vec(const Vec&)>& f, const Vec& x, const Vec& g,
                const std::vector<float>& got, const char* what) {
    test::check_grad(f, x, g, got, what, {2e-4, 2e-4}, kFdSeed);
}

}  // namespace

TEST_CASE("activation_fwd/bwd(kGelu): erf GELU and its derivative vs double, tails, offsets") {
    Device& dev = test::device();
    const int rows = 37, cols = 29;  // odd sizes: partial work-groups
    auto x = test::randn(size_t(rows) * cols, 3, 3.0f);
    x[0] = -12.0f;  // left tail: Phi(x) ~ 1e-33, relative precision must hold
    x[1] = 9.0f;
    x[2] = 0.0f;
    auto dy = test::randn(x.size(), 4);
    Tensor xt = test::at_offset(dev, {rows, cols}, x), dyt = test::at_offset(dev, {rows, cols}, dy);
    Vec want(x.size()), want_dx(x.size());
    for (size_t i = 0; i < x.size(); ++i) {
        want[i] = gelu_ref(x[i]);
        want_dx[i] = dy[i] * gelu_grad_ref(x[i]);
    }
    const auto gelu = ops::Act::kGelu;
    RPF_CHECK_CLOSE(ops::activation_fwd(gelu, xt).to_host(), want, (Tol{1e-6, 2e-6}),
                    "gelu forward");
    RPF_CHECK_CLOSE(ops::activation_bwd(gelu, xt, dyt).to_host(), want_dx, (Tol{1e-6, 2e-6}),
                    "gelu backward");
    // strided input goes through contiguous()
    Tensor xs = xt.transpose(0, 1);
    auto ys = ops::activation_fwd(gelu, xs).to_host();
    Vec want_s(x.size());
    for (int c = 0; c < cols; ++c)
        for (int r = 0; r < rows; ++r) want_s[size_t(c) * rows + r] = want[size_t(r) * cols + c];
    RPF_CHECK_CLOSE(ys, want_s, (Tol{1e-6, 2e-6}), "gelu transposed input");
    CHECK_THROWS_AS(ops::activation_bwd(gelu, xt, Tensor::zeros(dev, {rows, cols + 1})), Error);
}

TEST_CASE("ag::gelu: gradient vs finite differences of the double GELU") {
    Device& dev = test::device();
    const int n = 64, c = 5;
    auto x = test::randn(size_t(n) * c, 7, 2.0f);
    auto g = test::randn(x.size(), 8);
    ag::Var vx = ag::leaf(Tensor::from_host(dev, {n, c}, x));
    ag::Tape tape;
    ag::Var y = ag::gelu(tape, vx);
    Vec xd = test::to_double(x);
    auto f = [](const Vec& v) {
        Vec o(v.size());
        for (size_t i = 0; i < v.size(); ++i) o[i] = gelu_ref(v[i]);
        return o;
    };
    RPF_CHECK_CLOSE(y->value.to_host(), f(xd), (Tol{1e-6, 2e-6}), "forward");
    tape.backward(weighted_sum(tape, y, g));
    check_grad(f, xd, test::to_double(g), vx->grad.to_host(), "dx");
}

TEST_CASE("row_scale_add: y + h * m[row], without y, (N, 1) mask, bad shapes") {
    Device& dev = test::device();
    const int rows = 53, cols = 19;
    auto y = test::randn(size_t(rows) * cols, 11), h = test::randn(size_t(rows) * cols, 12);
    auto m = test::randu(rows, 13, -2.0f, 2.0f);
    m[3] = 0.0f;
    Tensor yt = test::at_offset(dev, {rows, cols}, y), ht = test::at_offset(dev, {rows, cols}, h);
    Tensor mt = test::at_offset(dev, {rows}, m);
    Vec want(y.size()), want_h(y.size());
    for (int r = 0; r < rows; ++r)
        for (int c = 0; c < cols; ++c) {
            size_t e = size_t(r) * cols + c;
            want_h[e] = double(h[e]) * m[r];
            want[e] = y[e] + want_h[e];
        }
    RPF_CHECK_CLOSE(ops::row_scale_add(yt, ht, mt).to_host(), want, (Tol{1e-6, 1e-6}), "with y");
    RPF_CHECK_CLOSE(ops::row_scale_add(Tensor(), ht, mt.view({rows, 1})).to_host(), want_h,
                    (Tol{1e-6, 1e-6}), "without y");
    CHECK_THROWS_AS(ops::row_scale_add(yt, ht, Tensor::zeros(dev, {rows + 1})), Error);
    CHECK_THROWS_AS(ops::row_scale_add(Tensor::zeros(dev, {rows, cols + 1}), ht, mt), Error);
}

TEST_CASE("ag::drop_path_add: y + DropPath(h) with the Philox mask; grads; identity cases") {
    Device& dev = test::device();
    const int n = 3000, c = 4;
    const float p = 0.25f;
    const uint64_t seed = 99, stream = 7;
    auto y = test::randn(size_t(n) * c, 21), h = test::randn(size_t(n) * c, 22);
    auto g = test::randn(size_t(n) * c, 23);
    Vec u = ref::philox_uniform(n, seed, stream << 32);
    Vec mask(n);
    for (int r = 0; r < n; ++r) mask[r] = u[r] >= p ? 1.0 / (1.0 - p) : 0.0;
    {  // p == 0 and eval: plain y + h
        ag::Var vy = ag::leaf(Tensor::from_host(dev, {n, c}, y));
        ag::Var vh = ag::leaf(Tensor::from_host(dev, {n, c}, h));
        ag::Tape tape;
        Vec sum(y.size());
        for (size_t i = 0; i < y.size(); ++i) sum[i] = double(y[i]) + h[i];
        RPF_CHECK_CLOSE(ag::drop_path_add(tape, vy, vh, 0.0f, true, seed, stream)->value.to_host(),
                        sum, (Tol{1e-6, 1e-6}), "p = 0");
        RPF_CHECK_CLOSE(ag::drop_path_add(tape, vy, vh, p, false, seed, stream)->value.to_host(),
                        sum, (Tol{1e-6, 1e-6}), "eval");
    }
    ag::Var vy = ag::leaf(Tensor::from_host(dev, {n, c}, y));
    ag::Var vh = ag::leaf(Tensor::from_host(dev, {n, c}, h));
    ag::Tape tape;
    ag::Var out = ag::drop_path_add(tape, vy, vh, p, true, seed, stream);
    Vec want(y.size());
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) {
            size_t e = size_t(r) * c + j;
            want[e] = y[e] + mask[r] * h[e];
        }
    RPF_CHECK_CLOSE(out->value.to_host(), want, (Tol{1e-6, 1e-6}), "forward");
    // equals the unfused drop_path followed by add
    {
        ag::Tape t2;
        auto ref2 = ag::add(t2, vy, ag::drop_path(t2, vh, p, true, seed, stream))->value.to_host();
        RPF_CHECK_CLOSE(out->value.to_host(), test::to_double(ref2), (Tol{1e-6, 1e-6}),
                        "vs drop_path + add");
    }
    tape.backward(weighted_sum(tape, out, g));
    // analytic: dy = g, dh = g * mask[row]; and finite differences of the double forward
    Vec gd = test::to_double(g), want_dh(g.size());
    for (int r = 0; r < n; ++r)
        for (int j = 0; j < c; ++j) want_dh[size_t(r) * c + j] = gd[size_t(r) * c + j] * mask[r];
    RPF_CHECK_CLOSE(vy->grad.to_host(), gd, (Tol{1e-6, 1e-6}), "dy");
    RPF_CHECK_CLOSE(vh->grad.to_host(), want_dh, (Tol{1e-6, 1e-6}), "dh");
    Vec yd = test::to_double(y), hd = test::to_double(h);
    auto f_h = [&](const Vec& v) {
        Vec o(v.size());
        for (int r = 0; r < n; ++r)
            for (int j = 0; j < c; ++j)
                o[size_t(r) * c + j] = yd[size_t(r) * c + j] + mask[r] * v[size_t(r) * c + j];
        return o;
    };
    auto f_y = [&](const Vec& v) {
        Vec o(v.size());
        for (int r = 0; r < n; ++r)
            for (int j = 0; j < c; ++j)
                o[size_t(r) * c + j] = v[size_t(r) * c + j] + mask[r] * hd[size_t(r) * c + j];
        return o;
    };
    check_grad(f_h, hd, gd, vh->grad.to_host(), "dh (finite differences)");
    check_grad(f_y, yd, gd, vy->grad.to_host(), "dy (finite differences)");
    CHECK_THROWS_AS(ag::drop_path_add(tape, vy, ag::leaf(Tensor::zeros(dev, {n, c + 1})), p, true,
                                      seed, stream),
                    Error);
}

TEST_CASE("gather_rows: float4 and scalar rows, zero rows out of range, no source rows") {
    Device& dev = test::device();
    const int n = 31, m = 45;
    std::vector<int32_t> idx(m);
    for (int r = 0; r < m; ++r) idx[r] = (r * 7 + 3) % n;
    idx[4] = -1;
    idx[9] = n;  // out of range: zero row
    idx[10] = idx[11] = 5;
    Tensor it = Tensor::from_host_i32(dev, {m}, idx);
    for (int c : {16, 6, 1}) {  // vec4 path, scalar path, single column
        auto src = test::randn(size_t(n) * c, 30 + c);
        Tensor st = test::at_offset(dev, {n, c}, src);  // offset 5: scalar path even for c = 16
        Tensor sa = Tensor::from_host(dev, {n, c}, src);
        Vec want(size_t(m) * c, 0.0);
        for (int r = 0; r < m; ++r)
            if (idx[r] >= 0 && idx[r] < n)
                for (int j = 0; j < c; ++j) want[size_t(r) * c + j] = src[size_t(idx[r]) * c + j];
        INFO("c = " << c);
        RPF_CHECK_CLOSE(ops::gather_rows(st, it).to_host(), want, (Tol{0, 0}), "offset src");
        RPF_CHECK_CLOSE(ops::gather_rows(sa, it).to_host(), want, (Tol{0, 0}), "aligned src");
    }
    // (N, A, B) rows, and an empty index list
    auto src3 = test::randn(size_t(n) * 8, 40);
    Tensor s3 = Tensor::from_host(dev, {n, 2, 4}, src3);
    Tensor g3 = ops::gather_rows(s3, it);
    CHECK(g3.shape() == Shape{m, 2, 4});
    auto g3h = g3.to_host();
    CHECK(g3h[size_t(12) * 8 + 5] == src3[size_t(idx[12]) * 8 + 5]);
    CHECK(ops::gather_rows(s3, Tensor::from_host_i32(dev, {0}, {})).numel() == 0);
    CHECK_THROWS_AS(ops::gather_rows(s3, Tensor::from_host(dev, {m}, std::vector<float>(m))),
                    Error);
    // a source without rows: every index is out of range, zero rows
    auto z = ops::gather_rows(Tensor::zeros(dev, {0, 3}), it).to_host();
    CHECK(z == std::vector<float>(size_t(m) * 3, 0.0f));
}
