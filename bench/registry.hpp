// Benchmark registry of rpf-bench: each bench/*.cpp registers a named suite with RPF_BENCH;
// `rpf-bench NAME [args]` runs one, `rpf-bench all` runs every suite. Output: JSON lines.
#pragma once
#include <string>
#include <vector>

namespace rpf::bench {
using BenchFn = int (*)(int argc, char** argv);
struct BenchSuite {
    std::string name, summary;
    BenchFn fn;
};
std::vector<BenchSuite>& bench_registry();
struct BenchRegistrar {
    BenchRegistrar(const char* name, const char* summary, BenchFn fn) {
        bench_registry().push_back({name, summary, fn});
    }
};
}  // namespace rpf::bench

#define RPF_BENCH_CONCAT_INNER(a, b) a##b
#define RPF_BENCH_CONCAT(a, b) RPF_BENCH_CONCAT_INNER(a, b)
#define RPF_BENCH(name, summary, fn) \
    static ::rpf::bench::BenchRegistrar RPF_BENCH_CONCAT(rpf_bench_, __LINE__)(name, summary, fn)
