// The per-device kernel-parameter table (host/ops/kernel_params.*), its tuned file, and the
// parallel program prebuild with the per-device manifest beside the program cache
// (Device::prebuild / known_programs, what `rpf devices --warm` runs).
#include <doctest/doctest.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>

#include "host/ops/kernel_params.hpp"
#include "tests/ref_support.hpp"
#include "tests/temp_dir.hpp"

using namespace rpf;

TEST_CASE("kernel parameter table rows follow what the device reports") {
    ops::DeviceTraits avx512;
    avx512.cpu = true;
    avx512.native_float = 16;
    avx512.cache_bytes = 32u << 20;
    ops::KernelParams p = ops::table_params(avx512);
    CHECK(p.row == "cpu-w16");
    CHECK(p.gemm_vw == 16);
    CHECK(p.gemm_mr == 12);
    CHECK(p.attn_qv == 2);
    CHECK(p.gemm_slice_bytes == (2 << 20));

    ops::DeviceTraits avx2 = avx512;
    avx2.native_float = 8;
    avx2.cache_bytes = 4u << 20;  // a small last-level cache halves the B slice
    p = ops::table_params(avx2);
    CHECK(p.row == "cpu-w8");
    CHECK(p.gemm_vw == 8);
    CHECK(p.gemm_mr == 6);
    CHECK(p.attn_qv == 1);
    CHECK(p.gemm_slice_bytes == (1 << 20));

    ops::DeviceTraits gpu;
    gpu.gpu = true;
    gpu.native_float = 1;
    CHECK(ops::table_params(gpu).row == "gpu");

    // The device under test gets its row (or row+tuned) and a consistent register block.
    const ops::KernelParams& mine = ops::kernel_params(test::device());
    CHECK(mine.row.rfind(ops::table_params(ops::device_traits(test::device())).row, 0) == 0);
    CHECK((mine.gemm_vw == 8 || mine.gemm_vw == 16));
}

TEST_CASE("tuned parameters are stored beside the program cache, only where they differ") {
    test::TempDir tmp("rpf-tuned");
    const std::string tmpl = tmp.path;
    setenv("RPF_CL_CACHE_DIR", tmpl.c_str(), 1);
    Device& dev = test::device();
    ops::KernelParams p = ops::table_params(ops::device_traits(dev));
    p.gemm_kc = p.gemm_kc == 384 ? 256 : 384;
    p.attn_nqb[64] = 4;
    const std::string path = ops::store_tuned_params(dev, p);
    REQUIRE(!path.empty());
    CHECK(path.rfind(tmpl + "/tuned-", 0) == 0);
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    const std::string text = ss.str();
    CHECK(text.find("gemm.kc " + std::to_string(p.gemm_kc) + "\n") != std::string::npos);
    CHECK(text.find("attn.nqb.64 4\n") != std::string::npos);
    CHECK(text.find("gemm.slice_bytes") == std::string::npos);  // same as the table row
    unsetenv("RPF_CL_CACHE_DIR");
}

TEST_CASE("prebuild builds programs in parallel once, and the manifest lists them") {
    test::TempDir tmp("rpf-prebuild");
    const std::string tmpl = tmp.path;
    setenv("RPF_CL_CACHE_DIR", tmpl.c_str(), 1);
    const std::vector<ProgramSpec> specs = {{"tensor", "-DRPF_TEST_PREBUILD=1"},
                                            {"tensor", "-DRPF_TEST_PREBUILD=2"},
                                            {"tensor", "-DRPF_TEST_PREBUILD=1"}};  // duplicate
    {
        Device d1;
        CHECK(d1.known_programs().empty());
        int calls = 0, last_total = 0;
        d1.prebuild(specs, 2, [&](int, int total) { ++calls, last_total = total; });
        CHECK(d1.programs_compiled() == 2);
        CHECK(last_total == 2);
        CHECK(calls >= 1);
        d1.kernel("tensor", "strided_copy_u32", "-DRPF_TEST_PREBUILD=2");  // already built
        CHECK(d1.programs_compiled() + d1.programs_loaded_from_cache() == 2);
    }
    {
        Device d2;
        auto known = d2.known_programs();
        CHECK(known.size() == 2);
        d2.prebuild(known);
        CHECK(d2.programs_loaded_from_cache() == 2);  // from the binary cache, not from source
        CHECK(d2.programs_compiled() == 0);
    }
    // A spec that cannot build is an error naming it, after the others were built.
    {
        Device d3;
        CHECK_THROWS_WITH_AS(d3.prebuild({{"no_such_family", ""}}),
                             doctest::Contains("no_such_family"), Error);
    }
    unsetenv("RPF_CL_CACHE_DIR");
}
