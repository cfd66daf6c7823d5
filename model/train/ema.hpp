// Exponential moving average of the weights (`rpf train --ema DECAY`). After optimizer step s
// (1-based) every trainable parameter's average moves towards it:
//   avg <- avg + c_s (p - avg),   c_s = (1 - d) / (1 - d^s),
// which is the bias-corrected EMA (avg = sum_k d^(s-k) p_k / sum_k d^(s-k), the first step
// gives avg = p_1), so early averages carry no trace of the initial weights and no warm-up
// rule is needed. The averages live in checkpoints as "ema.<parameter name>"; validation and
// `rpf sample` / `rpf assemble` use them (model/io/bundle.hpp load_model); resuming continues
// both the weights and the averages. Frozen parameters (requires_grad false) are not averaged.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "host/autograd.hpp"
#include "host/safetensors.hpp"

namespace rpf {

inline const char* const kEmaPrefix = "ema.";

class ParamEma {
public:
    // decay in (0, 1) (refused otherwise, naming --ema). The averages start as the current
    // weights (update count 0).
    ParamEma(ag::ParamStore& params, double decay);
    double decay() const { return decay_; }
    int64_t updates() const { return updates_; }
    // One update after an optimizer step.
    void update();
    // Exchanges the live weights and the averages (twice restores them). Validation runs
    // between two swaps.
    void swap();
    // "ema.<name>" -> average, for checkpoints.
    std::map<std::string, StTensor> tensors() const;
    // Restores the averages from a checkpoint written with tensors() (every averaged parameter
    // must be present with its shape) and the update count.
    void load(const SafeTensors& st, int64_t updates);

private:
    ag::ParamStore& params_;
    double decay_;
    int64_t updates_ = 0;
    std::vector<size_t> index_;  // averaged parameters (positions in params.all())
    std::vector<Tensor> avg_;
};

// The names of the "ema.*" tensors of a file (empty when it has none).
std::vector<std::string> ema_tensor_names(const SafeTensors& st);

}  // namespace rpf
