// A terminal progress bar for long work: "label [#####.....] 42/100 3.1 it/s ETA 0:18 | extra".
// Redraws at most 5 times a second on stderr (a plain line per update when stderr is not a
// terminal, at most every 10 s); finish() prints the summary line with the total time.
#pragma once
#include <chrono>
#include <cstdint>
#include <string>

namespace rpf {

class ProgressBar {
public:
    ProgressBar(std::string label, int64_t total, std::string unit = "it");
    void update(int64_t done, const std::string& extra = "");
    void finish(const std::string& summary = "");
    double elapsed_s() const;
    double rate() const;  // units per second so far

private:
    void draw(bool force);
    std::string label_, unit_, extra_;
    int64_t total_, done_ = 0, start_done_ = 0;
    std::chrono::steady_clock::time_point start_, last_draw_;
    bool tty_;
    bool drawn_ = false;
};

std::string format_duration(double seconds);  // "1:02:03" or "2:03"

}  // namespace rpf
