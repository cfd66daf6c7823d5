// Row softmax against the double reference: awkward sizes, large offsets, rows of -inf (zeros,
// never NaN), guard bands; reference backward by finite differences, device vs reference.
#include <doctest/doctest.h>

#include <cmath>
#include <functional>
#include <limits>

#include "host/ops/softmax.hpp"
#include "tests/ref/softmax.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;
using test::at_offset;
using test::Tol;
using Vec = std::vector<double>;

namespace {

struct Case {
    int rows, c;
};
const Case kCases[] = {{1, 1}, {1, 512}, {7, 7}, {93, 64}, {513, 33}, {5000, 17}};

}  // namespace

TEST_CASE("softmax forward and backward match the reference; -inf rows give zeros") {
    Device& dev = test::device();
    const float inf = std::numeric_limits<float>::infinity();
    for (auto [rows, c] : kCases) {
        CAPTURE(rows);
        CAPTURE(c);
        auto x = test::randn(size_t(rows) * c, 100 + rows, 3.0f);
        for (int j = 0; j < c; ++j) x[j] += 1000.0f;  // large logits: needs the max shift
        if (rows > 2) {
            for (int j = 0; j < c; ++j) x[size_t(1) * c + j] = -inf;  // fully masked row
            for (int j = 0; j < c; j += 2) x[size_t(2) * c + j] = -inf;  // partly masked
        }
        Tensor xt = at_offset(dev, {rows, c}, x);
        test::Guarded y(dev, {rows, c});
        ops::softmax_fwd_into(xt, y.tensor());
        Vec xd = test::to_double(x);
        Vec ry = ref::softmax_fwd(xd, rows, c);
        auto got = y.tensor().to_host();
        RPF_CHECK_CLOSE(got, ry, (Tol{1e-6, 1e-5}), "y");
        CHECK(y.guards_intact());

        auto dy = test::randn(size_t(rows) * c, 200 + rows);
        test::Guarded dx(dev, {rows, c});
        ops::softmax_bwd_into(y.tensor(), at_offset(dev, {rows, c}, dy), dx.tensor());
        RPF_CHECK_CLOSE(dx.tensor().to_host(), ref::softmax_bwd(xd, test::to_double(dy), rows, c),
                        (Tol{1e-5, 1e-4}), "dx");
        CHECK(dx.guards_intact());
    }
    {  // reference backward by finite differences
        int rows = 4, c = 6;
        Vec x = test::to_double(test::randn(rows * c, 7, 2.0f));
        Vec w = test::to_double(test::randn(rows * c, 8));
        Vec dx = ref::softmax_bwd(x, w, rows, c);
        auto fd = test::finite_diff(
            [&](const Vec& v) {
                Vec y = ref::softmax_fwd(v, rows, c);
                double s = 0;
                for (size_t i = 0; i < y.size(); ++i) s += w[i] * y[i];
                return s;
            },
            x);
        RPF_CHECK_CLOSE(test::to_float(dx), fd, (Tol{1e-6, 1e-5}), "ref dx vs finite differences");
    }
    CHECK_THROWS_WITH_AS(ops::softmax_bwd(Tensor::zeros(dev, {2, 3}), Tensor::zeros(dev, {3, 2})),
                         doctest::Contains("softmax_bwd"), Error);
    CHECK_THROWS_WITH_AS(ops::softmax_fwd(Tensor::zeros(dev, {0, 3})),
                         doctest::Contains("softmax_fwd"), Error);
}
