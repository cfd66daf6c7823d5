// Official checkpoints (model/io/convert): the golden test (a full RPF checkpoint written by
// PyTorch as Lightning + RPF do, converted and run: features and velocity against the float64
// PyTorch references), the pretraining checkpoint as an overlap model and as `rpf train
// --encoder-ckpt`'s encoder, the official layouts against the published state_dict listings and
// our own models, config inference from the released shapes, and every bad state_dict named.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>

#include "host/error.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"
#include "model/flow/flow_model.hpp"
#include "model/io/bundle.hpp"
#include "model/io/convert.hpp"
#include "model/io/debug_batch.hpp"
#include "model/train/pretrainer.hpp"
#include "tests/model_support.hpp"
#include "tests/ref_support.hpp"
#include "tests/torch_writer.hpp"

using namespace rpf;

using test::error_of;

namespace {

std::string data_path(const std::string& f) { return std::string(RPF_TEST_DATA_DIR) + "/" + f; }

std::string slurp(const std::string& path) {
    std::ifstream f(path);
    REQUIRE(f.good());
    std::stringstream s;
    s << f.rdbuf();
    return s.str();
}

ConvertOptions narrow_options() {
    ConvertOptions o;
    o.encoder_config_json = slurp(data_path("ckpt_full_encoder.json"));
    o.encoder_config_source = "ckpt_full_encoder.json";
    return o;
}

// sqrt(sum (got - ref)^2 / sum ref^2)
double rel_err(const std::vector<float>& got, const std::vector<double>& ref) {
    REQUIRE(got.size() == ref.size());
    double num = 0, den = 0;
    for (size_t i = 0; i < got.size(); ++i) {
        if (!std::isfinite(got[i])) return INFINITY;
        num += (got[i] - ref[i]) * (got[i] - ref[i]);
        den += ref[i] * ref[i];
    }
    return std::sqrt(num / std::max(den, 1e-300));
}

using Layout = std::vector<std::pair<std::string, std::vector<int64_t>>>;

Layout read_listing(const std::string& path) {
    std::ifstream f(path);
    REQUIRE(f.good());
    Layout out;
    std::string line;
    const std::regex num("[0-9]+");
    while (std::getline(f, line)) {
        if (line.empty() || line[0] == '#') continue;
        const size_t tab = line.find('\t');
        REQUIRE(tab != std::string::npos);
        std::vector<int64_t> s;
        const std::string d = line.substr(tab + 1);
        for (auto it = std::sregex_iterator(d.begin(), d.end(), num); it != std::sregex_iterator();
             ++it)
            s.push_back(std::stoll(it->str()));
        out.push_back({line.substr(0, tab), s});
    }
    return out;
}

// A torch.save file with the given state_dict layout whose tensors are stride-0 views of one
// element (so that the released shapes cost a few KB); `storage` is the type of the
// non-counter tensors.
std::vector<uint8_t> layout_file(const Layout& l, const std::string& storage = "FloatStorage",
                                 bool bare = false) {
    std::vector<test::WriterTensor> ts;
    for (const auto& [n, s] : l) {
        const bool count =
            n.size() > 20 && n.compare(n.size() - 20, 20, ".num_batches_tracked") == 0;
        ts.push_back({n, s, count ? "LongStorage" : storage});
    }
    test::PickleWriter p = test::state_dict_pickle(ts, true, bare);
    std::vector<uint8_t> out;
    test::ZipWriter z([&](const void* d, size_t n) {
        const auto* b = static_cast<const uint8_t*>(d);
        out.insert(out.end(), b, b + n);
    });
    z.add("archive/data.pkl", p.bytes.data(), p.bytes.size());
    const uint8_t one[16] = {0, 0, 0x80, 0x3f};
    for (const std::string& type : {storage, std::string("LongStorage")})
        z.add("archive/data/" + type, one, 16);
    z.add("archive/version", "3\n", 2);
    z.finish();
    return out;
}

Layout prefixed(const std::string& p, const Layout& l) {
    Layout out;
    for (const auto& [n, s] : l) out.push_back({p + n, s});
    return out;
}

Layout full_layout(const FlowConfig& f, const Ptv3Config& c) {
    Layout l = prefixed("feature_extractor.encoder.", official_ptv3_layout(c));
    for (const auto& e : prefixed("feature_extractor.", official_overlap_layout(c.out_channels())))
        l.push_back(e);
    for (const auto& e : prefixed("flow_model.", official_dit_layout(f))) l.push_back(e);
    return l;
}

CheckpointPlan plan_of(const std::vector<uint8_t>& bytes, const ConvertOptions& o = {}) {
    io::TorchFile f(io::ByteSource::from_memory(bytes, "layout.ckpt"));
    return plan_conversion(f, o);
}

}  // namespace

TEST_CASE("ckpt golden: a converted RPF checkpoint gives PyTorch's features and velocity") {
    Device& dev = test::device();
    SafeTensors batch = read_safetensors(data_path("ckpt_batch.safetensors"));
    SafeTensors want = read_safetensors(data_path("ckpt_expected.safetensors"));
    const std::string ckpt = data_path("ckpt_full.ckpt");
    // The released heads do not fit this file's PTv3: a plain --ckpt says what to give.
    CHECK(error_of([&] { load_model(dev, ckpt); }).find("give them with --encoder-config") !=
          std::string::npos);
    test::TempDir tmp("rpf-ckpt-golden");
    const std::string out = tmp.path + "/full.safetensors";
    {
        io::TorchFile f = io::TorchFile::open(ckpt);
        CheckpointPlan p = plan_conversion(f, narrow_options());
        CHECK(p.kind == CheckpointKind::kFullModel);
        CHECK(p.flow.embed_dim == 64);
        CHECK(p.flow.num_heads == 2);  // head dim 32
        CHECK(p.ptv3.enc_channels == std::vector<int>{8, 8, 8});
        CHECK(p.ptv3.mlp_ratio == 2.0);   // from the shapes
        CHECK(p.ptv3.grid_size == 0.05);  // from the JSON
        CHECK(p.dropped.size() == 6);     // feature_extractor.norm + overlap_head
        convert_to_file(f, p, out);
    }
    for (int pass = 0; pass < 2; ++pass) {
        CAPTURE(pass);  // 0: in memory (what every --ckpt does), 1: the converted file
        auto m = pass == 0 ? load_model_from(dev, read_checkpoint_file(ckpt, narrow_options()))
                           : load_model(dev, out);
        CHECK(m->objective.anchor_free);  // v1.1 default
        CHECK(m->cfg.num_points == 5000);
        ModelForward r = model_forward(*m, batch);
        const double ef = rel_err(r.features->value.to_host(), want.get_f64("features_f64"));
        const double ev = rel_err(r.velocity->value.to_host(), want.get_f64("velocity_f64"));
        MESSAGE("relative error: features ", ef, ", velocity ", ev);
        CHECK(ef <= 1e-4);
        CHECK(ev <= 1e-4);
    }
    ConvertOptions fixed = narrow_options();
    fixed.anchor_fixed = true;
    CHECK(!load_model_from(dev, read_checkpoint_file(ckpt, fixed))->objective.anchor_free);
}

TEST_CASE("ckpt: the pretraining checkpoint is an overlap model and rpf train's encoder") {
    Device& dev = test::device();
    SafeTensors batch = read_safetensors(data_path("ckpt_batch.safetensors"));
    SafeTensors want = read_safetensors(data_path("ckpt_expected.safetensors"));
    test::TempDir tmp("rpf-ckpt-pretrain");
    const std::string out = tmp.path + "/encoder.safetensors";
    io::TorchFile f = io::TorchFile::open(data_path("ckpt_pretrain.ckpt"));
    CheckpointPlan p = plan_conversion(f, narrow_options());
    CHECK(p.kind == CheckpointKind::kPretrain);
    CHECK(p.listing.epoch == 599);
    convert_to_file(f, p, out);

    // rpf overlap --ckpt: the overlap logits of norm + head on the encoder's features
    SafeTensors st;
    auto om = load_overlap_model(dev, out, &st);
    om->set_training(false);
    om->set_deterministic(true);
    EncoderInputs ein = encoder_inputs_from_batch(dev, batch);
    ag::Tape tape;
    tape.enabled = false;
    ag::Var feats = om->encoder->encode(tape, ein);
    ag::Var logits = om->head->forward(tape, feats);
    CHECK(rel_err(feats->value.to_host(), want.get_f64("features_f64")) <= 1e-4);
    CHECK(rel_err(logits->value.to_host(), test::to_double(want.get_f32("overlap_logits"))) <=
          1e-4);

    // rpf train --encoder-ckpt: the encoder of a new flow model takes the pretrained weights
    SafeTensors est = read_checkpoint_file(out);
    EncoderCheckpointInfo info = encoder_checkpoint_info(est);
    CHECK(info.kind == "ptv3");
    CHECK(info.out_dim == 8);
    FlowConfig cfg = flow_preset("tiny");
    cfg.in_dim = 8, cfg.num_heads = 1;
    auto m = create_model_with_encoder(dev, cfg, flow_encoder_json(est), true, 3);
    CHECK(load_pretrained_encoder(est, *m) == 156);  // every PTv3 parameter and buffer
    m->rf->mutable_encoder().set_training(false);
    dynamic_cast<Ptv3Encoder&>(m->rf->mutable_encoder()).set_deterministic(true);
    CHECK(rel_err(m->rf->encoder().encode(tape, ein)->value.to_host(),
                  want.get_f64("features_f64")) <= 1e-4);
}

TEST_CASE("ckpt: the official layouts are the published listings and our models' names") {
    const Layout dit = official_dit_layout(flow_preset("official"));
    CHECK(dit == read_listing(data_path("dit_state_dict.txt")));
    const Layout ptv3 = official_ptv3_layout(ptv3_preset("official"));
    CHECK(ptv3 == read_listing(data_path("ptv3_state_dict.txt")));
    // The same layouts as what our models register (names and shapes), for other configs too.
    Device& dev = test::device();
    for (const char* preset : {"tiny", "small"}) {
        ag::ParamStore ps;
        FlowModel fm(dev, flow_preset(preset), ps, 1);
        std::map<std::string, std::vector<int64_t>> ours, official;
        for (const auto& p : ps.all()) ours[p->name] = p->value.shape();
        for (const auto& [n, s] : official_dit_layout(flow_preset(preset))) official[n] = s;
        CHECK(ours == official);
    }
    io::TorchFile f = io::TorchFile::open(data_path("ckpt_full.ckpt"));
    const Ptv3Config narrow = plan_conversion(f, narrow_options()).ptv3;
    for (const Ptv3Config& c : {narrow, ptv3_preset("small")}) {
        ag::ParamStore ps;
        Ptv3Encoder enc(dev, ps, c, "", 1);
        Layout ours;
        for (const auto& [n, s] : enc.state_dict_shapes()) ours.push_back({n, s});
        CHECK(ours == official_ptv3_layout(c));
    }
}

TEST_CASE("ckpt: the released shapes give the released configs; --encoder-config is checked") {
    const FlowConfig flow = flow_preset("official");
    const Ptv3Config ptv3 = ptv3_preset("official");
    CheckpointPlan p = plan_of(layout_file(full_layout(flow, ptv3)));
    CHECK(p.kind == CheckpointKind::kFullModel);
    CHECK(p.flow.in_dim == 64);
    CHECK(p.flow.embed_dim == 512);
    CHECK(p.flow.num_layers == 6);
    CHECK(p.flow.num_heads == 8);
    CHECK(ptv3_config_to_json(p.ptv3) == ptv3_config_to_json(ptv3));
    CHECK(p.ptv3_origin == "shapes + the official ptv3_object.yaml");
    CHECK(p.outputs.size() == 176 + 486);
    CHECK(p.metadata.at("objective").find("\"anchor_free\":true") != std::string::npos);

    Layout pre = prefixed("encoder.", official_ptv3_layout(ptv3));
    for (const auto& e : official_overlap_layout(64)) pre.push_back(e);
    CheckpointPlan q = plan_of(layout_file(pre));
    CHECK(q.kind == CheckpointKind::kPretrain);
    CHECK(q.outputs.size() == 486 + 6);
    CHECK(q.metadata.at("overlap_head") == "{\"hidden\":16,\"in_dim\":64}");

    auto with = [&](const std::string& json) {
        ConvertOptions o;
        o.encoder_config_json = json;
        o.encoder_config_source = "enc.json";
        return error_of([&] { plan_of(layout_file(pre), o); });
    };
    CHECK(with("{\"enc_num_head\":[2,4,8,16,32],\"grid_size\":0.01}").empty());
    CHECK(with("{\"enc_channels\":[32,64,128,256,256]}") ==
          "enc.json: enc_channels = [32,64,128,256,256] but the checkpoint's shapes give "
          "[32, 64, 128, 256, 512]");
    CHECK(with("{\"enc_num_heads\":[1]}").find("enc.json: unknown key 'enc_num_heads'") == 0);
    CHECK(with("{\"qkv_bias\":false}").find("qkv_bias = false is not supported") !=
          std::string::npos);
    CHECK(with("{\"order\":\"hilbert\"}").find("order must include \"z\"") != std::string::npos);
    CHECK(with("not json").find("enc.json: not valid JSON") == 0);
    CHECK(with("{\"enc_num_head\":\"two\"}").find("a field has the wrong type") !=
          std::string::npos);
}

TEST_CASE("ckpt: bad state_dicts are refused naming the tensor") {
    const FlowConfig flow = flow_preset("official");
    const Ptv3Config ptv3 = ptv3_preset("official");
    const Layout good = full_layout(flow, ptv3);
    auto err = [&](const Layout& l, const std::string& storage = "FloatStorage") {
        return error_of([&] { plan_of(layout_file(l, storage)); });
    };
    Layout missing = good;
    missing.pop_back();  // flow_model.final_mlp.4.weight
    CHECK(err(missing) ==
          "layout.ckpt: missing tensor 'flow_model.final_mlp.4.weight' (shape [3, "
          "256]) of the PointCloudDiT; 1 of its 176 tensors are missing");
    Layout extra = good;
    extra.push_back({"flow_model.extra.weight", {3}});
    CHECK(err(extra) ==
          "layout.ckpt: unexpected tensor 'flow_model.extra.weight' (shape [3]) that "
          "the official PointCloudDiT of this config does not have");
    Layout shape = good;
    for (auto& e : shape)
        if (e.first == "feature_extractor.encoder.enc.enc2.block1.attn.qkv.weight")
            e.second = {384, 127};
    CHECK(err(shape) ==
          "layout.ckpt: tensor 'feature_extractor.encoder.enc.enc2.block1.attn.qkv."
          "weight' has shape [384, 127], the PTv3 encoder of this config expects "
          "[384, 128]");
    CHECK(err(good, "IntStorage").find("is I32, expected a floating-point tensor") !=
          std::string::npos);
    CHECK(err(good, "ComplexFloatStorage").find("dtype ComplexFloatStorage is not supported") !=
          std::string::npos);
    Layout other = {{"model.weight", {3}}};
    CHECK(err(other).find("not an RPF checkpoint") != std::string::npos);
    Layout mismatch = full_layout(flow_preset("small"), ptv3);  // DiT in_dim 32, PTv3 gives 64
    CHECK(err(mismatch).find("the PTv3 encoder gives 64 features per point, the flow model") !=
          std::string::npos);
    Layout stray = good;
    stray.push_back({"optimizer.step", {}});
    CHECK(err(stray).find("unexpected tensor 'optimizer.step'") != std::string::npos);
    CHECK(error_of([&] { read_checkpoint_file(data_path("ckpt_evil_state.ckpt")); }) ==
          data_path("ckpt_evil_state.ckpt") +
              ": state_dict entry 'norm.weight' is object made by posix.system (not run), not a "
              "tensor");
    CheckpointPlan bare = plan_of(layout_file(good, "FloatStorage", true));  // torch.save(sd)
    CHECK(bare.listing.bare_state_dict);
    CHECK(bare.kind == CheckpointKind::kFullModel);
    {
        test::PickleWriter w;  // {"epoch": 1, "model": None}: neither Lightning nor a state_dict
        w.proto().empty_dict().mark().str("epoch").integer(1).str("model").none().setitems().stop();
        std::vector<uint8_t> z;
        test::ZipWriter zw([&](const void* d, size_t n) {
            z.insert(z.end(), static_cast<const uint8_t*>(d), static_cast<const uint8_t*>(d) + n);
        });
        zw.add("archive/data.pkl", w.bytes.data(), w.bytes.size());
        zw.finish();
        CHECK(error_of([&] { plan_of(z); }) ==
              "layout.ckpt: no 'state_dict' entry (top-level keys: epoch, model); not a Lightning "
              "checkpoint or a state_dict");
    }
    CHECK(error_of([&] {
              read_checkpoint_file(data_path("ckpt_dtypes.pt"));
          }).find("not an RPF checkpoint") != std::string::npos);
    // the hostile pretraining checkpoint converts (its payloads sit outside the state_dict)
    io::TorchFile evil = io::TorchFile::open(data_path("ckpt_evil.ckpt"));
    CheckpointPlan ep = plan_conversion(evil, narrow_options());
    CHECK(ep.listing.foreign_globals.count("posix.system") == 1);
    CHECK(ep.metadata.at("converted_from").find("posix.system") != std::string::npos);
    CHECK(convert_to_memory(evil, ep).tensors.size() == 162);
}
