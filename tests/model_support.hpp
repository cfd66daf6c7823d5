// Fixtures shared by the model tests (the temporary folder is tests/temp_dir.hpp): a small
// generated cylinder dataset ("cyl", HDF5, keys cyl/obj<i>/0, horizontal cuts), the settings of a
// tiny CPU training run on it, and a two-stage PTv3 small enough for a test.
#pragma once
#include <doctest/doctest.h>
#include <unistd.h>

#include <cstdlib>
#include <string>
#include <vector>

#include "datasets/generators.hpp"
#include "datasets/tools.hpp"
#include "model/train/trainer.hpp"
#include "tests/temp_dir.hpp"

namespace rpf::test {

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

// `rpf train` on a data root as the tests run it: tiny preset (in_dim 16), 64 points, batch 2,
// loader in the calling thread, one validation object sampled with 2 steps.
inline TrainOptions tiny_train_options(const std::string& data_root) {
    TrainOptions o;
    o.data_root = data_root;
    o.preset = "tiny";
    o.num_points = 64;
    o.batch_size = 2;
    o.workers = 0;
    o.val_limit = 1;
    o.val_steps = 2;
    return o;
}

// Two stages, one block each, head dim 16, patches of 32; 16 output channels (= tiny's in_dim).
inline const char* const kTinyPtv3Json =
    R"({"in_channels":6,"enc_depths":[1,1],"enc_channels":[16,32],"enc_num_head":[1,2],)"
    R"("enc_patch_size":[32,32],"dec_depths":[1],"dec_channels":[16],"dec_num_head":[1],)"
    R"("dec_patch_size":[32],"mlp_ratio":2,"grid_size":0.05,)"
    R"("order":["z","z-trans","hilbert","hilbert-trans"],"drop_path":0.3})";

}  // namespace rpf::test
