// The PTv3 encoder inside the flow model: a model built from {"kind":"ptv3",...}, one training
// step reaching every encoder parameter, and save_model / load_model keeping the parameters
// and the BatchNorm buffers (eval features identical after the round trip).
#include <doctest/doctest.h>

#include <unistd.h>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <random>

#include "datasets/loader.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/io/bundle.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {
// A 3-stage PTv3 with 16 output channels (= the tiny flow preset's in_dim).
std::string tiny_ptv3_json() {
    Ptv3Config c;
    c.enc_depths = {1, 1, 1};
    c.enc_channels = {16, 16, 32};
    c.enc_num_head = {1, 1, 2};
    c.enc_patch_size = {32, 32, 32};
    c.dec_depths = {1, 1};
    c.dec_channels = {16, 16};
    c.dec_num_head = {1, 1};
    c.dec_patch_size = {32, 32};
    nlohmann::json j = {{"kind", "ptv3"},
                        {"config", nlohmann::json::parse(ptv3_config_to_json(c))}};
    return j.dump();
}

// One object of N points in two parts (points on a jittered lattice: no shared voxels).
data::Batch tiny_batch(int N) {
    data::Batch b;
    b.B = 1;
    b.N = N;
    std::mt19937_64 rng(4);
    std::uniform_real_distribution<float> u(0.0f, 0.006f), n(-1.0f, 1.0f);
    for (int i = 0; i < N; ++i) {
        int x = i % 5, y = (i / 5) % 5, z = i / 25;
        b.pointclouds.insert(b.pointclouds.end(),
                             {x * 0.03f + u(rng), y * 0.03f + u(rng), z * 0.03f + u(rng)});
        b.pointclouds_gt.insert(b.pointclouds_gt.end(), {n(rng), n(rng), n(rng)});
        b.normals.insert(b.normals.end(), {n(rng), n(rng), n(rng)});
    }
    b.points_per_part.assign(b.max_parts, 0);
    b.points_per_part[0] = N / 2;
    b.points_per_part[1] = N - N / 2;
    b.anchor_parts.assign(b.max_parts, 0);
    b.anchor_parts[0] = 1;
    b.anchor_indices.assign(N, 0);
    for (int i = 0; i < N / 2; ++i) b.anchor_indices[i] = 1;
    b.scales = {1.0f};
    return b;
}
}  // namespace

TEST_CASE("Flow model with the PTv3 encoder: gradients reach the encoder; checkpoint round trip") {
    Device& dev = test::device();
    FlowConfig cfg = flow_preset("tiny");
    auto m = create_model_with_encoder(dev, cfg, tiny_ptv3_json(), true, 3);
    REQUIRE(m->rf->encoder().kind() == "ptv3");
    CHECK(m->params.has("feature_extractor.encoder.embedding.stem.conv.weight"));
    DeviceBatch db = upload_batch(dev, tiny_batch(80));

    ops::RngStream rng(1);
    m->params.zero_grad();
    double loss = m->rf->loss_and_backward(db, m->objective, rng);
    CHECK(std::isfinite(loss));
    int enc_params = 0, with_grad = 0;
    for (const auto& p : m->params.all()) {
        if (p->name.rfind("feature_extractor.encoder.", 0) != 0) continue;
        ++enc_params;
        if (!p->grad.defined()) continue;
        double n2 = 0;
        for (float g : p->grad.to_host()) n2 += double(g) * g;
        if (n2 > 0) ++with_grad;
    }
    // Every encoder parameter but the Linear biases ahead of a train-mode BatchNorm (and the
    // last fc2 bias of stages feeding only BatchNorms) gets a nonzero gradient.
    MESSAGE(with_grad << " of " << enc_params << " encoder parameters have a nonzero gradient");
    CHECK(with_grad >= enc_params - 10);
    CHECK(with_grad > 0);

    // The training step ran the encoder in train mode: its BatchNorm buffers moved.
    auto bufs = m->rf->encoder().buffers();
    CHECK(st_to_i64(bufs.at(
              "feature_extractor.encoder.embedding.stem.norm.num_batches_tracked"))[0] == 1);

    const std::string path =
        "/tmp/rpf_test_flow_ptv3_" + std::to_string(::getpid()) + ".safetensors";
    save_model(path, *m, nullptr, "{}");
    SafeTensors st;
    auto m2 = load_model(dev, path, &st);
    CHECK(st.contains("feature_extractor.encoder.dec.dec0.up.proj_skip.1.running_var"));
    CHECK(m2->rf->encoder().kind() == "ptv3");
    auto bufs2 = m2->rf->encoder().buffers();
    REQUIRE(bufs2.size() == bufs.size());
    for (const auto& [k, t] : bufs) CHECK(bufs2.at(k).data == t.data);
    for (const auto& p : m->params.all())
        CHECK(m2->params.get(p->name)->value.to_host() == p->value.to_host());

    // Same eval features from both (seeded shuffles restart from the same seed).
    auto* e1 = dynamic_cast<Ptv3Encoder*>(&m->rf->mutable_encoder());
    auto* e2 = dynamic_cast<Ptv3Encoder*>(&m2->rf->mutable_encoder());
    REQUIRE((e1 && e2));
    for (auto* e : {e1, e2}) {
        e->set_training(false);
        e->set_seed(9);
    }
    ag::Tape nog;
    nog.enabled = false;
    CHECK(e1->encode(nog, db.enc)->value.to_host() == e2->encode(nog, db.enc)->value.to_host());

    // A checkpoint without the buffers is refused naming the tensor.
    st.tensors.erase("feature_extractor.encoder.enc.enc1.down.norm.0.running_mean");
    write_safetensors(path, st.tensors, st.metadata);
    try {
        load_model(dev, path);
        FAIL("load_model accepted a checkpoint without BatchNorm buffers");
    } catch (const Error& e) {
        CHECK(std::string(e.what()).find("enc.enc1.down.norm.0.running_mean") != std::string::npos);
    }
    std::remove(path.c_str());
}
