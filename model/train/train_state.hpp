// What a resumable run keeps in __metadata__["train_state"] of its checkpoints, as a struct
// with one JSON form (to_json / train_state_from_json), shared by `rpf train` and `rpf pretrain`.
// A run needs no generator state: the draws of step s come from (seed, s) (model/train/loop.hpp).
#pragma once
#include <cstdint>
#include <limits>
#include <string>

#include <nlohmann/json.hpp>

namespace rpf {

struct TrainState {
    int64_t step = 0;    // optimizer steps done
    uint64_t seed = 0;   // --seed of the run
    int num_points = 0;  // points per object in training (inference reads it)
    std::string preset;  // the preset the run was created with
    // Best validation score so far and its name ("object_chamfer": lower is better; "f1":
    // higher is better); NaN before the first validation.
    std::string best_metric;
    double best_val = std::numeric_limits<double>::quiet_NaN();
    double wall_seconds = 0, cpu_seconds = 0;  // spent in the loop, summed over resumed runs
    int64_t ema_updates = 0;                   // EMA of the weights: averaged steps (0: none)
    double ema_decay = 0;
    nlohmann::json recipe = nlohmann::json::object();  // the run's settings (informational)

    bool lower_is_better() const { return best_metric == "object_chamfer"; }
    // True (and best_val updated) when `value` beats the best so far.
    bool improve(double value);
};

std::string to_json(const TrainState& s);
// Throws naming `source` when the text is not a train state; reads the keys of older files
// (best_val_chamfer / best_val_f1).
TrainState train_state_from_json(const std::string& json, const std::string& source);

}  // namespace rpf
