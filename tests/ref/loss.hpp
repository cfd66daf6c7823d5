// Double-precision references of the losses and reductions in host/ops/loss.hpp, plus a float
// emulation of the device's fixed reduction order (for a bitwise determinism check). Tests only.
#pragma once
#include <vector>

namespace rpf::ref {

double mse_loss(const std::vector<double>& p, const std::vector<double>& t);
std::vector<double> mse_loss_grad(const std::vector<double>& p, const std::vector<double>& t,
                                  double dloss);
double bce_with_logits(const std::vector<double>& x, const std::vector<double>& y);
std::vector<double> bce_with_logits_grad(const std::vector<double>& x, const std::vector<double>& y,
                                         double dloss);
// The device's sum order in float: `partials` interleaved Kahan slices, then a pairwise tree.
float emulate_device_sum(const std::vector<float>& x, int partials);

}  // namespace rpf::ref
