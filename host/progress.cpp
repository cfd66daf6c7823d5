// Progress bar implementation.
#include "host/progress.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdio>

namespace rpf {

std::string format_duration(double s) {
    if (!std::isfinite(s) || s < 0) return "?";
    int64_t t = static_cast<int64_t>(s + 0.5);
    char buf[32];
    if (t >= 3600)
        std::snprintf(buf, sizeof(buf), "%lld:%02lld:%02lld", (long long)(t / 3600),
                      (long long)(t / 60 % 60), (long long)(t % 60));
    else std::snprintf(buf, sizeof(buf), "%lld:%02lld", (long long)(t / 60), (long long)(t % 60));
    return buf;
}

ProgressBar::ProgressBar(std::string label, int64_t total, std::string unit)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_),
      tty_(isatty(2)) {}

double ProgressBar::elapsed_s() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

double ProgressBar::rate() const {
    double e = elapsed_s();
    return e > 0 ? static_cast<double>(done_ - start_done_) / e : 0.0;
}

void ProgressBar::update(int64_t done, const std::string& extra) {
    if (!drawn_ && done_ == 0) start_done_ = done > 0 ? done - 1 : 0;
    done_ = done;
    extra_ = extra;
    draw(done >= total_);
}

void ProgressBar::draw(bool force) {
    auto now = std::chrono::steady_clock::now();
    double since = std::chrono::duration<double>(now - last_draw_).count();
    if (!force && drawn_ && since < (tty_ ? 0.2 : 10.0)) return;
    last_draw_ = now;
    drawn_ = true;
    double r = rate();
    double eta = r > 0 ? static_cast<double>(total_ - done_) / r : NAN;
    const int width = 24;
    int fill =
        total_ > 0 ? static_cast<int>(width * std::min<double>(1.0, double(done_) / total_)) : 0;
    std::string bar(fill, '#');
    bar += std::string(width - fill, '.');
    std::fprintf(stderr, "%s%s [%s] %lld/%lld %.2f %s/s ETA %s%s%s%s", tty_ ? "\r" : "",
                 label_.c_str(), bar.c_str(), (long long)done_, (long long)total_, r, unit_.c_str(),
                 format_duration(eta).c_str(), extra_.empty() ? "" : " | ", extra_.c_str(),
                 tty_ ? "\033[K" : "\n");
    std::fflush(stderr);
}

void ProgressBar::finish(const std::string& summary) {
    draw(true);
    std::fprintf(stderr, "%s%s: %lld %s in %s (%.2f %s/s)%s%s\n", tty_ ? "\n" : "", label_.c_str(),
                 (long long)done_, unit_.c_str(), format_duration(elapsed_s()).c_str(), rate(),
                 unit_.c_str(), summary.empty() ? "" : "; ", summary.c_str());
}

}  // namespace rpf
