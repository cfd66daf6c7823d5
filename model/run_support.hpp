// What the training loops of `rpf train` and `rpf pretrain` share: stopping cleanly on
// SIGINT/SIGTERM (the loop finishes its step, writes its checkpoint and reports), and a file test.
#pragma once
#include <csignal>
#include <string>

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

bool file_exists(const std::string& path);

}  // namespace rpf
