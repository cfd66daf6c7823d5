// AdamW (PyTorch torch.optim.AdamW semantics) over a list of parameters, the global gradient
// norm (deterministic), and clip_grad_norm_ (PyTorch: coef = max_norm / (norm + 1e-6), applied
// only when below 1).
#pragma once
#include <string>
#include <vector>

#include "host/tensor.hpp"

namespace rpf::ops {

struct AdamWConfig {
    float lr = 1e-4f;
    float beta1 = 0.95f, beta2 = 0.999f;  // official RPF flow training betas
    float eps = 1e-8f;
    float weight_decay = 1e-6f;
};

// One AdamW step on p with gradient g and moments m, v (all contiguous, same numel); `step` is
// the 1-based step count used for bias correction.
void adamw_step(Tensor& p, const Tensor& g, Tensor& m, Tensor& v, const AdamWConfig& cfg, float lr,
                int64_t step);

double sum_of_squares(const Tensor& x);  // deterministic for a given device and size
// Returns the total norm before clipping; scales every grad by max_norm/(norm+1e-6) if < 1.
double clip_grad_norm(std::vector<Tensor*>& grads, double max_norm);

}  // namespace rpf::ops
