// BatchNorm recalibration for short training runs. The running statistics of a BatchNorm with
// the official momentum 0.01 still hold 0.99^steps of their initial values (mean 0, var 1)
// after `steps` updates: 1.8% after 400 steps, which dominates channels whose true variance is
// ~1e-3 (the PTv3 stem's, for instance), so eval mode sees badly scaled activations. The
// official runs (10^5 steps) never notice; CPU runs of a few hundred steps do. This recomputes
// every running mean and variance as the plain average of the batch statistics over K training
// batches, as torch.optim.swa_utils.update_bn does (a cumulative average, momentum None).
#pragma once
#include <functional>
#include <memory>
#include <vector>

#include "datasets/loader.hpp"
#include "model/encoder/encoder.hpp"

namespace rpf {

struct BnRecalibration {
    int batches = 0;     // batches averaged (0: the encoder has no BatchNorm, nothing done)
    int64_t points = 0;  // points seen
    double seconds = 0;
};

// `next` fills the next training batch (augmented as in training) and returns false when none
// is left. Each batch runs one train-mode forward without gradients, order shuffle or DropPath;
// the unbiased batch variances are averaged, as PyTorch's running_var update uses. The
// encoder's training/deterministic flags and num_batches_tracked are restored.
BnRecalibration recalibrate_batch_norm(Device& dev, PointEncoder& enc,
                                       const std::function<bool(data::Batch&)>& next, int batches);

// What the training loops use: `batches` batches of the training split, augmented as in
// training, from a stream of their own (seeded from `lo.seed`, epoch = the step), so the
// training order is untouched and a resumed run recalibrates as an uninterrupted one. Inactive
// (nothing opened, run() a no-op) when batches <= 0 or the encoder has no BatchNorm.
class BnRecalibrator {
public:
    BnRecalibrator(const PointEncoder& enc,
                   const std::function<std::vector<std::shared_ptr<data::Dataset>>()>& train_split,
                   const data::LoaderOptions& lo, int batches);
    bool active() const { return loader_ != nullptr; }
    // Recalibrates `enc` and prints one line to stderr naming `who` (e.g. "rpf train").
    void run(Device& dev, PointEncoder& enc, int64_t step, const char* who);

private:
    std::unique_ptr<data::DataLoader> loader_;
    int batches_ = 0;
};

}  // namespace rpf
