// `rpf train`: rectified-flow training with AdamW (official betas 0.95/0.999, weight decay
// 1e-6), a multi-step LR schedule (gamma 0.5; or warm-up and cosine decay), gradient-norm
// clipping 0.5, U-shaped timesteps (or logit-normal, uniform), an optional EMA of the weights,
// periodic validation (part accuracy, object Chamfer; from the EMA weights when averaging),
// JSON-lines logs, atomic resumable checkpoints (DIR/last.safetensors: weights, EMA, optimizer
// moments, train state) and DIR/best.safetensors (lowest validation object Chamfer, the
// official selection rule). The loop itself is model/train/loop.hpp, shared with rpf pretrain.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "datasets/dataset.hpp"
#include "datasets/loader.hpp"
#include "model/eval/metrics.hpp"
#include "model/flow/config.hpp"
#include "model/flow/rectified_flow.hpp"
#include "model/train/loop.hpp"
#include "model/train/schedule.hpp"

namespace rpf {

struct TrainOptions {
    std::string data_root;
    std::vector<std::string> datasets;  // empty: all under data_root
    std::string out_dir;
    std::string preset = "small";
    // mlp | ptv3 (the preset's PTv3, randomly initialised and trained jointly); empty: mlp, or
    // the kind of --encoder-ckpt when one is given
    std::string encoder;
    std::string ptv3_config_json;  // with encoder ptv3: this PTv3 config instead of the preset's
    int encoder_hidden = 64;
    bool anchor_free = true;
    int64_t steps = 1000;
    int batch_size = 8;
    int num_points = 0;  // 0: the preset's num_points
    float lr = 1e-4f;
    std::string lr_schedule = "multistep";  // official; or "cosine"
    int64_t warmup_steps = 0;               // linear warm-up before either schedule
    std::vector<int64_t> milestones;  // steps; empty: 50/60/70/80/90 % of `steps` (the official
                                      // [1000,1200,1400,1600,1800] of 2000 epochs, scaled)
    float lr_gamma = 0.5f;
    float min_lr = 0.0f;  // cosine: the floor
    double clip = 0.5;
    double ema_decay = 0;  // EMA of the weights (model/train/ema.hpp); 0: off (official)
    // Timestep sampling (official: u_shaped, a 4, clamp 0.01); anchor_free is taken from above.
    FlowObjective objective;
    uint64_t seed = 0;
    int workers = 1;
    int64_t val_every = 0;  // 0: only at the end
    int val_limit = 32;     // validation objects
    int val_steps = 20;     // Euler steps for validation sampling
    int64_t ckpt_every = 100;
    int64_t log_every = 10;
    int64_t save_every = 0;  // also keep DIR/step-<S>.safetensors every N steps (0: never)
    bool resume = true;      // continue from DIR/last.safetensors when it exists
    std::string init_ckpt;   // start from these weights (fine-tuning)
    std::string
        encoder_ckpt;  // pretrained encoder weights (`rpf pretrain` DIR/encoder.safetensors)
    // Keep the (pretrained) encoder fixed: its parameters take no gradient and no AdamW update,
    // and it runs in eval mode (v1.0's frozen encoder; v1.1, the default here, fine-tunes it).
    bool freeze_encoder = false;
    std::string on_bad = "fail";
    // What the model is for, written as __metadata__ "task" in every checkpoint ("assembly":
    // multi-part shape assembly, "registration": pairwise registration, the target as part 0).
    std::string task = "assembly";
    // PTv3 encoder: training batches over which its BatchNorm running statistics are recomputed
    // before each validation and at the end (model/train/bn_recalibration.hpp); 0: off (official).
    int bn_recalibrate = 32;
};

struct TrainSummary {
    int64_t steps_done = 0;
    double final_loss = 0, best_val_chamfer = 0, last_val_part_accuracy = 0;
    double last_val_chamfer = 0;
    int validations = 0;  // run by this call
    double seconds = 0;
    double cpu_seconds = 0;  // over the whole run, resumed parts included
    int64_t steps_this_call = 0;  // steps run by this call (seconds is this call's wall time)
    int samples_per_step = 0;     // objects per step (the batch size)
};

// Checks every option's range (a clear message naming the option), then trains.
TrainSummary train_flow(Device& dev, const TrainOptions& opt);
void check_train_options(const TrainOptions& opt);

// Validation/evaluation over a loader: K generations per object, metrics averaged (and
// best-of-K when K > 1). Returns per-object metrics (avg over generations) and fills best.
struct EvalResult {
    ObjectMetrics mean, best_of_n;
    int objects = 0, generations = 1;
    double seconds = 0;
};
EvalResult evaluate_flow(RectifiedFlow& rf, const FlowObjective& obj, data::DataLoader& loader,
                         const SamplerConfig& sc, const MetricsConfig& mc, size_t limit,
                         bool progress);

}  // namespace rpf
