// rpf_base, the layer without OpenCL: the error hierarchy, whole-or-nothing file writes (a
// failed write leaves the old file and no temporary), the list parsing of the commands and the
// RPF_* knob table.
#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include "host/cl_check.hpp"
#include "host/env.hpp"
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

TEST_CASE("env: one table, one parser; host/README.md lists exactly the table") {
    namespace env = rpf::env;
    const auto& t = env::table();
    REQUIRE(t.size() == static_cast<size_t>(env::Knob::kCount));
    std::set<std::string> names;
    for (size_t i = 0; i < t.size(); ++i) {
        CHECK(static_cast<size_t>(t[i].knob) == i);
        CHECK(std::string(t[i].name).rfind("RPF_", 0) == 0);
        names.insert(t[i].name);
    }
    CHECK(names.size() == t.size());
    // The README's table, one row per knob: "| `RPF_NAME=..." in the table's order.
    std::ifstream readme(RPF_SOURCE_DIR "/host/README.md");
    REQUIRE(readme.good());
    std::vector<std::string> listed;
    for (std::string line; std::getline(readme, line);)
        if (line.rfind("| `RPF_", 0) == 0)
            listed.push_back(line.substr(3, line.find_first_of("=`", 3) - 3));
    std::vector<std::string> want;
    for (const auto& k : t) want.push_back(k.name);
    CHECK(listed == want);
}

TEST_CASE("env: typed reads, bad values name the variable, changes are seen") {
    namespace env = rpf::env;
    struct Restore {
        ~Restore() {
            unsetenv("RPF_SPCONV_NT_ROWS");
            unsetenv("RPF_SPCONV_DX");
        }
    } restore;
    unsetenv("RPF_SPCONV_NT_ROWS");
    CHECK(!env::integer(env::Knob::kSpconvNtRows));
    CHECK(env::integer_or(env::Knob::kSpconvNtRows, 512) == 512);
    setenv("RPF_SPCONV_NT_ROWS", "", 1);  // empty = unset
    CHECK(!env::integer(env::Knob::kSpconvNtRows));
    setenv("RPF_SPCONV_NT_ROWS", "0", 1);
    CHECK(env::integer_or(env::Knob::kSpconvNtRows, 512) == 0);
    setenv("RPF_SPCONV_NT_ROWS", "77", 1);  // a new value is parsed again
    CHECK(*env::integer(env::Knob::kSpconvNtRows) == 77);
    for (const char* bad : {"-1", "12x", "x", "99999999999"}) {
        setenv("RPF_SPCONV_NT_ROWS", bad, 1);
        CHECK_THROWS_WITH_AS(env::integer(env::Knob::kSpconvNtRows),
                             doctest::Contains("RPF_SPCONV_NT_ROWS must be an integer >= 0"),
                             rpf::Error);
    }
    unsetenv("RPF_SPCONV_DX");
    CHECK(!env::is(env::Knob::kSpconvDx, "gemm"));
    setenv("RPF_SPCONV_DX", "gemm", 1);
    CHECK(env::is(env::Knob::kSpconvDx, "gemm"));
    CHECK(!env::is(env::Knob::kSpconvDx, "direct"));
    CHECK(*env::text(env::Knob::kSpconvDx) == "gemm");
    setenv("RPF_SPCONV_DX", "fast", 1);
    CHECK_THROWS_WITH_AS(env::text(env::Knob::kSpconvDx),
                         "RPF_SPCONV_DX must be 'direct' or 'gemm', got 'fast'", rpf::Error);
    // Asking a knob for what it is not is a programming error, caught too.
    CHECK_THROWS_AS(env::integer(env::Knob::kSpconvDx), rpf::Error);
    CHECK_THROWS_AS(env::is(env::Knob::kSpconvDx, "sometimes"), rpf::Error);
}
