// What the training loops of `rpf train` and `rpf pretrain` share: stopping cleanly on
// SIGINT/SIGTERM (the loop finishes its step, writes its checkpoint and reports), the resumable
// stream of training batches.
#pragma once
#include <csignal>
#include <cstdint>
#include <string>

#include "datasets/loader.hpp"

namespace rpf {

// Installs SIGINT and SIGTERM handlers that set a flag, and restores the previous handlers when
// it goes out of scope (exceptions included). One at a time per process.
class StopOnSignal {
public:
    StopOnSignal();
    ~StopOnSignal();
    StopOnSignal(const StopOnSignal&) = delete;
    StopOnSignal& operator=(const StopOnSignal&) = delete;
    bool requested() const;  // a signal arrived since construction

private:
    void (*old_int_)(int);
    void (*old_term_)(int);
};

// The training batches of a resumable loop: step s uses batch s mod B of epoch s / B (B batches
// per epoch), so a run resumed at `step` continues with the batch an uninterrupted run would
// take. The loader must give at least one batch per epoch.
class TrainingStream {
public:
    TrainingStream(data::DataLoader& loader, int64_t step);
    void next(data::Batch& b);  // the next batch, rolling over into the next epoch
    uint64_t epoch() const { return epoch_; }

private:
    data::DataLoader& loader_;
    uint64_t epoch_ = 0;
};

}  // namespace rpf
