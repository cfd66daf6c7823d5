// Learning-rate schedules of the training loops, stepped per optimizer step:
//   multistep (official for flow training): base * gamma^(milestones passed);
//   cosine: base * (floor + (1 - floor) (1 + cos(pi p)) / 2), p the share of the post-warm-up
//           steps done (floor = min_lr / base);
//   both after an optional linear warm-up: base * (step + 1) / warmup for step < warmup;
//   cosine warm restarts (official for pretraining): see cosine_restart_lr.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace rpf {

enum class LrSchedule { kMultiStep, kCosine };
LrSchedule parse_lr_schedule(const std::string& s);  // "multistep", "cosine"
std::string lr_schedule_name(LrSchedule s);

struct LrScheduleConfig {
    LrSchedule kind = LrSchedule::kMultiStep;
    float base = 1e-4f;
    int64_t total_steps = 1;
    int64_t warmup_steps = 0;
    std::vector<int64_t> milestones;  // multistep; empty: 50/60/70/80/90 % of total_steps
    float gamma = 0.5f;               // multistep
    float min_lr = 0.0f;              // cosine: the floor
};
// Refuses values out of range, naming the option (0 <= --lr <= 1, 0 <= --warmup-steps < --steps,
// --lr-gamma in (0, 1], milestones > 0, 0 <= --min-lr <= --lr).
void check_lr_schedule(const LrScheduleConfig& c);
// The learning rate of optimizer step `step` (0-based).
float lr_at(const LrScheduleConfig& c, int64_t step);

// CosineAnnealingWarmRestarts(T_0 = period, T_mult = 1, eta_min = 0) at step `step`:
// base * (1 + cos(pi * (step mod period) / period)) / 2.
float cosine_restart_lr(float base, int64_t step, int64_t period);

}  // namespace rpf
