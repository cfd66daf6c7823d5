// rpf_base, the layer without OpenCL: the error hierarchy, whole-or-nothing file writes (a
// failed write leaves the old file and no temporary) and the list parsing of the commands.
#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <type_traits>

#include "host/cl_check.hpp"
#include "host/error.hpp"
#include "host/file_io.hpp"
#include "host/strings.hpp"
#include "tests/temp_dir.hpp"

namespace fs = std::filesystem;

namespace {
std::string slurp(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
}
int entries(const std::string& dir) {
    int n = 0;
    for (const auto& e : fs::directory_iterator(dir)) n += e.exists();
    return n;
}
}  // namespace

TEST_CASE("one error hierarchy: every error of the library is an rpf::Error") {
    static_assert(std::is_base_of_v<rpf::Error, rpf::ClError>);
    static_assert(std::is_base_of_v<rpf::Error, rpf::ClBuildError>);
    static_assert(std::is_base_of_v<rpf::Error, rpf::OutOfMemory>);
    const rpf::ClError e(CL_INVALID_VALUE, "clFoo(x)", "a.cpp", 7);
    CHECK(std::string(e.what()).find("CL_INVALID_VALUE") != std::string::npos);
    CHECK(std::string(e.what()).find("clFoo(x) at a.cpp:7") != std::string::npos);
    CHECK_THROWS_WITH_AS(RPF_CHECK(1 + 1 == 3, "sum ", 2, " != ", 3), "sum 2 != 3", rpf::Error);
}

TEST_CASE("write_file_atomic: whole or nothing, no temporary left behind") {
    rpf::test::TempDir t("rpf-base");
    const std::string f = t / "a.bin";
    rpf::write_file_atomic(f, std::string("first"));
    rpf::write_file_atomic(f, std::string("second"), /*sync=*/true);
    CHECK(slurp(f) == "second");
    CHECK(entries(t.path) == 1);
    // A write that cannot happen (its folder is missing) names the path and changes nothing.
    const std::string missing = t / "no/such/b.bin";
    CHECK_THROWS_WITH_AS(rpf::write_file_atomic(missing, std::string("x")),
                         doctest::Contains(missing.c_str()), rpf::Error);
    CHECK(rpf::try_write_file_atomic(missing, "x", 1).has_value());
    // A rename onto a folder that is not empty fails: the folder and its file stay, the
    // temporary goes.
    fs::create_directories(t / "d");
    rpf::write_file_atomic(t / "d/keep", std::string("k"));
    CHECK(rpf::try_write_file_atomic(t / "d", "new", 3).has_value());
    CHECK(slurp(t / "d/keep") == "k");
    CHECK(entries(t.path) == 2);
    CHECK(rpf::path_exists(f));
    CHECK(rpf::path_exists(t.path));
    CHECK(!rpf::path_exists(t / "missing"));
    const std::string a = rpf::temp_path_beside(f), b = rpf::temp_path_beside(f);
    CHECK(a != b);
    CHECK(a.rfind(f + ".tmp.", 0) == 0);
}

TEST_CASE("comma lists: empty items dropped, integers checked") {
    using V = std::vector<std::string>;
    CHECK(rpf::split_list("a,b,,c,") == V{"a", "b", "c"});
    CHECK(rpf::split_list("").empty());
    CHECK(rpf::split_list(",,").empty());
    CHECK(rpf::split_list("x") == V{"x"});
    CHECK(rpf::parse_int_list("10,-2,,3000000000", "--m") ==
          std::vector<int64_t>{10, -2, 3000000000LL});
    CHECK_THROWS_WITH_AS(rpf::parse_int_list("1,x2", "--milestones"),
                         "--milestones: 'x2' is not an integer", rpf::Error);
    CHECK_THROWS_AS(rpf::parse_int_list("1.5", "--m"), rpf::Error);
    CHECK_THROWS_AS(rpf::parse_int_list("99999999999999999999", "--m"), rpf::Error);
}
