// BatchNorm recalibration for short training runs. The running statistics of a BatchNorm with
// the official momentum 0.01 still hold 0.99^steps of their initial values (mean 0, var 1)
// after `steps` updates: 1.8% after 400 steps, which dominates channels whose true variance is
// ~1e-3 (the PTv3 stem's, for instance), so eval mode sees badly scaled activations. The
// official runs (10^5 steps) never notice; CPU runs of a few hundred steps do. This recomputes
// every running mean and variance as the plain average of the batch statistics over K training
// batches, as torch.optim.swa_utils.update_bn does (a cumulative average, momentum None).
#pragma once
#include <functional>

#include "datasets/loader.hpp"
#include "model/encoder.hpp"

namespace rpf {

struct BnRecalibration {
    int batches = 0;        // batches averaged (0: the encoder has no BatchNorm, nothing done)
    int64_t points = 0;     // points seen
    double seconds = 0;
};

// `next` fills the next training batch (augmented as in training) and returns false when none
// is left. Each batch runs one train-mode forward without gradients, order shuffle or DropPath;
// the unbiased batch variances are averaged, as PyTorch's running_var update uses. The
// encoder's training/deterministic flags and num_batches_tracked are restored.
BnRecalibration recalibrate_batch_norm(Device& dev, PointEncoder& enc,
                                       const std::function<bool(data::Batch&)>& next,
                                       int batches);

}  // namespace rpf
