// Double-precision row softmax and its Jacobian-vector product.
// The max shift keeps exp() finite; tests only.
#include "tests/ref/softmax.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace rpf::ref {

std::vector<double> softmax_fwd(const std::vector<double>& x, int rows, int c) {
    std::vector<double> y(x.size(), 0.0);
    for (int r = 0; r < rows; ++r) {
        const double* xr = &x[size_t(r) * c];
        double m = -std::numeric_limits<double>::infinity();
        for (int j = 0; j < c; ++j) m = std::max(m, xr[j]);
        if (std::isinf(m) && m < 0) continue;
        double s = 0;
        for (int j = 0; j < c; ++j) s += std::exp(xr[j] - m);
        for (int j = 0; j < c; ++j) y[size_t(r) * c + j] = std::exp(xr[j] - m) / s;
    }
    return y;
}

std::vector<double> softmax_bwd(const std::vector<double>& x, const std::vector<double>& dy,
                                int rows, int c) {
    std::vector<double> y = softmax_fwd(x, rows, c), dx(x.size());
    for (int r = 0; r < rows; ++r) {
        double s = 0;
        for (int j = 0; j < c; ++j) s += y[size_t(r) * c + j] * dy[size_t(r) * c + j];
        for (int j = 0; j < c; ++j) {
            size_t i = size_t(r) * c + j;
            dx[i] = y[i] * (dy[i] - s);
        }
    }
    return dx;
}

}  // namespace rpf::ref
