// Element-wise ops against double references: broadcasting binary ops over awkward shapes and
// strided inputs, sum-to-shape, axpy, activations and GEGLU, forward and backward (the
// reference backward is checked by finite differences first).
#include <doctest/doctest.h>

#include <cmath>

#include "host/ops/elementwise.hpp"
#include "tests/ref/elementwise.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using namespace rpf::test;

namespace {
// Reference broadcasting: index of `shape` element for an output multi-index.
std::vector<double> ref_binary(int op, const std::vector<double>& a, const Shape& as,
                               const std::vector<double>& b, const Shape& bs, const Shape& os) {
    int64_t n = shape_numel(os);
    std::vector<double> out(n);
    auto idx = [&](int64_t i, const Shape& s) {
        int64_t off = 0, mul = 1;
        int64_t rem = i;
        std::vector<int64_t> coord(os.size());
        for (int d = static_cast<int>(os.size()) - 1; d >= 0; --d)
            coord[d] = rem % os[d], rem /= os[d];
        int shift = static_cast<int>(os.size() - s.size());
        for (int d = static_cast<int>(s.size()) - 1; d >= 0; --d) {
            int64_t c = s[d] == 1 ? 0 : coord[d + shift];
            off += c * mul;
            mul *= s[d];
        }
        return off;
    };
    for (int64_t i = 0; i < n; ++i) {
        double x = a[idx(i, as)], y = b[idx(i, bs)];
        out[i] = op == 0 ? x + y : op == 1 ? x - y : op == 2 ? x * y : x / y;
    }
    return out;
}
}  // namespace

TEST_CASE("binary ops broadcast like NumPy") {
    Device& dev = device();
    struct Case {
        Shape a, b;
    };
    std::vector<Case> cases = {{{1}, {1}},           {{7}, {1}},          {{93, 5}, {5}},
                               {{513, 3}, {513, 1}}, {{2, 1, 7}, {4, 1}}, {{5000, 3}, {1, 3}},
                               {{93, 13}, {93, 13}}, {{37, 40}, {40}},    {{11, 21}, {21}}};
    for (auto& c : cases)
        for (int op = 0; op < 3; ++op) {
            auto ha = randn(shape_numel(c.a), 1 + op);
            auto hb = randu(shape_numel(c.b), 2 + op, 0.5f, 2.0f);
            Tensor a = Tensor::from_host(dev, c.a, ha), b = Tensor::from_host(dev, c.b, hb);
            Tensor out = ops::binary(static_cast<ops::Binary>(op), a, b);
            Shape os = ops::broadcast_shape("t", c.a, c.b);
            CHECK(out.shape() == os);
            RPF_CHECK_CLOSE(
                out.to_host(), ref_binary(op, to_double(ha), c.a, to_double(hb), c.b, os),
                (Tol{1e-6, 1e-6}), "op " << op << " " << shape_str(c.a) << "," << shape_str(c.b));
        }
    // strided (transposed) input
    auto h = randn(6 * 4, 9);
    Tensor t = Tensor::from_host(dev, {6, 4}, h).transpose(0, 1);  // (4, 6)
    Tensor one = Tensor::full(dev, {1}, 1.0f);
    auto got = ops::add(t, one).to_host();
    for (int i = 0; i < 4; ++i)
        for (int j = 0; j < 6; ++j) CHECK(got[i * 6 + j] == doctest::Approx(h[j * 4 + i] + 1.0f));
    CHECK_THROWS_WITH_AS(ops::add(Tensor::zeros(dev, {3, 4}), Tensor::zeros(dev, {5})),
                         doctest::Contains("do not broadcast"), Error);
    CHECK_THROWS_WITH_AS(ops::add(Tensor::zeros(dev, {0, 4}), Tensor::zeros(dev, {4})),
                         doctest::Contains("is empty"), Error);
}

TEST_CASE("sum_to_shape is the backward of broadcasting (with accumulate)") {
    Device& dev = device();
    struct Case {
        Shape g, target;
    };
    for (auto& c : std::vector<Case>{{{5000, 3}, {3}},
                                     {{93, 7}, {93, 1}},
                                     {{2, 3, 4}, {1, 3, 1}},
                                     {{7}, {7}},
                                     {{1}, {1}},
                                     {{4, 513}, {513}}}) {
        auto hg = randn(shape_numel(c.g), 3);
        Tensor g = Tensor::from_host(dev, c.g, hg);
        // reference: out[j] = sum of g over elements that broadcast from target index j
        std::vector<double> ref(shape_numel(c.target), 0.0);
        Shape aligned(c.g.size(), 1);
        for (size_t i = 0; i < c.target.size(); ++i)
            aligned[c.g.size() - c.target.size() + i] = c.target[i];
        for (int64_t i = 0; i < shape_numel(c.g); ++i) {
            int64_t rem = i, off = 0, mul = 1;
            std::vector<int64_t> coord(c.g.size());
            for (int d = static_cast<int>(c.g.size()) - 1; d >= 0; --d)
                coord[d] = rem % c.g[d], rem /= c.g[d];
            for (int d = static_cast<int>(c.g.size()) - 1; d >= 0; --d) {
                off += (aligned[d] == 1 ? 0 : coord[d]) * mul;
                mul *= aligned[d];
            }
            ref[off] += hg[i];
        }
        Guarded out(dev, c.target);
        auto prev = randn(shape_numel(c.target), 4);
        out.tensor().write_host(prev);
        ops::sum_to_shape_into(g, out.tensor(), 0.5f);
        for (size_t j = 0; j < ref.size(); ++j) ref[j] += 0.5 * prev[j];
        RPF_CHECK_CLOSE(out.tensor().to_host(), ref, (Tol{1e-4, 1e-5}),
                        "sum_to_shape " << shape_str(c.g));
        CHECK(out.guards_intact());
    }
}

TEST_CASE("axpy and scale") {
    Device& dev = device();
    for (int64_t n : {1, 7, 93, 513, 5000}) {
        auto hy = randn(n, 5), hx = randn(n, 6);
        Tensor y = Tensor::from_host(dev, {n}, hy), x = Tensor::from_host(dev, {n}, hx);
        ops::axpy_(y, -0.25f, x);
        std::vector<double> ref(n), ref2(n);
        for (int64_t i = 0; i < n; ++i) ref[i] = hy[i] - 0.25 * hx[i], ref2[i] = 3.0 * hx[i] + 1.0;
        RPF_CHECK_CLOSE(y.to_host(), ref, Tol{}, "axpy n=" << n);
        RPF_CHECK_CLOSE(ops::scale(x, 3.0f, 1.0f).to_host(), ref2, Tol{}, "scale n=" << n);
    }
}

TEST_CASE("activations forward and backward (GELU erf, SiLU, ReLU)") {
    Device& dev = device();
    for (int64_t n : {1, 7, 93, 513, 5000}) {
        auto hx = randn(n, 10 + n, 2.5f);
        for (int act = 0; act < 3; ++act) {
            auto f = [act](double x) {
                return act == 0 ? ref::gelu_erf(x) : act == 1 ? ref::silu(x) : std::max(x, 0.0);
            };
            auto fg = [act](double x) {
                return act == 0   ? ref::gelu_erf_grad(x)
                       : act == 1 ? ref::silu_grad(x)
                                  : (x > 0 ? 1.0 : 0.0);
            };
            // (a) reference gradient vs finite differences (skip ReLU's kink region)
            for (size_t i = 0; i < std::min<size_t>(n, 32); ++i) {
                double x = hx[i];
                if (act == 2 && std::fabs(x) < 1e-3) continue;
                auto fd = finite_diff([&](const std::vector<double>& v) { return f(v[0]); }, {x});
                CHECK(fd[0] == doctest::Approx(fg(x)).epsilon(1e-6));
            }
            auto hdy = randn(n, 99);
            Tensor x = Tensor::from_host(dev, {n}, hx), dy = Tensor::from_host(dev, {n}, hdy);
            std::vector<double> ry(n), rdx(n);
            for (int64_t i = 0; i < n; ++i) ry[i] = f(hx[i]), rdx[i] = hdy[i] * fg(hx[i]);
            RPF_CHECK_CLOSE(ops::activation_fwd(static_cast<ops::Act>(act), x).to_host(), ry,
                            (Tol{1e-6, 1e-5}), "act fwd " << act);
            RPF_CHECK_CLOSE(ops::activation_bwd(static_cast<ops::Act>(act), x, dy).to_host(), rdx,
                            (Tol{1e-6, 1e-5}), "act bwd " << act);
        }
    }
}

TEST_CASE("GEGLU forward and backward") {
    Device& dev = device();
    for (auto [rows, h] : {std::pair{1, 24}, {7, 13}, {93, 24}, {513, 21}, {5, 3}}) {
        CAPTURE(rows);
        CAPTURE(h);
        auto hx = randn(rows * 2 * h, rows, 1.5f), hdy = randn(rows * h, rows + 1);
        auto dx = to_double(hx), ddy = to_double(hdy);
        // reference backward vs finite differences of L = sum(dy * y)
        auto loss = [&](const std::vector<double>& v) {
            auto y = ref::geglu_fwd(v, rows, h);
            double s = 0;
            for (size_t i = 0; i < y.size(); ++i) s += ddy[i] * y[i];
            return s;
        };
        auto idx = sample_indices(dx.size(), 64, 7);
        auto fd = finite_diff(loss, dx, idx);
        auto rb = ref::geglu_bwd(dx, ddy, rows, h);
        for (size_t k = 0; k < idx.size(); ++k)
            CHECK(fd[k] == doctest::Approx(rb[idx[k]]).epsilon(1e-6));
        Tensor x = Tensor::from_host(dev, {rows, 2 * h}, hx),
               dy = Tensor::from_host(dev, {rows, h}, hdy);
        RPF_CHECK_CLOSE(ops::geglu_fwd(x).to_host(), ref::geglu_fwd(dx, rows, h), (Tol{1e-6, 1e-5}),
                        "geglu fwd");
        RPF_CHECK_CLOSE(ops::geglu_bwd(x, dy).to_host(), rb, (Tol{1e-6, 1e-5}), "geglu bwd");
    }
}
