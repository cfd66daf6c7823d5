// Double-precision reference of the row softmax (host/ops/softmax.hpp); tests only.
// Rows of all -inf give zeros, as the device op does.
#pragma once
#include <vector>

namespace rpf::ref {

// x (rows, c). All -inf rows give zeros.
std::vector<double> softmax_fwd(const std::vector<double>& x, int rows, int c);
// dx from the input x (recomputes y).
std::vector<double> softmax_bwd(const std::vector<double>& x, const std::vector<double>& dy,
                                int rows, int c);

}  // namespace rpf::ref
