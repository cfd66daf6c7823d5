// The PTv3 encoder: config JSON and validation, the official state_dict (names, shapes, 486
// keys, 46,166,272 parameters) against tests/data/ptv3_state_dict.txt, the golden PyTorch
// reference (scripts/ptv3_reference.py --golden: stage geometry, features in eval and train
// BatchNorm mode, every parameter gradient), weight files with prefixes, and bad input.
#include <doctest/doctest.h>

#include <unistd.h>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>

#include "host/autograd_ops.hpp"
#include "host/safetensors.hpp"
#include "model/encoder/ptv3/config.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"
#include "tests/grad_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

using test::error_of;

namespace {
std::string data_path(const std::string& f) { return std::string(RPF_TEST_DATA_DIR) + "/" + f; }

double rel_err(const std::vector<float>& got, const std::vector<float>& ref) {
    REQUIRE(got.size() == ref.size());
    double num = 0, den = 0;
    for (size_t i = 0; i < got.size(); ++i) {
        if (!std::isfinite(got[i])) return INFINITY;
        num += (double(got[i]) - ref[i]) * (double(got[i]) - ref[i]);
        den += double(ref[i]) * ref[i];
    }
    return std::sqrt(num / std::max(den, 1e-30));
}

// A 3-stage config small enough for unit tests (head dim 16).
Ptv3Config tiny_config() {
    Ptv3Config c;
    c.enc_depths = {1, 1, 1};
    c.enc_channels = {16, 16, 32};
    c.enc_num_head = {1, 1, 2};
    c.enc_patch_size = {16, 16, 16};
    c.dec_depths = {1, 1};
    c.dec_channels = {16, 16};
    c.dec_num_head = {1, 1};
    c.dec_patch_size = {16, 16};
    return c;
}

// Points on a jittered lattice (no shared voxels at grid 0.02): B objects of N points.
std::vector<float> lattice_points(int64_t B, int64_t N, uint64_t seed, float spacing = 0.03f) {
    std::vector<float> u = test::randu(static_cast<size_t>(B * N * 3), seed, 0.0f, 0.4f);
    std::vector<float> out(u.size());
    for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < N; ++i) {
            int64_t x = i % 6, y = (i / 6) % 6, z = i / 36;
            int64_t r = (b * N + i) * 3;
            out[r + 0] = (x + u[r + 0] * 0.5f) * spacing - 0.15f;
            out[r + 1] = (y + u[r + 1] * 0.5f) * spacing - 0.15f;
            out[r + 2] = (z + u[r + 2] * 0.5f) * spacing - 0.15f;
        }
    return out;
}

EncoderInputs make_inputs(Device& dev, const std::vector<float>& coords,
                          const std::vector<int32_t>& obj_cu, uint64_t seed) {
    const int64_t T = static_cast<int64_t>(coords.size() / 3);
    EncoderInputs in;
    in.coords = Tensor::from_host(dev, {T, 3}, coords);
    in.normals = Tensor::from_host(dev, {T, 3}, test::randu(static_cast<size_t>(T * 3), seed));
    in.object_segments = ops::attention_segments(dev, obj_cu);
    in.part_segments = in.object_segments;
    in.batch = static_cast<int64_t>(obj_cu.size()) - 1;
    return in;
}

}  // namespace

TEST_CASE("PTv3 config: presets, JSON roundtrip, validation errors name the field") {
    for (const auto& name : ptv3_preset_names()) {
        Ptv3Config c = ptv3_preset(name);
        std::string j = ptv3_config_to_json(c);
        Ptv3Config d = ptv3_config_from_json(j, "roundtrip");
        CHECK(ptv3_config_to_json(d) == j);
        CHECK(d.enc_channels == c.enc_channels);
        CHECK(d.dec_num_head == c.dec_num_head);
        CHECK(d.order == c.order);
        CHECK(d.grid_size == doctest::Approx(c.grid_size));
    }
    Ptv3Config off = ptv3_preset("official");
    CHECK(off.enc_depths == std::vector<int>{2, 2, 2, 6, 2});
    CHECK(off.out_channels() == 64);
    Ptv3Config sm = ptv3_preset("small");
    CHECK(sm.enc_channels == std::vector<int>{16, 32, 64, 128, 256});
    CHECK(sm.dec_channels == std::vector<int>{32, 32, 64, 128});
    CHECK(sm.enc_patch_size == std::vector<int>(5, 256));
    CHECK(sm.out_channels() == 32);
    CHECK(error_of([] { ptv3_preset("huge"); }).find("official, small") != std::string::npos);

    auto bad = [&](const std::function<void(nlohmann::json&)>& edit) {
        nlohmann::json j = nlohmann::json::parse(ptv3_config_to_json(off));
        edit(j);
        return error_of([&] { ptv3_config_from_json(j.dump(), "cfg.json"); });
    };
    CHECK(bad([](auto& j) { j["enc_num_head"][1] = 7; }).find("enc_num_head[1]") !=
          std::string::npos);
    CHECK(bad([](auto& j) {
              j["dec_channels"] = {64, 64, 128};
          }).find("dec_channels") != std::string::npos);
    CHECK(bad([](auto& j) { j["order"] = {"hilbert"}; }).find("\"z\"") != std::string::npos);
    CHECK(bad([](auto& j) { j["order"] = {"z", "peano"}; }).find("peano") != std::string::npos);
    CHECK(bad([](auto& j) { j["stride"] = {2, 4, 2, 2}; }).find("stride[1]") != std::string::npos);
    CHECK(bad([](auto& j) { j.erase("enc_depths"); }).find("enc_depths") != std::string::npos);
    CHECK(bad([](auto& j) { j["drop_path"] = 1.5; }).find("drop_path") != std::string::npos);
    CHECK(bad([](auto& j) { j["enc_patch_size"][0] = 0; }).find("enc_patch_size[0]") !=
          std::string::npos);
    CHECK(error_of([] { ptv3_config_from_json("{not json", "x.json"); }).find("x.json") !=
          std::string::npos);
    // Defaults for the optional fields, unknown keys ignored.
    nlohmann::json j = nlohmann::json::parse(ptv3_config_to_json(sm));
    j.erase("mlp_ratio");
    j.erase("order");
    j["enable_flash"] = true;
    Ptv3Config d = ptv3_config_from_json(j.dump(), "min.json");
    CHECK(d.mlp_ratio == 4.0);
    CHECK(d.order.size() == 4);
}

TEST_CASE(
    "PTv3 official preset: every state_dict name and shape, 486 keys, 46,166,272 parameters") {
    Device& dev = test::device();
    std::ifstream f(data_path("ptv3_state_dict.txt"));
    REQUIRE(f.good());
    std::vector<std::pair<std::string, Shape>> want;
    std::string line;
    while (std::getline(f, line)) {
        if (line.empty() || line[0] == '#') continue;
        size_t tab = line.find('\t');
        REQUIRE(tab != std::string::npos);
        Shape s;
        std::string dims = line.substr(tab + 1);
        std::regex num("[0-9]+");
        for (auto it = std::sregex_iterator(dims.begin(), dims.end(), num);
             it != std::sregex_iterator(); ++it)
            s.push_back(std::stoll(it->str()));
        want.push_back({line.substr(0, tab), s});
    }
    REQUIRE(want.size() == 486);
    ag::ParamStore ps;
    Ptv3Encoder enc(dev, ps, ptv3_preset("official"), "feature_extractor.encoder.", 1);
    const auto& got = enc.state_dict_shapes();
    REQUIRE(got.size() == want.size());
    for (size_t i = 0; i < want.size(); ++i) {
        INFO("entry " << i << ": " << want[i].first);
        CHECK(got[i].first == want[i].first);
        CHECK(shape_str(got[i].second) == shape_str(want[i].second));
    }
    CHECK(enc.num_parameters() == 46166272);
    CHECK(ps.num_parameters() == 46166272);  // buffers are not parameters
    CHECK(enc.buffer_names().size() == 13 * 3);
    CHECK(ps.has("feature_extractor.encoder.dec.dec0.block1.mlp.0.fc2.bias"));
    CHECK(enc.out_dim() == 64);
}

TEST_CASE(
    "PTv3 encoder matches the PyTorch reference: geometry, features (eval, train), gradients") {
    Device& dev = test::device();
    SafeTensors w = read_safetensors(data_path("ptv3_tiny_weights.safetensors"));
    SafeTensors b = read_safetensors(data_path("ptv3_tiny_batch.safetensors"));
    SafeTensors o = read_safetensors(data_path("ptv3_tiny_out.safetensors"));
    Ptv3Config cfg = ptv3_config_from_file(w);
    ag::ParamStore ps;
    Ptv3Encoder enc(dev, ps, cfg, "encoder.", 7);
    enc.load_weights(w);
    enc.set_deterministic(true);
    EncoderInputs in = encoder_inputs_from_batch(dev, b);
    const int64_t T = in.coords.size(0), C = enc.out_dim();

    // Eval mode first (running statistics as loaded; train mode updates them).
    enc.set_training(false);
    Ptv3Trace trace;
    enc.set_trace(&trace);
    ag::Tape nog;
    nog.enabled = false;
    std::vector<float> fe = enc.encode(nog, in)->value.to_host();
    double e_eval = rel_err(fe, o.get_f32("features_eval"));
    MESSAGE("features (eval BN) relative error " << e_eval);
    CHECK(e_eval < 1e-4);

    SUBCASE("stage geometry") {
        auto as64 = [](const std::vector<int32_t>& v) {
            return std::vector<int64_t>(v.begin(), v.end());
        };
        const auto& s0 = trace.stages[0];
        CHECK(s0.code == o.get_i64("code"));
        CHECK(as64(s0.order) == o.get_i64("order"));
        CHECK(as64(s0.nbr_stem) == o.get_i64("nbr0"));
        CHECK(as64(s0.nbr) == o.get_i64("nbr1_stage0"));
        for (int s = 0; s < cfg.num_stages(); ++s) {
            INFO("stage " << s);
            const auto& ts = trace.stages[s];
            if (o.contains("pad." + std::to_string(s))) {
                CHECK(as64(ts.pad) == o.get_i64("pad." + std::to_string(s)));
                CHECK(as64(ts.unpad) == o.get_i64("unpad." + std::to_string(s)));
                CHECK(as64(ts.cu_seqlens) == o.get_i64("cu_seqlens." + std::to_string(s)));
            }
            if (s > 0) {
                CHECK(as64(ts.cluster) == o.get_i64("cluster." + std::to_string(s)));
                CHECK(as64(ts.idx_ptr) == o.get_i64("idx_ptr." + std::to_string(s)));
            }
        }
    }

    SUBCASE("train-mode features and every parameter gradient") {
        enc.set_training(true);
        ag::Tape tape;
        ag::Var f = enc.encode(tape, in);
        std::vector<float> ft = f->value.to_host();
        double e_train = rel_err(ft, o.get_f32("features"));
        MESSAGE("features (train BN) relative error " << e_train);
        CHECK(e_train < 1e-4);
        for (int s = 0; s < cfg.num_stages(); ++s) {
            std::string k = "feat.enc" + std::to_string(s);
            if (!o.contains(k)) continue;
            double e = rel_err(trace.stages[s].feat, o.get_f32(k));
            INFO(k << " relative error " << e);
            CHECK(e < 1e-4);
        }
        // loss = sum(features * loss_weight) as (1, T*C) @ (T*C, 1)
        Tensor lw = Tensor::from_host(dev, {T * C, 1}, o.get_f32("loss_weight"));
        ag::Var loss = ag::matmul(tape, ag::view(tape, f, {1, T * C}), ag::constant(lw));
        ps.zero_grad();
        tape.backward(loss);
        // Gradients that are zero in exact arithmetic (a per-channel constant feeding a
        // train-mode BatchNorm) are listed by the reference; both sides hold round-off there, so
        // they are compared with an absolute tolerance: |g - ref| < 1e-3 * 1e-2 * the median
        // gradient norm (fp32 cancellation over the stage's points leaves ~1e-6 of it).
        std::set<std::string> zero;
        if (o.metadata.count("zero_grads"))
            for (const auto& n : nlohmann::json::parse(o.metadata.at("zero_grads")))
                zero.insert(n.get<std::string>());
        std::vector<double> norms;
        for (const auto& name : enc.parameter_names()) {
            double n2 = 0;
            for (float g : o.get_f32("grad." + name)) n2 += double(g) * g;
            norms.push_back(std::sqrt(n2));
        }
        std::vector<double> sorted = norms;
        std::sort(sorted.begin(), sorted.end());
        const double median = sorted[sorted.size() / 2], floor = 1e-2 * median;
        double worst = 0, worst_zero = 0;
        std::string worst_name;
        int checked = 0;
        for (size_t q = 0; q < enc.parameter_names().size(); ++q) {
            const std::string& name = enc.parameter_names()[q];
            std::string key = "grad." + name;
            REQUIRE_MESSAGE(o.contains(key), "golden file lacks " << key);
            ag::Var v = ps.get("encoder." + name);
            REQUIRE_MESSAGE(v->grad.defined(), name << " received no gradient");
            std::vector<float> g = v->grad.to_host(), ref = o.get_f32(key);
            double e = zero.count(name) ? rel_err(g, ref) * norms[q] / std::max(norms[q], floor)
                                        : rel_err(g, ref);
            const std::string tag = name + (zero.count(name) ? " (zero in exact arithmetic)" : "");
            INFO(tag << " gradient relative error " << e);
            CHECK(e < 1e-3);
            if (zero.count(name)) {
                worst_zero = std::max(worst_zero, e);
            } else if (e > worst) {
                worst = e, worst_name = name;
            }
            ++checked;
        }
        MESSAGE(zero.size() << " exactly-zero gradients: worst error " << worst_zero
                            << " relative to 1e-2 x the median gradient norm " << median);
        // Running statistics after the one train-mode forward.
        auto bufs = enc.buffers();
        double worst_bn = 0;
        for (const auto& [key, t] : o.tensors) {
            if (key.rfind("updated.", 0) != 0) continue;
            std::string name = "encoder." + key.substr(8);
            REQUIRE(bufs.count(name) == 1);
            double e = rel_err(st_to_f32(bufs.at(name)), o.get_f32(key));
            INFO(key << " relative error " << e);
            CHECK(e < 1e-4);
            worst_bn = std::max(worst_bn, e);
        }
        MESSAGE("updated BatchNorm running statistics: worst relative error " << worst_bn);
        MESSAGE(checked << " parameter gradients; worst relative error (nonzero ones) " << worst
                        << " (" << worst_name << ")");
    }
}

TEST_CASE("PTv3 weights: save, load under another prefix, same features; errors name the tensor") {
    Device& dev = test::device();
    Ptv3Config cfg = tiny_config();
    const int64_t N = 60;
    EncoderInputs in =
        make_inputs(dev, lattice_points(2, N, 3), {0, int32_t(N), int32_t(2 * N)}, 4);
    ag::ParamStore pa;
    Ptv3Encoder a(dev, pa, cfg, "", 11);
    a.set_deterministic(true);
    ag::Tape nog;
    nog.enabled = false;
    a.set_training(true);
    a.encode(nog, in);  // moves the running statistics away from (0, 1)
    a.encode(nog, in);
    a.set_training(false);
    std::vector<float> fa = a.encode(nog, in)->value.to_host();
    const std::string path =
        "/tmp/rpf_test_ptv3_weights_" + std::to_string(::getpid()) + ".safetensors";
    a.save_weights(path);
    SafeTensors st = read_safetensors(path);
    CHECK(ptv3_config_to_json(ptv3_config_from_file(st)) == ptv3_config_to_json(cfg));
    CHECK(st.get_i64("embedding.stem.norm.num_batches_tracked")[0] == 2);

    ag::ParamStore pb;
    Ptv3Encoder b(dev, pb, cfg, "feature_extractor.encoder.", 99);
    b.load_weights(st);
    b.set_deterministic(true);
    b.set_training(false);
    std::vector<float> fb = b.encode(nog, in)->value.to_host();
    CHECK(rel_err(fb, fa) == 0.0);
    auto bufs = b.buffers();
    CHECK(bufs.count("feature_extractor.encoder.enc.enc1.down.norm.0.running_var") == 1);
    CHECK(st_to_i64(bufs.at(
              "feature_extractor.encoder.dec.dec0.up.proj_skip.1.num_batches_tracked"))[0] == 2);

    // A file with the official full-model prefix loads too.
    std::map<std::string, StTensor> pref;
    for (auto& [k, t] : st.tensors) pref["feature_extractor.encoder." + k] = t;
    pref["feature_extractor.overlap_head.0.weight"] = st_from_f32({2}, {1, 2});  // ignored
    SafeTensors full;
    full.source = "full.safetensors";
    full.tensors = pref;
    ag::ParamStore pc;
    Ptv3Encoder c(dev, pc, cfg, "encoder.", 5);
    c.load_weights(full);
    c.set_deterministic(true);
    c.set_training(false);
    CHECK(rel_err(c.encode(nog, in)->value.to_host(), fa) == 0.0);

    SafeTensors broken = st;
    broken.tensors.erase("enc.enc1.block0.attn.qkv.bias");
    CHECK(error_of([&] { c.load_weights(broken); }).find("enc.enc1.block0.attn.qkv.bias") !=
          std::string::npos);
    broken = st;
    broken.tensors["enc.enc1.block0.cpe.0.weight"] = st_from_f32({1}, {0.0f});
    CHECK(error_of([&] { c.load_weights(broken); }).find("enc.enc1.block0.cpe.0.weight") !=
          std::string::npos);
    broken = st;
    broken.tensors["enc.enc1.block7.norm1.0.weight"] = st_from_f32({16}, std::vector<float>(16, 1));
    CHECK(error_of([&] { c.load_weights(broken); }).find("unexpected tensor 'enc.enc1.block7") !=
          std::string::npos);
    broken = st;
    broken.tensors.erase("dec.dec1.up.proj.1.running_mean");
    CHECK(error_of([&] { c.load_weights(broken); }).find("dec.dec1.up.proj.1.running_mean") !=
          std::string::npos);
    std::remove(path.c_str());
}

TEST_CASE("PTv3 encoder: seeded shuffles and DropPath are reproducible; modes differ") {
    Device& dev = test::device();
    Ptv3Config cfg = tiny_config();
    cfg.enc_depths = {2, 1, 1};
    cfg.drop_path = 0.3;
    const int64_t N = 60;
    EncoderInputs in =
        make_inputs(dev, lattice_points(2, N, 8), {0, int32_t(N), int32_t(2 * N)}, 9);
    ag::ParamStore ps;
    Ptv3Encoder e(dev, ps, cfg, "", 3);
    ag::Tape nog;
    nog.enabled = false;
    e.set_training(false);
    e.set_seed(42);
    Ptv3Trace tr1, tr2;
    e.set_trace(&tr1);
    std::vector<float> a1 = e.encode(nog, in)->value.to_host();
    e.set_trace(&tr2);
    std::vector<float> a2 = e.encode(nog, in)->value.to_host();  // next draw of the shuffles
    e.set_trace(nullptr);
    // Stage 0 (120 points, patches of 16) has 2 blocks: rows 0 and 1 set its patches.
    CHECK((tr1.stages[0].rows[0] != tr2.stages[0].rows[0] ||
           tr1.stages[0].rows[1] != tr2.stages[0].rows[1]));
    e.set_seed(42);
    std::vector<float> a3 = e.encode(nog, in)->value.to_host();
    CHECK(rel_err(a3, a1) == 0.0);
    e.set_deterministic(true);
    std::vector<float> d1 = e.encode(nog, in)->value.to_host();
    std::vector<float> d2 = e.encode(nog, in)->value.to_host();
    CHECK(rel_err(d2, d1) == 0.0);
    CHECK(rel_err(a2, a1) > 1e-4);  // another draw of the order shuffles
    e.set_training(true);           // BN batch statistics + DropPath (deterministic: no DropPath)
    std::vector<float> t1 = e.encode(nog, in)->value.to_host();
    CHECK(rel_err(t1, d1) > 1e-3);
    e.set_deterministic(false);
    e.set_seed(5);
    std::vector<float> t2 = e.encode(nog, in)->value.to_host();
    e.set_seed(5);
    std::vector<float> t3 = e.encode(nog, in)->value.to_host();
    CHECK(rel_err(t3, t2) == 0.0);  // DropPath masks follow the seed
}

TEST_CASE("PTv3 encoder: a 1-point object gives the same feature alone or in a batch (eval)") {
    Device& dev = test::device();
    Ptv3Config cfg = tiny_config();
    ag::ParamStore ps;
    Ptv3Encoder e(dev, ps, cfg, "", 21);
    e.set_training(false);
    e.set_deterministic(true);
    ag::Tape nog;
    nog.enabled = false;
    std::vector<float> pts = lattice_points(1, 40, 5);
    pts.insert(pts.end(), {0.03f, -0.07f, 0.11f});
    EncoderInputs both = make_inputs(dev, pts, {0, 40, 41}, 6);
    std::vector<float> nb = both.normals.to_host();
    std::vector<float> fb = e.encode(nog, both)->value.to_host();
    EncoderInputs alone = make_inputs(dev, {0.03f, -0.07f, 0.11f}, {0, 1}, 6);
    alone.normals = Tensor::from_host(dev, {1, 3}, {nb[120], nb[121], nb[122]});
    std::vector<float> fa = e.encode(nog, alone)->value.to_host();
    std::vector<float> last(fb.end() - cfg.out_channels(), fb.end());
    CHECK(rel_err(fa, last) < 1e-5);
    for (float x : fb) REQUIRE(std::isfinite(x));
}

TEST_CASE("PTv3 encoder: bad input gives a clear rpf::Error") {
    Device& dev = test::device();
    Ptv3Config cfg = tiny_config();
    ag::ParamStore ps;
    Ptv3Encoder e(dev, ps, cfg, "", 2);
    ag::Tape nog;
    nog.enabled = false;

    // Outside the 16-bit grid: an extent of 2000 at grid 0.02 needs 17 bits.
    std::vector<float> far = lattice_points(1, 20, 1);
    far[0] = 2000.0f;
    std::string msg = error_of([&] { e.encode(nog, make_inputs(dev, far, {0, 20}, 1)); });
    MESSAGE("outside the grid: " << msg);
    CHECK(!msg.empty());

    // NaN coordinate.
    std::vector<float> nanp = lattice_points(1, 20, 1);
    nanp[4] = NAN;
    msg = error_of([&] { e.encode(nog, make_inputs(dev, nanp, {0, 20}, 1)); });
    CHECK(msg.find("NaN") != std::string::npos);

    // All points of the batch in one voxel: eval works (finite), train with one object refuses.
    std::vector<float> one(30 * 3);
    for (size_t i = 0; i < one.size(); ++i) one[i] = 0.001f * static_cast<float>(i % 7);
    EncoderInputs vox = make_inputs(dev, one, {0, 30}, 3);
    e.set_training(false);
    std::vector<float> fv = e.encode(nog, vox)->value.to_host();
    for (float x : fv) REQUIRE(std::isfinite(x));
    e.set_training(true);
    msg = error_of([&] { e.encode(nog, vox); });
    MESSAGE("one voxel, train: " << msg);
    CHECK(msg.find("BatchNorm") != std::string::npos);

    // Empty parts: refused by the batch reader and by the encoder.
    std::vector<float> pts = lattice_points(1, 20, 1);
    std::vector<float> nrm(60, 0.5f);
    msg = error_of([&] {
        encoder_inputs_from_host(dev, 1, 20, pts, nrm, {{10, 0, 10}}, "b.safetensors");
    });
    CHECK(msg.find("part 1") != std::string::npos);
    EncoderInputs ep = make_inputs(dev, pts, {0, 20}, 1);
    ep.part_segments = ops::attention_segments(dev, {0, 10, 10, 20});
    msg = error_of([&] { e.encode(nog, ep); });
    CHECK(msg.find("part 1 has no points") != std::string::npos);
    // Empty object.
    EncoderInputs eo = make_inputs(dev, pts, {0, 0, 20}, 1);
    msg = error_of([&] { e.encode(nog, eo); });
    CHECK(msg.find("object 0 has no points") != std::string::npos);
    // Part counts that do not sum to N.
    msg = error_of([&] {
        encoder_inputs_from_host(dev, 1, 20, pts, nrm, {{10, 5}}, "b.safetensors");
    });
    CHECK(msg.find("15 points") != std::string::npos);
}

// Attention takes any head dim: a PTv3 whose first stage has 8 channels and one head (head
// dim 8), then 16 channels in 2 heads (8), 24 in 1 (24); decoder 8/1 and 12/3 (4). Eval mode,
// serialized patches of 16 (several patches per object): the gradient of sum(w * features)
// with respect to the qkv projections of the 8- and 24-channel stages against central
// differences of the forward.
TEST_CASE("PTv3 encoder runs and differentiates at head dims 4, 8 and 24") {
    Device& dev = test::device();
    Ptv3Config cfg = tiny_config();
    cfg.enc_channels = {8, 16, 24};
    cfg.enc_num_head = {1, 2, 1};
    cfg.dec_channels = {8, 12};
    cfg.dec_num_head = {1, 3};
    validate(cfg, "test");
    const int64_t N = 60;
    EncoderInputs in =
        make_inputs(dev, lattice_points(2, N, 5), {0, int32_t(N), int32_t(2 * N)}, 6);
    ag::ParamStore ps;
    Ptv3Encoder enc(dev, ps, cfg, "", 13);
    enc.set_deterministic(true);
    enc.set_training(false);
    const int64_t C = enc.out_dim();
    const auto w = test::randn(static_cast<size_t>(2 * N * C), 8);
    auto loss_of = [&]() {
        ag::Tape nog;
        nog.enabled = false;
        return test::dot(test::to_double(enc.encode(nog, in)->value.to_host()), test::to_double(w));
    };
    ag::Tape tape;
    ag::Var f = enc.encode(tape, in);
    REQUIRE(f->value.size(0) == 2 * N);
    tape.backward(test::weighted_sum(tape, f, w));
    for (const char* name : {"enc.enc0.block0.attn.qkv.weight", "enc.enc2.block0.attn.qkv.weight",
                             "dec.dec1.block0.attn.qkv.weight"})
        test::check_param_grad(ps.get(name), loss_of, 3, {1e-3, 3e-2}, name);
}
