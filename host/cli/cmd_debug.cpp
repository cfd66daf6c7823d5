// `rpf debug`: entry points that compare rpf-cl with any reference (flow-forward and
// model-forward here; encoder-forward in cmd_debug_encoder.cpp).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include <cmath>
#include <cstdio>

#include "host/safetensors.hpp"
#include "model/flow/flow_model.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"
#include "model/io/bundle.hpp"
#include "model/io/checkpoint.hpp"
#include "model/io/convert.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace rpf::cli {
int cmd_debug_encoder_forward(int argc, char** argv);  // host/cli/cmd_debug_encoder.cpp
}

namespace {

// A (rows, cols) float tensor of the batch, checked for size and finiteness.
Tensor batch_tensor(Device& dev, const SafeTensors& b, const std::string& batch, const char* name,
                    int64_t rows, int64_t cols) {
    auto v = b.get_f32(name);
    RPF_CHECK(static_cast<int64_t>(v.size()) == rows * cols, batch, ": ", name, " must have ",
              rows * cols, " values, has ", v.size());
    for (float x : v) RPF_CHECK(std::isfinite(x), batch, ": ", name, " holds NaN or Inf");
    return Tensor::from_host(dev, {rows, cols}, v);
}

// The flow model's inputs from a batch given as tensors: pointclouds, pointclouds_normals,
// x_t (B, N, 3), timesteps, scales (B), anchor_indices (B, N), points_per_part (B, P); the
// features are left to the caller.
FlowInputs flow_inputs_from_batch(Device& dev, const SafeTensors& b, const std::string& batch) {
    const StTensor& xt = b.get("x_t");
    RPF_CHECK(xt.shape.size() == 3 && xt.shape[2] == 3, batch, ": x_t must be (B, N, 3), got ", shape_str(xt.shape));
    const int64_t B = xt.shape[0], N = xt.shape[1], T = B * N;
    const StTensor& pppt = b.get("points_per_part");
    RPF_CHECK(pppt.shape.size() == 2 && pppt.shape[0] == B, batch, ": points_per_part must be (B, P)");
    auto ppp = b.get_i64("points_per_part");
    auto anchor = b.get_bool("anchor_indices");
    RPF_CHECK(static_cast<int64_t>(anchor.size()) == T, batch, ": anchor_indices must be (B, N)");
    const int64_t P = pppt.shape[1];
    FlowLayout L;
    L.batch = B, L.points = N;
    for (int64_t i = 0; i < B; ++i) {
        std::vector<int64_t> counts;
        std::vector<int> anc;
        int64_t start = 0;
        for (int64_t p = 0; p < P; ++p) {
            int64_t c = ppp[i * P + p];
            if (c == 0) continue;
            RPF_CHECK(c > 0 && start + c <= N, batch, ": object ", i, " points_per_part exceeds N=", N);
            counts.push_back(c);
            anc.push_back(anchor[i * N + start] ? 1 : 0);
            start += c;
        }
        RPF_CHECK(counts.size() >= 2, batch, ": object ", i, " has fewer than 2 parts");
        L.points_per_part.push_back(counts);
        L.anchor_parts.push_back(anc);
    }
    FlowInputs in;
    make_flow_layout_tensors(dev, L, in);
    in.cond_coords = batch_tensor(dev, b, batch, "pointclouds", T, 3);
    in.cond_normals = batch_tensor(dev, b, batch, "pointclouds_normals", T, 3);
    in.x_t = batch_tensor(dev, b, batch, "x_t", T, 3);
    in.timesteps = batch_tensor(dev, b, batch, "timesteps", B, 1).view({B});
    in.scales = batch_tensor(dev, b, batch, "scales", B, 1).view({B});
    return in;
}

// ------------------------------------------------------------------ rpf debug
int cmd_debug(int argc, char** argv) {
    if (argc >= 2 && std::string(argv[1]) == "encoder-forward")
        return rpf::cli::cmd_debug_encoder_forward(argc - 1, argv + 1);
    CLI::App app{"Debug entry points that compare rpf-cl with any reference"};
    app.require_subcommand(1);
    // Listed for --help only: dispatched above to host/cli/cmd_debug_encoder.cpp.
    app.add_subcommand("encoder-forward", "one PTv3 encoder forward pass on a batch given as tensors "
                                          "(rpf debug encoder-forward --help)");
    auto* ff = app.add_subcommand("flow-forward", "one DiT forward pass on a batch given as tensors");
    std::string weights, batch, out, encoder_config;
    int device = -1;
    ff->add_option("--weights", weights, "DiT weights (official names; config in __metadata__ or inferred; a .ckpt is converted)")->required();
    ff->add_option("--batch", batch, "batch: features, pointclouds, pointclouds_normals, x_t, timesteps, scales, anchor_indices, points_per_part")->required();
    ff->add_option("--out", out, "output safetensors with `velocity` (B, N, 3)")->required();
    ff->add_option("--device", device, "OpenCL device index");
    auto* mf = app.add_subcommand("model-forward",
                                  "the whole model on a batch given as tensors: the encoder in eval "
                                  "mode with its serialization orders as listed (no shuffle), then "
                                  "the DiT on its features");
    mf->add_option("--ckpt", weights, "model: an rpf-cl model file or an official .ckpt")->required();
    mf->add_option("--batch", batch, "batch: pointclouds, pointclouds_normals, points_per_part, x_t, timesteps, scales, anchor_indices")->required();
    mf->add_option("--out", out, "output safetensors with `features` (B, N, C) and `velocity` (B, N, 3)")->required();
    mf->add_option("--encoder-config", encoder_config, "PTv3 constructor arguments for a .ckpt (as rpf convert)");
    mf->add_option("--device", device, "OpenCL device index");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    Device dev(device);
    SafeTensors b = read_safetensors(batch);
    ag::Tape tape;
    tape.enabled = false;
    if (mf->parsed()) {
        auto m = load_model_from(dev, read_checkpoint_file(weights, convert_options(encoder_config, false)));
        PointEncoder& enc = m->rf->mutable_encoder();
        enc.set_training(false);
        if (auto* p = dynamic_cast<Ptv3Encoder*>(&enc)) p->set_deterministic(true);
        FlowInputs in = flow_inputs_from_batch(dev, b, batch);
        const int64_t B = in.batch, N = in.points;
        EncoderInputs ein = encoder_inputs_from_batch(dev, b);
        RPF_CHECK(ein.batch == B && ein.points == N, batch, ": pointclouds is (", ein.batch, ", ",
                  ein.points, ", 3), x_t (", B, ", ", N, ", 3)");
        ag::Var f;
        try {
            f = enc.encode(tape, ein);
        } catch (const Error& e) {
            throw Error(batch + ": " + e.what());
        }
        in.features = f;
        ag::Var v = m->rf->flow().forward(tape, in);
        const int64_t C = enc.out_dim();
        write_safetensors(out, {{"features", st_from_f32({B, N, C}, f->value.to_host())},
                                {"velocity", st_from_f32({B, N, 3}, v->value.to_host())}},
                          {{"config", flow_config_json(m->cfg)}, {"encoder", m->encoder_json},
                           {"generator", "rpf debug model-forward"},
                           {"mode", "encoder eval, orders as listed (no shuffle)"}});
        std::printf("wrote %s: features (%lld, %lld, %lld), velocity (%lld, %lld, 3)\n", out.c_str(),
                    (long long)B, (long long)N, (long long)C, (long long)B, (long long)N);
        return 0;
    }
    SafeTensors w = read_checkpoint_file(weights);
    FlowConfig cfg = checkpoint_flow_config(w);
    ag::ParamStore ps;
    FlowModel model(dev, cfg, ps, 0);
    load_parameters(w, ps, /*strict=*/false);
    FlowInputs in = flow_inputs_from_batch(dev, b, batch);
    const int64_t B = in.batch, N = in.points;
    in.features = ag::constant(batch_tensor(dev, b, batch, "features", B * N, cfg.in_dim));
    ag::Var v = model.forward(tape, in);
    write_safetensors(out, {{"velocity", st_from_f32({B, N, 3}, v->value.to_host())}},
                      {{"config", flow_config_json(cfg)}, {"generator", "rpf debug flow-forward"}});
    std::printf("wrote %s: velocity (%lld, %lld, 3)\n", out.c_str(), (long long)B, (long long)N);
    return 0;
}

}  // namespace

RPF_COMMAND("debug", "debug entry points (flow-forward, encoder-forward, model-forward)", cmd_debug);
