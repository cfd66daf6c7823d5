// `rpf export`: a checkpoint's weights without optimizer state (optionally f16) for shipping.
// A checkpoint of a run with an EMA of the weights ships the averages under the weights' names
// (the "ema.*" tensors replace what they average), unless --raw-weights.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <map>
#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"

#include "host/safetensors.hpp"
#include "model/io/convert.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

// ------------------------------------------------------------------ rpf export
int cmd_export(int argc, char** argv) {
    CLI::App app{"Write the weights of a checkpoint without optimizer state (for shipping)"};
    std::string in, out, dtype = "f32", task;
    bool raw_weights = false;
    app.add_option("--ckpt", in, "training checkpoint (e.g. DIR/best.safetensors)")->required();
    app.add_option("--out", out, "weights file to write")->required();
    app.add_option("--dtype", dtype, "f32 | f16 (half the size; loads back as float)")
        ->capture_default_str();
    app.add_flag("--raw-weights", raw_weights,
                 "ship the trained weights, not their EMA (when the checkpoint has one)");
    app.add_option("--task", task,
                   "assembly | registration: what the model is for (__metadata__ \"task\"; "
                   "rpf register and rpf assemble refuse a model of the other task)")
        ->check(CLI::IsMember({"assembly", "registration"}));
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    RPF_CHECK(dtype == "f32" || dtype == "f16", "export: --dtype must be f32 or f16, got ", dtype);
    SafeTensors st = read_checkpoint_file(in);  // a torch .ckpt is converted in memory
    std::map<std::string, StTensor> keep;
    size_t averaged = 0;
    for (auto& [name_in, t] : st.tensors) {
        if (name_in.rfind("optimizer.", 0) == 0) continue;
        std::string name = name_in;
        if (name.rfind("ema.", 0) == 0) {  // the average of the tensor named after the prefix
            if (raw_weights) continue;
            name = name.substr(4);
            ++averaged;
        } else if (!raw_weights && st.tensors.count("ema." + name)) {
            continue;  // replaced by its average
        }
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
    std::printf("wrote %s: %zu tensors (%s%s)\n", out.c_str(), keep.size(), dtype.c_str(),
                averaged
                    ? (", " + std::to_string(averaged) + " of them the EMA of the weights").c_str()
                    : "");
    return 0;
}

}  // namespace

RPF_COMMAND("export", "write a checkpoint's weights without optimizer state", cmd_export);
