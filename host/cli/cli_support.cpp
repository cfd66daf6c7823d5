// Helpers shared by the `rpf` commands (cli_support.hpp).
#include "host/cli/cli_support.hpp"

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "host/error.hpp"
#include "model/io/convert.hpp"
#include "rpf/rpf.hpp"

namespace rpf::cli {

int parse_or_exit(CLI::App& app, int argc, char** argv) {
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e) == 0 ? -1 : 2;
    }
    return 0;
}

std::string default_checkpoint() { return shipped_model(RPF_TASK_ASSEMBLY); }

std::string shipped_model(int32_t task) {
    char buf[4096];
    rpf::api::check(rpf_default_model_path(task, buf, sizeof buf));
    return buf;
}

const char* const kDeterministicHelp =
    "PTv3 encoder: the four serialization orders in their listed order at every stage (no "
    "shuffle), so the encoding does not depend on the seed";

std::unique_ptr<ModelBundle> load_model_for_inference(Device& dev, const std::string& ckpt,
                                                      int& points_per_object, bool deterministic,
                                                      uint64_t seed, bool raw_weights) {
    SafeTensors st;
    if (is_torch_checkpoint(ckpt))
        std::fprintf(stderr,
                     "rpf: %s is a PyTorch checkpoint: converting it in memory (official "
                     "PTv3 config, anchor-free objective; for RPF_base_full_ep2000.ckpt "
                     "run `rpf convert --anchor-fixed` once)\n",
                     ckpt.c_str());
    auto m = load_model(dev, ckpt, &st, !raw_weights);
    // PTv3: no order shuffle at inference (the official encoder shuffles in eval mode too)
    PointEncoder& enc = m->rf->mutable_encoder();
    enc.set_deterministic(deterministic);
    enc.set_seed(seed ^ 0x70747633ull);  // otherwise the shuffles flow from --seed
    if (points_per_object <= 0) {
        points_per_object = m->cfg.num_points;
        if (auto it = st.metadata.find("train_state"); it != st.metadata.end())
            points_per_object =
                nlohmann::json::parse(it->second).value("num_points", points_per_object);
    }
    return m;
}

std::string read_text_file(const std::string& path) {
    std::ifstream f(path, std::ios::binary);
    RPF_CHECK(f.good(), path, ": cannot open");
    std::ostringstream s;
    s << f.rdbuf();
    RPF_CHECK(!f.bad(), path, ": cannot read");
    return s.str();
}

ConvertOptions convert_options(const std::string& encoder_config, bool anchor_fixed) {
    ConvertOptions o;
    if (!encoder_config.empty()) {
        o.encoder_config_json = read_text_file(encoder_config);
        o.encoder_config_source = encoder_config;
    }
    o.anchor_fixed = anchor_fixed;
    return o;
}

std::string plan_summary(const CheckpointPlan& p) {
    std::ostringstream s;
    const CheckpointListing& L = p.listing;
    s << (p.kind == CheckpointKind::kFullModel ? "full model" : "pretrained encoder");
    if (L.epoch >= 0) s << ", epoch " << L.epoch;
    if (L.global_step >= 0) s << ", step " << L.global_step;
    if (!L.lightning_version.empty()) s << ", Lightning " << L.lightning_version;
    if (p.kind == CheckpointKind::kFullModel)
        s << "\n  DiT: in_dim " << p.flow.in_dim << ", embed_dim " << p.flow.embed_dim
          << ", num_layers " << p.flow.num_layers << ", num_heads " << p.flow.num_heads
          << " (from the shapes); objective " << (p.anchor_free ? "anchor-free" : "anchor-fixed");
    s << "\n  PTv3: " << ptv3_config_to_json(p.ptv3) << "\n        (" << p.ptv3_origin << ")";
    if (!p.dropped.empty())
        s << "\n  not carried over: " << p.dropped.size()
          << " tensors of feature_extractor.norm / .overlap_head (unused by the flow model)";
    if (!L.foreign_globals.empty()) {
        s << "\n  foreign globals in the pickle (recorded, never run):";
        for (const auto& [g, n] : L.foreign_globals) s << " " << g;
    }
    return s.str();
}

}  // namespace rpf::cli
