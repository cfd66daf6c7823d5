// AdamW against a double-precision reference of torch.optim.AdamW over several steps, the
// global gradient norm and clipping against their definitions, and the autograd tape
// (accumulation for reused Vars, broadcasting backward) against analytic gradients.
#include <doctest/doctest.h>

#include <cmath>

#include "host/autograd_ops.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using namespace rpf::test;

TEST_CASE("AdamW matches the PyTorch update rule over 5 steps") {
    Device& dev = device();
    ops::AdamWConfig cfg;
    cfg.weight_decay = 0.01f;
    for (int64_t n : {1, 7, 93, 513, 5000}) {
        auto hp = randn(n, 1);
        Tensor p = Tensor::from_host(dev, {n}, hp), m = Tensor::zeros(dev, {n}),
               v = Tensor::zeros(dev, {n});
        std::vector<double> rp = to_double(hp), rm(n, 0.0), rv(n, 0.0);
        for (int step = 1; step <= 5; ++step) {
            auto hg = randn(n, 100 + step);
            Tensor g = Tensor::from_host(dev, {n}, hg);
            float lr = 1e-2f / step;
            ops::adamw_step(p, g, m, v, cfg, lr, step);
            for (int64_t i = 0; i < n; ++i) {
                rp[i] *= 1.0 - double(lr) * cfg.weight_decay;
                rm[i] = cfg.beta1 * rm[i] + (1 - double(cfg.beta1)) * hg[i];
                rv[i] = cfg.beta2 * rv[i] + (1 - double(cfg.beta2)) * double(hg[i]) * hg[i];
                double mh = rm[i] / (1 - std::pow(double(cfg.beta1), step));
                double vh = rv[i] / (1 - std::pow(double(cfg.beta2), step));
                rp[i] -= lr * mh / (std::sqrt(vh) + cfg.eps);
            }
        }
        RPF_CHECK_CLOSE(p.to_host(), rp, (Tol{1e-6, 1e-5}), "adamw param n=" << n);
        RPF_CHECK_CLOSE(m.to_host(), rm, (Tol{1e-6, 1e-5}), "adamw exp_avg n=" << n);
        RPF_CHECK_CLOSE(v.to_host(), rv, (Tol{1e-7, 1e-5}), "adamw exp_avg_sq n=" << n);
    }
    Tensor p = Tensor::zeros(dev, {4}), g = Tensor::zeros(dev, {5});
    CHECK_THROWS_WITH_AS(ops::adamw_step(p, g, p, p, cfg, 1e-3f, 1),
                         doctest::Contains("equal in size"), Error);
}

TEST_CASE("global gradient norm and clipping") {
    Device& dev = device();
    std::vector<int64_t> sizes = {1, 7, 93, 513, 5000, 20000};
    std::vector<Tensor> gs;
    std::vector<std::vector<float>> hs;
    double ref = 0;
    for (size_t i = 0; i < sizes.size(); ++i) {
        hs.push_back(randn(sizes[i], 40 + i));
        for (float x : hs.back()) ref += double(x) * x;
        gs.push_back(Tensor::from_host(dev, {sizes[i]}, hs.back()));
    }
    double ref_norm = std::sqrt(ref);
    std::vector<Tensor*> ptrs;
    for (auto& g : gs) ptrs.push_back(&g);
    double norm = ops::clip_grad_norm(ptrs, 1e9);  // no clipping
    CHECK(norm == doctest::Approx(ref_norm).epsilon(1e-6));
    CHECK(gs[3].to_host() == hs[3]);
    norm = ops::clip_grad_norm(ptrs, 0.5);
    CHECK(norm == doctest::Approx(ref_norm).epsilon(1e-6));
    double coef = 0.5 / (ref_norm + 1e-6);
    for (size_t i = 0; i < gs.size(); ++i) {
        std::vector<double> want(hs[i].size());
        for (size_t j = 0; j < want.size(); ++j) want[j] = hs[i][j] * coef;
        RPF_CHECK_CLOSE(gs[i].to_host(), want, (Tol{1e-7, 1e-5}), "clipped grad " << i);
    }
    CHECK(std::sqrt(ops::sum_of_squares(gs[5]) + ops::sum_of_squares(gs[4])) < 0.5);
}

TEST_CASE("autograd: reused Vars accumulate, broadcasting reduces, closures run in reverse") {
    Device& dev = device();
    // L = sum over (x*w + b) * x with x (3,4) leaf, w (4) leaf, b (1) leaf;
    // dL/dx = 2*x*w + b, dL/dw = sum_rows x^2, dL/db = sum x. The loss reduction uses a
    // mul by a constant ones vector and sum_to_shape through a broadcast add trick.
    auto hx = randn(12, 3), hw = randn(4, 4), hb = randn(1, 5);
    ag::Tape tape;
    ag::Var x = ag::leaf(Tensor::from_host(dev, {3, 4}, hx), "x");
    ag::Var w = ag::leaf(Tensor::from_host(dev, {4}, hw), "w");
    ag::Var b = ag::leaf(Tensor::from_host(dev, {1}, hb), "b");
    ag::Var y = ag::mul(tape, ag::add(tape, ag::mul(tape, x, w), b), x);  // (3, 4)
    // reduce to a scalar: s = y summed, via backward seed on a (1,)-shaped sum
    ag::Var s = ag::constant(ops::sum_to_shape(y->value, {1}));
    tape.record(s, [y](const Tensor& g) {
        Tensor ones = Tensor::full(y->value.device(), y->value.shape(), 1.0f);
        ag::accumulate(*y, ops::mul(ones, g));
    });
    double ref_loss = 0;
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 4; ++j) ref_loss += (hx[i * 4 + j] * hw[j] + hb[0]) * hx[i * 4 + j];
    CHECK(s->value.item() == doctest::Approx(ref_loss).epsilon(1e-5));
    tape.backward(s);
    std::vector<double> dx(12), dw(4, 0.0), db(1, 0.0);
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 4; ++j) {
            double xv = hx[i * 4 + j];
            dx[i * 4 + j] = 2 * xv * hw[j] + hb[0];
            dw[j] += xv * xv;
            db[0] += xv;
        }
    RPF_CHECK_CLOSE(x->grad.to_host(), dx, (Tol{1e-5, 1e-5}), "dx");
    RPF_CHECK_CLOSE(w->grad.to_host(), dw, (Tol{1e-5, 1e-5}), "dw");
    RPF_CHECK_CLOSE(b->grad.to_host(), db, (Tol{1e-5, 1e-5}), "db");
    CHECK(tape.size() == 0);
    CHECK_FALSE(y->grad.defined());  // intermediate grads are freed

    ag::ParamStore ps;
    ps.add("a.weight", Tensor::full(dev, {2, 3}, 1.0f));
    CHECK(ps.num_parameters() == 6);
    CHECK_THROWS_WITH_AS(ps.add("a.weight", Tensor::zeros(dev, {1})),
                         doctest::Contains("duplicate"), Error);
    CHECK_THROWS_WITH_AS(ps.get("b.weight"), doctest::Contains("b.weight"), Error);
}
