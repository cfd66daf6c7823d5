// Losses and full reductions against double references: MSE and BCE-with-logits (mean) at
// awkward sizes, extreme logits, gradients (reference by finite differences, device vs
// reference), and a bitwise check that the device sum follows its fixed reduction order.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>

#include "host/ops/loss.hpp"
#include "tests/ref/loss.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::at_offset;
using test::Tol;
using Vec = std::vector<double>;

namespace {

const int kSizes[] = {1, 7, 93, 513, 5000, 15000, (1 << 20) + 3};

}  // namespace

TEST_CASE("sum_all and mean_all: reference values and a fixed, device-independent order") {
    Device& dev = test::device();
    for (int n : kSizes) {
        CAPTURE(n);
        auto x = test::randn(n, 300 + n);
        for (auto& v : x) v += 0.25f;
        Tensor xt = at_offset(dev, {n}, x);
        test::Guarded s(dev, {1});
        ops::sum_all_into(xt, 1.0f, s.tensor());
        double ref = 0, abs_sum = 0;
        for (float v : x) ref += v, abs_sum += std::fabs(v);
        float got = s.tensor().item();
        RPF_CHECK_CLOSE(std::vector<float>{got}, Vec{ref}, (Tol{1e-6 * abs_sum, 1e-6}), "sum");
        CHECK(s.guards_intact());
        float emu = ref::emulate_device_sum(x, ops::kReducePartials);
        CHECK(std::memcmp(&got, &emu, sizeof(float)) == 0);
        float mean = ops::mean_all(xt).item();
        RPF_CHECK_CLOSE(std::vector<float>{mean}, Vec{ref / n}, (Tol{1e-6 * abs_sum / n, 1e-6}),
                        "mean");
    }
}

TEST_CASE("sum_all compensates rounding inside each partial (Kahan)") {
    // Every partial sees one large value, then 999 values below half an ulp of it: a plain
    // float sum would drop them all (an error of about 409 on a total of 4.1e7).
    Device& dev = test::device();
    const int g = ops::kReducePartials, n = g * 1000;
    std::vector<float> x(n, 1e-4f);
    for (int i = 0; i < g; ++i) x[i] = 1e4f;
    double ref = 0;
    for (float v : x) ref += v;
    float got = ops::sum_all(Tensor::from_host(dev, {n}, x)).item();
    CHECK(std::fabs(got - ref) < 16.0);  // float ulp at 4.1e7 is 4
}

TEST_CASE("mse_loss forward and backward") {
    Device& dev = test::device();
    for (int n : kSizes) {
        CAPTURE(n);
        auto p = test::randn(n, 400 + n), t = test::randn(n, 500 + n);
        Vec pd = test::to_double(p), td = test::to_double(t);
        Shape shape = n % 3 == 0 ? Shape{n / 3, 3} : Shape{n};
        Tensor pt = at_offset(dev, shape, p), tt = at_offset(dev, shape, t);
        test::Guarded l(dev, {1});
        ops::mse_loss_fwd_into(pt, tt, l.tensor());
        RPF_CHECK_CLOSE(l.tensor().to_host(), Vec{ref::mse_loss(pd, td)}, (Tol{1e-6, 1e-5}),
                        "loss");
        CHECK(l.guards_intact());
        test::Guarded dp(dev, shape);
        ops::mse_loss_bwd_into(pt, tt, Tensor::full(dev, {1}, 0.75f), dp.tensor());
        RPF_CHECK_CLOSE(dp.tensor().to_host(), ref::mse_loss_grad(pd, td, 0.75), (Tol{1e-9, 1e-5}),
                        "dpred");
        CHECK(dp.guards_intact());
    }
    Vec p = test::to_double(test::randn(11, 1)), t = test::to_double(test::randn(11, 2));
    auto fd = test::finite_diff([&](const Vec& v) { return ref::mse_loss(v, t); }, p);
    RPF_CHECK_CLOSE(test::to_float(ref::mse_loss_grad(p, t, 1.0)), fd, (Tol{1e-7, 1e-5}),
                    "ref grad vs finite differences");
    CHECK_THROWS_WITH_AS(ops::mse_loss_fwd(Tensor::zeros(dev, {4}), Tensor::zeros(dev, {5})),
                         doctest::Contains("mse_loss_fwd"), Error);
}

TEST_CASE("bce_with_logits forward and backward, stable at extreme logits") {
    Device& dev = test::device();
    for (int n : kSizes) {
        CAPTURE(n);
        auto x = test::randn(n, 600 + n, 4.0f);
        auto y = test::randu(n, 700 + n, 0.0f, 1.0f);
        for (int i = 0; i < n; ++i) y[i] = i % 3 == 0 ? 1.0f : i % 3 == 1 ? 0.0f : y[i];
        if (n > 4) x[0] = 80.0f, x[1] = -80.0f, x[2] = 30.0f, x[3] = -30.0f;
        Vec xd = test::to_double(x), yd = test::to_double(y);
        Tensor xt = at_offset(dev, {n}, x), yt = at_offset(dev, {n}, y);
        test::Guarded l(dev, {1});
        ops::bce_with_logits_fwd_into(xt, yt, l.tensor());
        RPF_CHECK_CLOSE(l.tensor().to_host(), Vec{ref::bce_with_logits(xd, yd)}, (Tol{1e-6, 1e-5}),
                        "loss");
        CHECK(l.guards_intact());
        test::Guarded dx(dev, {n});
        ops::bce_with_logits_bwd_into(xt, yt, Tensor::full(dev, {1}, 2.0f), dx.tensor());
        RPF_CHECK_CLOSE(dx.tensor().to_host(), ref::bce_with_logits_grad(xd, yd, 2.0),
                        (Tol{4e-7 * 2.0 / n, 1e-5}), "dlogits");
        CHECK(dx.guards_intact());
    }
    Vec x = test::to_double(test::randn(9, 3, 3.0f)), y = test::to_double(test::randu(9, 4, 0, 1));
    auto fd = test::finite_diff([&](const Vec& v) { return ref::bce_with_logits(v, y); }, x);
    RPF_CHECK_CLOSE(test::to_float(ref::bce_with_logits_grad(x, y, 1.0)), fd, (Tol{1e-7, 1e-5}),
                    "ref grad vs finite differences");
}
