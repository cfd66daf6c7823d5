// Fixtures shared by the model tests: a temporary folder removed at the end, and a small
// generated cylinder dataset ("cyl", HDF5, keys cyl/obj<i>/0, horizontal cuts).
#pragma once
#include <doctest/doctest.h>
#include <unistd.h>

#include <cstdlib>
#include <string>
#include <vector>

#include "datasets/generators.hpp"
#include "datasets/tools.hpp"

namespace rpf::test {

struct TempDir {
    std::string path;
    explicit TempDir(const char* stem = "rpf-model-test") {
        std::string t = std::string("/tmp/") + stem + "-XXXXXX";
        std::vector<char> buf(t.begin(), t.end());
        buf.push_back('\0');
        REQUIRE(mkdtemp(buf.data()) != nullptr);
        path = buf.data();
    }
    ~TempDir() { std::system(("rm -rf '" + path + "'").c_str()); }
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
};

// n_train + n_val cylinders cut horizontally, radius and height drawn in [lo, 1) from `seed`;
// the first n_train are the train split, the rest val.
inline void write_cylinder_set(const std::string& dir, int n_train, int n_val, uint64_t seed,
                               double lo = 0.3) {
    auto w = data::make_dataset_writer(dir, "cyl", "hdf5");
    data::Rng rng(seed);
    std::vector<std::string> train, val;
    for (int i = 0; i < n_train + n_val; ++i) {
        std::string key = "cyl/obj" + std::to_string(i) + "/0";
        w->add_object(key, data::make_cut_cylinder(rng.uniform(lo, 1.0), rng.uniform(lo, 1.0),
                                                   data::CylinderCut::Horizontal, rng));
        (i < n_train ? train : val).push_back(key);
    }
    w->finish(train, val);
}

}  // namespace rpf::test
