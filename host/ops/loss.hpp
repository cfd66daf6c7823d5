// Full reductions and scalar losses (cl_kernels/loss.cl): sum/mean of a tensor, MSE (mean over
// all elements) and BCE-with-logits (mean, numerically stable), with backward passes. The
// reductions are deterministic: a fixed two-pass tree, independent of device and work-group
// size. Scalars are (1,) device tensors, so no host round trip is needed.
#pragma once
#include "host/tensor.hpp"

namespace rpf::ops {

constexpr int kReducePartials = 4096;  // RPF_RED_PARTIALS in loss.cl

Tensor sum_all(const Tensor& x);   // (1,)
Tensor mean_all(const Tensor& x);  // (1,)
// out (1,) any view: out = alpha * sum(x).
void sum_all_into(const Tensor& x, float alpha, Tensor& out);

// mean((pred - target)^2); pred and target have the same shape.
Tensor mse_loss_fwd(const Tensor& pred, const Tensor& target);
void mse_loss_fwd_into(const Tensor& pred, const Tensor& target, Tensor& out);  // out (1,)
// dpred = 2 (pred - target) / n * dloss; dloss a (1,) tensor.
Tensor mse_loss_bwd(const Tensor& pred, const Tensor& target, const Tensor& dloss);
void mse_loss_bwd_into(const Tensor& pred, const Tensor& target, const Tensor& dloss,
                       Tensor& dpred);

// mean(max(x, 0) - x y + log(1 + exp(-|x|))), x logits, y targets in [0, 1].
Tensor bce_with_logits_fwd(const Tensor& logits, const Tensor& targets);
void bce_with_logits_fwd_into(const Tensor& logits, const Tensor& targets, Tensor& out);
// dlogits = (sigmoid(x) - y) / n * dloss.
Tensor bce_with_logits_bwd(const Tensor& logits, const Tensor& targets, const Tensor& dloss);
void bce_with_logits_bwd_into(const Tensor& logits, const Tensor& targets, const Tensor& dloss,
                              Tensor& dlogits);

}  // namespace rpf::ops
