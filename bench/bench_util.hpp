// Timing helpers shared by the rpf-bench suites.
#pragma once
#include <algorithm>
#include <chrono>
#include <fstream>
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

}  // namespace rpf::bench
