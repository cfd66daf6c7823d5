// End-to-end autograd: a two-layer network (Linear -> GELU -> Linear, MSE) trained for 50 AdamW
// steps with gradient clipping on a fixed regression problem, on the device through the tape,
// and in double precision on the host with hand-written backward; the losses must agree at
// every step and the final loss must be well below the first. Also: a training step allocates
// no new device buffers after the first step.
#include <doctest/doctest.h>

#include <cmath>

#include "host/autograd_ops.hpp"
#include "tests/ref/elementwise.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using namespace rpf::test;

namespace {
struct RefNet {
    int in = 0, hid = 0, out = 0;
    std::vector<double> W1, b1, W2, b2;  // torch layout (out, in)
    std::vector<double> mW1, vW1, mb1, vb1, mW2, vW2, mb2, vb2;
    double step_loss(const std::vector<double>& X, const std::vector<double>& Y, int n, double lr,
                     int step, const ops::AdamWConfig& c, double clip) {
        std::vector<double> Z(n * hid), H(n * hid), P(n * out);
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < hid; ++j) {
                double s = b1[j];
                for (int k = 0; k < in; ++k) s += X[i * in + k] * W1[j * in + k];
                Z[i * hid + j] = s;
                H[i * hid + j] = ref::gelu_erf(s);
            }
        double loss = 0;
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < out; ++j) {
                double s = b2[j];
                for (int k = 0; k < hid; ++k) s += H[i * hid + k] * W2[j * hid + k];
                P[i * out + j] = s;
                loss += (s - Y[i * out + j]) * (s - Y[i * out + j]);
            }
        loss /= n * out;
        std::vector<double> dP(n * out), gW2(out * hid, 0), gb2(out, 0), dH(n * hid, 0),
            gW1(hid * in, 0), gb1(hid, 0);
        for (int i = 0; i < n * out; ++i) dP[i] = 2 * (P[i] - Y[i]) / (n * out);
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < out; ++j) {
                gb2[j] += dP[i * out + j];
                for (int k = 0; k < hid; ++k) {
                    gW2[j * hid + k] += dP[i * out + j] * H[i * hid + k];
                    dH[i * hid + k] += dP[i * out + j] * W2[j * hid + k];
                }
            }
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < hid; ++j) {
                double dz = dH[i * hid + j] * ref::gelu_erf_grad(Z[i * hid + j]);
                gb1[j] += dz;
                for (int k = 0; k < in; ++k) gW1[j * in + k] += dz * X[i * in + k];
            }
        double sq = 0;
        for (auto* g : {&gW1, &gb1, &gW2, &gb2})
            for (double v : *g) sq += v * v;
        double coef = clip / (std::sqrt(sq) + 1e-6);
        if (coef < 1)
            for (auto* g : {&gW1, &gb1, &gW2, &gb2})
                for (double& v : *g) v *= coef;
        auto adam = [&](std::vector<double>& p, std::vector<double>& g, std::vector<double>& m,
                        std::vector<double>& v) {
            for (size_t i = 0; i < p.size(); ++i) {
                p[i] *= 1 - lr * c.weight_decay;
                m[i] = c.beta1 * m[i] + (1 - c.beta1) * g[i];
                v[i] = c.beta2 * v[i] + (1 - c.beta2) * g[i] * g[i];
                double mh = m[i] / (1 - std::pow((double)c.beta1, step)),
                       vh = v[i] / (1 - std::pow((double)c.beta2, step));
                p[i] -= lr * mh / (std::sqrt(vh) + c.eps);
            }
        };
        adam(W1, gW1, mW1, vW1);
        adam(b1, gb1, mb1, vb1);
        adam(W2, gW2, mW2, vW2);
        adam(b2, gb2, mb2, vb2);
        return loss;
    }
};
}  // namespace

TEST_CASE("two-layer network trained for 50 steps matches the double-precision reference") {
    Device& dev = device();
    const int n = 93, in = 7, hid = 32, out = 3;
    auto X = randn(n * in, 1), W1 = randn(hid * in, 2, 0.3f), b1 = randn(hid, 3, 0.1f);
    auto W2 = randn(out * hid, 4, 0.2f), b2 = randn(out, 5, 0.1f);
    std::vector<float> Y(n * out);
    for (int i = 0; i < n; ++i)  // a smooth nonlinear target
        for (int j = 0; j < out; ++j)
            Y[i * out + j] = std::sin(X[i * in + j] + 0.5f * X[i * in + j + 3]);
    ag::ParamStore ps;
    ag::Var w1 = ps.add("l1.weight", Tensor::from_host(dev, {hid, in}, W1));
    ag::Var bb1 = ps.add("l1.bias", Tensor::from_host(dev, {hid}, b1));
    ag::Var w2 = ps.add("l2.weight", Tensor::from_host(dev, {out, hid}, W2));
    ag::Var bb2 = ps.add("l2.bias", Tensor::from_host(dev, {out}, b2));
    ops::AdamWConfig cfg{1e-2f, 0.9f, 0.999f, 1e-8f, 1e-2f};
    ag::AdamW opt(ps, cfg);
    RefNet ref;
    ref.in = in, ref.hid = hid, ref.out = out;
    ref.W1 = to_double(W1), ref.b1 = to_double(b1), ref.W2 = to_double(W2), ref.b2 = to_double(b2);
    for (auto* v : {&ref.mW1, &ref.vW1}) v->assign(hid * in, 0);
    for (auto* v : {&ref.mb1, &ref.vb1}) v->assign(hid, 0);
    for (auto* v : {&ref.mW2, &ref.vW2}) v->assign(out * hid, 0);
    for (auto* v : {&ref.mb2, &ref.vb2}) v->assign(out, 0);
    ag::Var x = ag::constant(Tensor::from_host(dev, {n, in}, X));
    Tensor y = Tensor::from_host(dev, {n, out}, Y);
    auto dX = to_double(X), dY = to_double(Y);
    double first = 0, last = 0, ref_last = 0;
    uint64_t creates_after_first = 0;
    for (int step = 1; step <= 50; ++step) {
        ag::Tape tape;
        ps.zero_grad();
        ag::Var h = ag::activation(tape, ops::Act::kGelu, ag::linear(tape, x, w1, bb1));
        ag::Var loss = ag::mse_loss(tape, ag::linear(tape, h, w2, bb2), y);
        double l = loss->value.item();
        tape.backward(loss);
        opt.step(cfg.lr, 1.0);
        double rl = ref.step_loss(dX, dY, n, cfg.lr, step, cfg, 1.0);
        CHECK_MESSAGE(std::fabs(l - rl) <= 1e-4 + 1e-3 * std::fabs(rl),
                      "step " << step << ": device " << l << ", reference " << rl);
        if (step == 1) first = l;
        if (step == 1) creates_after_first = dev.pool().stats().creates;
        last = l, ref_last = rl;
    }
    CHECK(dev.pool().stats().creates == creates_after_first);
    CHECK(last < 0.5 * first);
    MESSAGE("loss " << first << " -> " << last << " (reference " << ref_last << ")");
}
