// rpf-bench entry point. OpenBLAS reads OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE when the library
// loads, so if either is set we re-execute ourselves without them (a fair baseline); the
// environment of tests and CI is never changed.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <string>

#include "bench/registry.hpp"

namespace rpf::bench {
std::vector<BenchSuite>& bench_registry() {
    static std::vector<BenchSuite> r;
    return r;
}
}  // namespace rpf::bench

int main(int argc, char** argv) {
    if (std::getenv("OPENBLAS_CORETYPE") || std::getenv("OPENBLAS_L2_SIZE")) {
        unsetenv("OPENBLAS_CORETYPE");
        unsetenv("OPENBLAS_L2_SIZE");
        setenv("RPF_BENCH_UNSET_OPENBLAS_ENV", "1", 1);
        execv("/proc/self/exe", argv);
        std::perror("rpf-bench: re-exec without OPENBLAS_CORETYPE failed");
    }
    auto suites = rpf::bench::bench_registry();
    std::sort(suites.begin(), suites.end(), [](auto& a, auto& b) { return a.name < b.name; });
    if (argc < 2 || !std::strcmp(argv[1], "--help")) {
        std::printf("usage: rpf-bench <suite>|all [options]\n\nsuites:\n");
        for (auto& s : suites) std::printf("  %-10s %s\n", s.name.c_str(), s.summary.c_str());
        std::printf(
            "\nOutput: one JSON object per line. OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE "
            "are unset for the OpenBLAS baseline.\n");
        return argc < 2 ? 2 : 0;
    }
    std::string want = argv[1];
    int rc = 0;
    bool found = false;
    for (auto& s : suites) {
        if (want != "all" && want != s.name) continue;
        found = true;
        try {
            rc |= s.fn(argc - 1, argv + 1);
        } catch (const std::exception& e) {
            std::fprintf(stderr, "rpf-bench %s: error: %s\n", s.name.c_str(), e.what());
            rc = 1;
        }
        std::fflush(stdout);
    }
    if (!found) {
        std::fprintf(stderr, "rpf-bench: unknown suite '%s'\n", want.c_str());
        return 2;
    }
    return rc;
}
