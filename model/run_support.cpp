// Training-loop support (see run_support.hpp).
#include "model/run_support.hpp"

#include <sys/stat.h>

#include <atomic>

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

bool file_exists(const std::string& path) {
    struct stat s;
    return stat(path.c_str(), &s) == 0;
}

}  // namespace rpf
