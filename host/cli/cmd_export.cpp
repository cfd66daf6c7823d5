// `rpf export`: a checkpoint's weights without optimizer state (optionally f16) for shipping.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include <cstdio>
#include <map>

#include "host/safetensors.hpp"
#include "model/io/convert.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

// ------------------------------------------------------------------ rpf export
int cmd_export(int argc, char** argv) {
    CLI::App app{"Write the weights of a checkpoint without optimizer state (for shipping)"};
    std::string in, out, dtype = "f32", task;
    app.add_option("--ckpt", in, "training checkpoint (e.g. DIR/best.safetensors)")->required();
    app.add_option("--out", out, "weights file to write")->required();
    app.add_option("--dtype", dtype, "f32 | f16 (half the size; loads back as float)")->capture_default_str();
    app.add_option("--task", task, "assembly | registration: what the model is for (__metadata__ \"task\"; "
                                   "rpf register and rpf assemble refuse a model of the other task)")
        ->check(CLI::IsMember({"assembly", "registration"}));
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    RPF_CHECK(dtype == "f32" || dtype == "f16", "export: --dtype must be f32 or f16, got ", dtype);
    SafeTensors st = read_checkpoint_file(in);  // a torch .ckpt is converted in memory
    std::map<std::string, StTensor> keep;
    for (auto& [name, t] : st.tensors) {
        if (name.rfind("optimizer.", 0) == 0) continue;
        if (dtype == "f16" && t.dtype == "F32") {
            std::vector<float> v = st_to_f32(t, in + ": " + name);
            StTensor h;
            h.dtype = "F16";
            h.shape = t.shape;
            h.data.resize(v.size() * 2);
            for (size_t i = 0; i < v.size(); ++i) {
                uint16_t bits = st_float_to_half(v[i]);
                h.data[2 * i] = static_cast<uint8_t>(bits & 0xff);
                h.data[2 * i + 1] = static_cast<uint8_t>(bits >> 8);
            }
            keep[name] = std::move(h);
        } else {
            keep[name] = t;
        }
    }
    std::map<std::string, std::string> meta;
    for (const char* k : {"config", "encoder", "objective", "format", "task"})
        if (st.metadata.count(k)) meta[k] = st.metadata.at(k);
    if (!task.empty()) meta["task"] = task;
    if (st.metadata.count("train_state")) {
        nlohmann::json ts = nlohmann::json::parse(st.metadata.at("train_state"));
        ts.erase("rng");
        meta["train_state"] = ts.dump();
    }
    write_safetensors(out, keep, meta);
    std::printf("wrote %s: %zu tensors (%s)\n", out.c_str(), keep.size(), dtype.c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("export", "write a checkpoint's weights without optimizer state", cmd_export);
