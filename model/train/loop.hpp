// The one resumable training loop of `rpf train` and `rpf pretrain`. Each command supplies what
// differs as hooks (the step's forward and backward, the learning rate, validation, the
// checkpoint); the loop owns what they share: the batch stream positioned at the resumed step,
// zeroing gradients, the finite-loss check, the AdamW step with clipping, the EMA of the loss,
// the JSON-lines log, the progress bar, the checkpoint and validation cadence, the final
// validation, SIGINT/SIGTERM (finish the step, write the checkpoint, report) and the time
// accounting (wall and CPU seconds, summed over resumed runs).
//
// Order at a validation step s (s % val_every == 0, s < steps): before_validation (BatchNorm
// recalibration), validate, then the checkpoint if s % ckpt_every == 0, so a resumed run sees
// the recalibrated statistics and the best score of that validation. At the end: before_
// validation, checkpoint, validate, checkpoint again (the best score), finish.
//
// Randomness: step s draws from step_stream(seed, s) (Philox, host/ops/random.hpp) and
// step_seed(seed, s); the data loader is seeded by (seed, epoch). So nothing but the step needs
// saving for an exact resume.
#pragma once
#include <cstdint>
#include <fstream>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/loader.hpp"
#include "host/autograd.hpp"
#include "host/ops/random.hpp"
#include "model/train/train_state.hpp"

namespace rpf {

// The Philox stream of training step `step`: key `seed`, counters from step * 2^32 (room for
// 2^34 values per step).
ops::RngStream step_stream(uint64_t seed, int64_t step);
// A 64-bit seed for the other draws of step `step` (the PTv3 order shuffles and DropPath).
uint64_t step_seed(uint64_t seed, int64_t step);

struct LoopOptions {
    std::string name;  // "rpf train" | "rpf pretrain": prefixes messages, labels the bar
    int64_t steps = 1;
    int64_t ckpt_every = 100;  // 0: only at the end
    int64_t val_every = 0;     // 0: only at the end
    int64_t log_every = 10;
    double clip = 0;  // gradient-norm clipping (0: off)
    bool progress = true;
};

struct StepResult {
    double loss = 0;
    nlohmann::json log = nlohmann::json::object();  // extra fields of this step's log line
};

struct LoopHooks {
    // Forward and backward of one batch (gradients already zeroed).
    std::function<StepResult(const data::Batch& b, int64_t step)> step;
    std::function<float(int64_t step)> lr;
    std::function<void()> after_update;       // after each optimizer step (EMA); may be empty
    std::function<void()> before_validation;  // may be empty
    std::function<void()> validate;           // may be empty (no validation split)
    std::function<void()> save_checkpoint;    // writes DIR/last.safetensors with `state`
    std::function<void()> finish;             // after the final validation; may be empty
    // After each step's validation and checkpoint, with the steps done (snapshots); may be empty.
    std::function<void(int64_t steps_done)> step_end;
};

struct LoopResult {
    int64_t steps_done = 0;
    double loss_ema = 0;  // EMA (0.95) of the training loss over this run's steps
    double seconds = 0;   // wall seconds of this run
    bool interrupted = false;
};

// Runs steps state.step .. opt.steps - 1 (state.step is advanced; state.wall/cpu seconds are
// accumulated). Throws on a non-finite loss (the last checkpoint stays intact) and, after
// writing the checkpoint, when a signal stopped the run.
LoopResult run_training_loop(const LoopOptions& opt, data::DataLoader& train,
                             ag::ParamStore& params, ag::AdamW& adamw, TrainState& state,
                             std::ostream& log, const LoopHooks& hooks);

// DIR/log.jsonl, appended to when resuming and started afresh otherwise; throws when it cannot
// be written.
std::unique_ptr<std::ofstream> open_training_log(const std::string& out_dir, bool resumed,
                                                 const std::string& who);

// The validation loader of a data root, or null with a message on stderr ("<who>: no
// validation split ...; validation skipped") when the root holds no objects in its val split.
std::unique_ptr<data::DataLoader> open_validation(const std::string& root,
                                                  const std::vector<std::string>& names,
                                                  const std::string& on_bad,
                                                  const data::LoaderOptions& lo,
                                                  const std::string& who);

// The datasets of one split under `root` (names empty: all), with the --on-bad-object policy
// ("skip" | "fail"); refuses a root that holds none.
std::vector<std::shared_ptr<data::Dataset>> open_training_split(
    const std::string& root, const std::vector<std::string>& names, const std::string& on_bad,
    const std::string& split);

// The training stream's loader: shuffled by (seed, epoch), whole batches only, the training
// pipeline (random scale, global and per-part rotations, as the official runs).
data::LoaderOptions training_loader_options(int batch_size, uint64_t seed, int workers,
                                            int num_points);

// Seconds of CPU time used by this process (user + system).
double process_cpu_seconds();

}  // namespace rpf
