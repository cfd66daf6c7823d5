// Training-loop support (see run_support.hpp).
#include "model/train/run_support.hpp"

#include <atomic>

#include "host/error.hpp"

namespace rpf {
namespace {
std::atomic<bool> g_stop{false};
void on_signal(int) { g_stop = true; }
}  // namespace

StopOnSignal::StopOnSignal() {
    g_stop = false;
    old_int_ = std::signal(SIGINT, on_signal);
    old_term_ = std::signal(SIGTERM, on_signal);
}

StopOnSignal::~StopOnSignal() {
    std::signal(SIGINT, old_int_);
    std::signal(SIGTERM, old_term_);
}

bool StopOnSignal::requested() const { return g_stop; }

TrainingStream::TrainingStream(data::DataLoader& loader, int64_t step) : loader_(loader) {
    const int64_t per_epoch = static_cast<int64_t>(loader.num_batches());
    RPF_CHECK(per_epoch > 0, "training: the split holds fewer objects than one batch");
    epoch_ = static_cast<uint64_t>(step / per_epoch);
    loader_.start_epoch(epoch_);
    for (int64_t skip = step % per_epoch; skip > 0; --skip) {
        data::Batch tmp;
        loader_.next(tmp);
    }
}

void TrainingStream::next(data::Batch& b) {
    if (loader_.next(b)) return;
    loader_.start_epoch(++epoch_);
    RPF_CHECK(loader_.next(b), "training: epoch ", epoch_, " gave no batch");
}

}  // namespace rpf
