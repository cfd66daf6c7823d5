// Learning-rate schedules (see schedule.hpp).
#include "model/train/schedule.hpp"

#include <cmath>

#include "host/error.hpp"

namespace rpf {

LrSchedule parse_lr_schedule(const std::string& s) {
    if (s == "multistep") return LrSchedule::kMultiStep;
    if (s == "cosine") return LrSchedule::kCosine;
    throw Error("--lr-schedule must be multistep or cosine, got '" + s + "'");
}

std::string lr_schedule_name(LrSchedule s) {
    return s == LrSchedule::kCosine ? "cosine" : "multistep";
}

void check_lr_schedule(const LrScheduleConfig& c) {
    RPF_CHECK(std::isfinite(c.base) && c.base >= 0 && c.base <= 1, "--lr must be in [0, 1], got ",
              c.base);
    RPF_CHECK(c.total_steps >= 1, "--steps must be >= 1, got ", c.total_steps);
    RPF_CHECK(c.warmup_steps >= 0 && c.warmup_steps < c.total_steps,
              "--warmup-steps must be in [0, --steps), got ", c.warmup_steps, " with --steps ",
              c.total_steps);
    RPF_CHECK(std::isfinite(c.gamma) && c.gamma > 0 && c.gamma <= 1,
              "--lr-gamma must be in (0, 1], got ", c.gamma);
    for (int64_t m : c.milestones) RPF_CHECK(m > 0, "--milestones must be positive steps, got ", m);
    RPF_CHECK(std::isfinite(c.min_lr) && c.min_lr >= 0 && c.min_lr <= c.base,
              "--min-lr must be in [0, --lr], got ", c.min_lr);
}

float lr_at(const LrScheduleConfig& c, int64_t step) {
    if (step < c.warmup_steps) return c.base * float(step + 1) / float(c.warmup_steps);
    if (c.kind == LrSchedule::kCosine) {
        const double span = double(c.total_steps - c.warmup_steps);
        const double p = std::min(1.0, double(step - c.warmup_steps) / span);
        const double floor = c.base > 0 ? c.min_lr / c.base : 0.0;
        return static_cast<float>(c.base * (floor + (1 - floor) * 0.5 * (1 + std::cos(M_PI * p))));
    }
    std::vector<int64_t> ms = c.milestones;
    if (ms.empty())
        for (double f : {0.5, 0.6, 0.7, 0.8, 0.9})
            ms.push_back(static_cast<int64_t>(f * c.total_steps));
    float lr = c.base;
    for (int64_t m : ms)
        if (step >= m) lr *= c.gamma;
    return lr;
}

float cosine_restart_lr(float base, int64_t step, int64_t period) {
    RPF_CHECK(period >= 1, "lr schedule: the restart period must be >= 1, got ", period);
    const double tc = double(step % period);
    return static_cast<float>(base * 0.5 * (1.0 + std::cos(M_PI * tc / double(period))));
}

}  // namespace rpf
