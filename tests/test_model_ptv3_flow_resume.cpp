// Flow training with a (pretrained) PTv3 encoder is resumable: 2 steps + resume to 4 equals 4
// steps straight (parameters, AdamW moments, BatchNorm running statistics), so a killed run
// loses only the steps since its last checkpoint. The checkpoint carries BatchNorm buffers that
// are not parameters; a resume must accept them. `--encoder ptv3` trains a PTv3 from random
// weights jointly with the flow model; conflicting encoder options are refused.
#include <doctest/doctest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>

#include "datasets/generators.hpp"
#include "datasets/tools.hpp"
#include "host/safetensors.hpp"
#include "model/io/bundle.hpp"
#include "model/train/pretrainer.hpp"
#include "model/train/trainer.hpp"
#include "tests/model_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {
// `steps` of pretraining of the tiny PTv3 on ROOT/data: the file `rpf train --encoder-ckpt` takes.
PretrainSummary pretrain_tiny_ptv3(Device& dev, const std::string& root, int64_t steps) {
    PretrainOptions po;
    po.data_root = root + "/data";
    po.out_dir = root + "/pre";
    po.encoder.kind = "ptv3";
    po.encoder.ptv3_config_json = test::kTinyPtv3Json;
    po.num_points = 64;
    po.batch_size = 2;
    po.workers = 0;
    po.steps = steps;
    po.val_limit = 1;
    po.progress = false;
    return pretrain_encoder(dev, po);
}
}  // namespace

TEST_CASE("flow training with a PTv3 encoder resumes exactly where it stopped") {
    test::TempDir tmp("rpf-ptv3-resume");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 5, 1, 5);
    Device& dev = test::device();
    // A one-step pretraining gives the encoder file `rpf train --encoder-ckpt` takes.
    PretrainSummary ps = pretrain_tiny_ptv3(dev, root, 1);

    TrainOptions o = test::tiny_train_options(root + "/data");  // in_dim 16 = dec_channels[0]
    o.ckpt_every = 2;
    o.seed = 7;
    o.lr = 1e-3f;
    o.milestones = {3};
    o.encoder_ckpt = ps.encoder_path;
    o.steps = 4;
    o.out_dir = root + "/straight";
    CHECK(train_flow(dev, o).steps_done == 4);
    o.out_dir = root + "/resumed";
    o.steps = 2;
    train_flow(dev, o);
    o.steps = 4;
    CHECK(train_flow(dev, o).steps_done == 4);

    SafeTensors sa = read_safetensors(root + "/straight/last.safetensors");
    SafeTensors sb = read_safetensors(root + "/resumed/last.safetensors");
    REQUIRE(sa.names() == sb.names());
    const std::string bn = "feature_extractor.encoder.embedding.stem.norm.running_mean";
    REQUIRE(sa.contains(bn));
    double worst = 0, moved = 0;
    for (const auto& name : sa.names()) {
        if (name.find("num_batches_tracked") != std::string::npos) {
            CHECK(sa.get_i64(name) == sb.get_i64(name));
            continue;
        }
        auto x = sa.get_f32(name), y = sb.get_f32(name);
        for (size_t i = 0; i < x.size(); ++i)
            worst = std::max(worst, double(std::fabs(x[i] - y[i])));
    }
    for (float v : sa.get_f32(bn)) moved += std::fabs(v);
    INFO("worst difference " << worst);
    CHECK(worst < 1e-6);
    CHECK(moved > 0);  // the BatchNorm statistics are live, so the comparison above means something
}

TEST_CASE(
    "rpf train --encoder ptv3: a randomly initialised PTv3 trained jointly; bad options refused") {
    test::TempDir tmp("rpf-ptv3-scratch");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 4, 1, 9);
    Device& dev = test::device();
    TrainOptions o = test::tiny_train_options(root + "/data");  // in_dim 16 = dec_channels[0]
    o.encoder = "ptv3";
    o.ptv3_config_json = test::kTinyPtv3Json;
    o.ckpt_every = 1;
    o.lr = 1e-3f;
    o.steps = 1;
    o.out_dir = root + "/run";
    CHECK(train_flow(dev, o).steps_done == 1);
    SafeTensors s1 = read_safetensors(root + "/run/last.safetensors");
    o.steps = 3;
    CHECK(train_flow(dev, o).steps_done == 3);
    SafeTensors s3 = read_safetensors(root + "/run/last.safetensors");
    // The encoder is the PTv3 (official names), and its weights moved: gradients reach it.
    const std::string w = "feature_extractor.encoder.embedding.stem.conv.weight";
    REQUIRE(s3.contains(w));
    CHECK(!s3.contains("encoder.mlp.0.weight"));
    double moved = 0;
    auto a = s1.get_f32(w), b = s3.get_f32(w);
    REQUIRE(a.size() == b.size());
    for (size_t i = 0; i < a.size(); ++i) moved = std::max(moved, double(std::fabs(a[i] - b[i])));
    CHECK(moved > 1e-5);
    auto m = load_model(dev, root + "/run/last.safetensors");
    CHECK(m->rf->encoder().kind() == "ptv3");

    // Refusals, each naming the problem.
    TrainOptions bad = o;
    bad.out_dir = root + "/bad";
    bad.ptv3_config_json.clear();  // tiny has no PTv3 preset
    CHECK_THROWS_WITH_AS(train_flow(dev, bad), doctest::Contains("no 'tiny' preset"), Error);
    bad = o;
    bad.out_dir = root + "/bad2";
    bad.encoder = "cnn";
    CHECK_THROWS_WITH_AS(train_flow(dev, bad), doctest::Contains("mlp or ptv3"), Error);
}

TEST_CASE("rpf train --freeze-encoder: the pretrained PTv3 stays bit-identical, the DiT trains") {
    test::TempDir tmp("rpf-ptv3-frozen");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 4, 1, 6);
    Device& dev = test::device();
    PretrainSummary ps = pretrain_tiny_ptv3(dev, root, 2);
    SafeTensors pre = read_safetensors(ps.encoder_path);

    TrainOptions o = test::tiny_train_options(root + "/data");
    o.out_dir = root + "/run";
    o.lr = 1e-3f;
    o.steps = 3;
    o.encoder_ckpt = ps.encoder_path;
    o.freeze_encoder = true;
    CHECK(train_flow(dev, o).steps_done == 3);
    SafeTensors run = read_safetensors(root + "/run/last.safetensors");
    int compared = 0;
    for (const auto& name : pre.names()) {  // "encoder.<official>" in the pretraining file
        if (name.rfind("encoder.", 0) != 0) continue;
        const std::string in_flow = "feature_extractor." + name;
        REQUIRE(run.contains(in_flow));
        CHECK_MESSAGE(run.get(in_flow).data == pre.get(name).data, in_flow);  // weights and BN
        ++compared;
    }
    CHECK(compared > 20);
    // ... while the DiT moved away from its initialisation (same seed, one step fewer)
    o.out_dir = root + "/run1";
    o.steps = 1;
    train_flow(dev, o);
    SafeTensors one = read_safetensors(root + "/run1/last.safetensors");
    const std::string dit = "final_mlp.0.weight";
    REQUIRE(run.contains(dit));
    CHECK(run.get(dit).data != one.get(dit).data);

    TrainOptions bad = o;  // nothing to freeze without trained encoder weights
    bad.encoder_ckpt.clear();
    bad.out_dir = root + "/bad";
    CHECK_THROWS_WITH_AS(train_flow(dev, bad), doctest::Contains("--freeze-encoder needs"), Error);
}
