// `rpf ckpt inspect IN [--json] [--encoder-config FILE.json]`: what a checkpoint holds without
// converting it: for a PyTorch file (official .ckpt) the container, the top-level entries,
// epoch and step, every state_dict tensor (name, dtype, shape), the configs a conversion would
// infer (or why it cannot), and the foreign globals of its pickle (recorded, never run); for a
// safetensors file its tensors and metadata.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/error.hpp"
#include "model/io/convert.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

std::string dims_text(const std::vector<int64_t>& s) {
    std::string out = "[";
    for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
    return out + "]";
}

int64_t numel_of(const std::vector<int64_t>& s) {
    int64_t n = 1;
    for (int64_t d : s) n *= d;
    return n;
}

int inspect_safetensors(const std::string& in, bool as_json) {
    SafeTensors st = read_safetensors(in);
    int64_t params = 0;
    nlohmann::json j = {{"file", in}, {"format", "safetensors"}};
    nlohmann::json tensors = nlohmann::json::array();
    for (const auto& [name, t] : st.tensors) {
        params += numel_of(t.shape);
        tensors.push_back({{"name", name}, {"dtype", t.dtype}, {"shape", t.shape}});
    }
    j["tensors"] = tensors;
    j["elements"] = params;
    j["metadata"] = st.metadata;
    if (as_json) {
        std::printf("%s\n",
                    j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace).c_str());
        return 0;
    }
    std::printf("%s: safetensors, %zu tensors, %lld elements\n", in.c_str(), st.tensors.size(),
                (long long)params);
    for (const auto& [k, v] : st.metadata) std::printf("  metadata %s: %s\n", k.c_str(), v.c_str());
    for (const auto& [name, t] : st.tensors)
        std::printf("  %-64s %-4s %s\n", name.c_str(), t.dtype.c_str(), dims_text(t.shape).c_str());
    return 0;
}

int cmd_ckpt(int argc, char** argv) {
    CLI::App app{"Checkpoint tools"};
    app.require_subcommand(1);
    auto* ins = app.add_subcommand("inspect", "what a checkpoint holds (nothing in it is run)");
    std::string in, encoder_config;
    bool as_json = false;
    ins->add_option("input", in, "a PyTorch .ckpt/.pt or a safetensors file")->required();
    ins->add_flag("--json", as_json, "one JSON object");
    ins->add_option("--encoder-config", encoder_config,
                    "PTv3 constructor arguments, as for rpf convert");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;

    io::ByteSource src = io::ByteSource::open_file(in);
    if (io::sniff_torch_format(src) == io::TorchFormat::kUnknown)
        return inspect_safetensors(in, as_json);
    const uint64_t bytes = src.size();
    io::TorchFile f(std::move(src));
    const CheckpointListing L = list_checkpoint(f);
    std::string plan_error;
    CheckpointPlan p;
    try {
        p = plan_conversion(f, convert_options(encoder_config, false));
    } catch (const Error& e) {
        plan_error = e.what();
    }
    const bool zip = f.format() == io::TorchFormat::kZip;
    int64_t params = 0;
    for (const auto& [name, t] : L.state) params += t->numel();

    if (as_json) {
        nlohmann::json j = {
            {"file", in}, {"format", zip ? "torch zip" : "torch legacy"}, {"bytes", bytes}};
        if (zip) j["archive"] = f.archive_name(), j["records"] = f.records().size();
        if (f.version() >= 0) j["version"] = f.version();
        nlohmann::json e = nlohmann::json::object();
        for (const auto& [k, d] : L.entries) e[k] = d;
        j["entries"] = e;
        if (L.epoch >= 0) j["epoch"] = L.epoch;
        if (L.global_step >= 0) j["global_step"] = L.global_step;
        if (!L.lightning_version.empty()) j["pytorch-lightning_version"] = L.lightning_version;
        nlohmann::json sd = nlohmann::json::array();
        for (const auto& [name, t] : L.state)
            sd.push_back({{"name", name},
                          {"dtype", t->dtype.empty() ? t->torch_dtype : t->dtype},
                          {"shape", t->shape}});
        j["state_dict"] = sd;
        j["elements"] = params;
        j["foreign_globals"] = L.foreign_globals;
        if (plan_error.empty()) {
            j["kind"] = p.kind == CheckpointKind::kFullModel ? "full model" : "pretrained encoder";
            if (p.kind == CheckpointKind::kFullModel)
                j["flow_config"] = nlohmann::json::parse(flow_config_json(p.flow));
            j["ptv3_config"] = nlohmann::json::parse(ptv3_config_to_json(p.ptv3));
            j["ptv3_config_origin"] = p.ptv3_origin;
            j["dropped"] = p.dropped;
        } else {
            j["convert_error"] = plan_error;
        }
        std::printf("%s\n",
                    j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace).c_str());
        return 0;
    }
    std::printf("%s: PyTorch checkpoint (%s", in.c_str(), zip ? "ZIP" : "legacy format");
    if (zip)
        std::printf(", folder '%s', %zu records", f.archive_name().c_str(), f.records().size());
    if (f.version() >= 0) std::printf(", version %lld", (long long)f.version());
    std::printf(", %llu bytes)\nentries:\n", (unsigned long long)bytes);
    for (const auto& [k, d] : L.entries) std::printf("  %-28s %s\n", k.c_str(), d.c_str());
    std::printf("state_dict%s: %zu tensors, %lld elements\n",
                L.bare_state_dict ? " (the root)" : "", L.state.size(), (long long)params);
    for (const auto& [name, t] : L.state)
        std::printf("  %-64s %-4s %s\n", name.c_str(),
                    (t->dtype.empty() ? t->torch_dtype : t->dtype).c_str(),
                    dims_text(t->shape).c_str());
    if (plan_error.empty()) std::printf("converts as: %s\n", plan_summary(p).c_str());
    else std::printf("does not convert: %s\n", plan_error.c_str());
    if (L.foreign_globals.empty()) {
        std::printf("foreign globals: none\n");
    } else {
        std::printf("foreign globals (recorded, never run):\n");
        for (const auto& [g, n] : L.foreign_globals) std::printf("  %s (%zu)\n", g.c_str(), n);
    }
    return 0;
}

}  // namespace

RPF_COMMAND("ckpt", "checkpoint tools (inspect)", cmd_ckpt);
