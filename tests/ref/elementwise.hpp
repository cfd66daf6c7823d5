// Double-precision references of the element-wise ops (forward and backward).
#pragma once
#include <vector>

namespace rpf::ref {
double gelu_erf(double x);
double gelu_erf_grad(double x);
double silu(double x);
double silu_grad(double x);
// x (rows, 2h) -> (rows, h)
std::vector<double> geglu_fwd(const std::vector<double>& x, int rows, int h);
std::vector<double> geglu_bwd(const std::vector<double>& x, const std::vector<double>& dy, int rows,
                              int h);
}  // namespace rpf::ref
