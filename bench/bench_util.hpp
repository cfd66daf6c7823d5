// Timing helpers shared by the rpf-bench suites.
#pragma once
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "host/env.hpp"
#include "host/strings.hpp"  // split_list: the benches' comma-separated options

namespace rpf::bench {

inline double now_s() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
}
inline double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
// True in the process rpf-bench re-executed without OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE
// (main.cpp).
inline bool openblas_env_unset() {
    return env::integer_or(env::Knob::kBenchUnsetOpenblasEnv, 0) > 0;
}
// 1-minute load average (/proc/loadavg), -1 where unknown: printed with every figure, since
// the machines are shared.
inline double load_average() {
    std::ifstream f("/proc/loadavg");
    double l = -1;
    f >> l;
    return f ? l : -1;
}

inline void pause_ms(int ms) { std::this_thread::sleep_for(std::chrono::milliseconds(ms)); }

// Runs a shell command (a baseline script, a child rpf-bench) and returns the lines of its
// standard output that parse as JSON, in order; other lines are skipped. *status gets
// pclose's status, or -1 when the command could not start.
inline std::vector<nlohmann::json> json_lines_of(const std::string& cmd, int* status = nullptr) {
    std::vector<nlohmann::json> out;
    FILE* f = popen(cmd.c_str(), "r");
    if (!f) {
        if (status) *status = -1;
        return out;
    }
    std::string line;
    auto take = [&] {
        try {
            out.push_back(nlohmann::json::parse(line));
        } catch (...) {
        }
        line.clear();
    };
    char buf[4096];
    while (std::fgets(buf, sizeof(buf), f)) {
        line += buf;
        if (line.back() == '\n') take();  // else a line longer than buf: read on
    }
    if (!line.empty()) take();  // the last line, without its newline
    const int rc = pclose(f);
    if (status) *status = rc;
    return out;
}

}  // namespace rpf::bench
