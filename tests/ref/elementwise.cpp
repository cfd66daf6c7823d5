// Double-precision element-wise references.
#include "tests/ref/elementwise.hpp"

#include <cmath>

namespace rpf::ref {
double gelu_erf(double x) { return 0.5 * x * (1.0 + std::erf(x / std::sqrt(2.0))); }
double gelu_erf_grad(double x) {
    return 0.5 * (1.0 + std::erf(x / std::sqrt(2.0))) +
           x * std::exp(-0.5 * x * x) / std::sqrt(2.0 * M_PI);
}
double silu(double x) { return x / (1.0 + std::exp(-x)); }
double silu_grad(double x) {
    double s = 1.0 / (1.0 + std::exp(-x));
    return s * (1.0 + x * (1.0 - s));
}
std::vector<double> geglu_fwd(const std::vector<double>& x, int rows, int h) {
    std::vector<double> y(static_cast<size_t>(rows) * h);
    for (int r = 0; r < rows; ++r)
        for (int c = 0; c < h; ++c)
            y[r * h + c] = x[r * 2 * h + c] * gelu_erf(x[r * 2 * h + h + c]);
    return y;
}
std::vector<double> geglu_bwd(const std::vector<double>& x, const std::vector<double>& dy, int rows,
                              int h) {
    std::vector<double> dx(x.size());
    for (int r = 0; r < rows; ++r)
        for (int c = 0; c < h; ++c) {
            double a = x[r * 2 * h + c], g = x[r * 2 * h + h + c], d = dy[r * h + c];
            dx[r * 2 * h + c] = d * gelu_erf(g);
            dx[r * 2 * h + h + c] = d * a * gelu_erf_grad(g);
        }
    return dx;
}
}  // namespace rpf::ref
