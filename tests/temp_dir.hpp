// A temporary folder for one test: made by mkdtemp under the system's temporary directory,
// removed with everything in it when the scope ends (std::filesystem, no shell). Shared by every
// test area.
#pragma once
#include <doctest/doctest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace rpf::test {

struct TempDir {
    std::string path;
    explicit TempDir(const std::string& stem = "rpf-test") {
        std::string tmpl = (std::filesystem::temp_directory_path() / (stem + "-XXXXXX")).string();
        REQUIRE(::mkdtemp(tmpl.data()) != nullptr);
        path = tmpl;
    }
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(path, ec);
    }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    std::string operator/(const std::string& name) const { return path + "/" + name; }
};

}  // namespace rpf::test
