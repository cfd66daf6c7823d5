// `rpf debug`: entry points that compare rpf-cl with any reference (flow-forward and
// model-forward here; encoder-forward in cmd_debug_encoder.cpp).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"

#include "host/safetensors.hpp"
#include "model/flow/flow_model.hpp"
#include "model/io/bundle.hpp"
#include "model/io/checkpoint.hpp"
#include "model/io/convert.hpp"
#include "model/io/debug_batch.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace rpf::cli {
int cmd_debug_encoder_forward(int argc, char** argv);  // host/cli/cmd_debug_encoder.cpp
}

namespace {

// ------------------------------------------------------------------ rpf debug
int cmd_debug(int argc, char** argv) {
    if (argc >= 2 && std::string(argv[1]) == "encoder-forward")
        return rpf::cli::cmd_debug_encoder_forward(argc - 1, argv + 1);
    CLI::App app{"Debug entry points that compare rpf-cl with any reference"};
    app.require_subcommand(1);
    // Listed for --help only: dispatched above to host/cli/cmd_debug_encoder.cpp.
    app.add_subcommand("encoder-forward",
                       "one PTv3 encoder forward pass on a batch given as tensors "
                       "(rpf debug encoder-forward --help)");
    auto* ff =
        app.add_subcommand("flow-forward", "one DiT forward pass on a batch given as tensors");
    std::string weights, batch, out, encoder_config;
    int device = -1;
    ff->add_option(
          "--weights", weights,
          "DiT weights (official names; config in __metadata__ or inferred; a .ckpt is converted)")
        ->required();
    ff->add_option("--batch", batch,
                   "batch: features, pointclouds, pointclouds_normals, x_t, timesteps, scales, "
                   "anchor_indices, points_per_part")
        ->required();
    ff->add_option("--out", out, "output safetensors with `velocity` (B, N, 3)")->required();
    ff->add_option("--device", device, "OpenCL device index");
    auto* mf =
        app.add_subcommand("model-forward",
                           "the whole model on a batch given as tensors: the encoder in eval "
                           "mode with its serialization orders as listed (no shuffle), then "
                           "the DiT on its features");
    mf->add_option("--ckpt", weights, "model: an rpf-cl model file or an official .ckpt")
        ->required();
    mf->add_option("--batch", batch,
                   "batch: pointclouds, pointclouds_normals, points_per_part, x_t, timesteps, "
                   "scales, anchor_indices")
        ->required();
    mf->add_option("--out", out,
                   "output safetensors with `features` (B, N, C) and `velocity` (B, N, 3)")
        ->required();
    mf->add_option("--encoder-config", encoder_config,
                   "PTv3 constructor arguments for a .ckpt (as rpf convert)");
    mf->add_option("--device", device, "OpenCL device index");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    Device dev(device);
    SafeTensors b = read_safetensors(batch);
    if (mf->parsed()) {
        auto m = load_model_from(
            dev, read_checkpoint_file(weights, convert_options(encoder_config, false)));
        ModelForward r = model_forward(*m, b);
        const int64_t B = r.batch, N = r.points, C = m->rf->encoder().out_dim();
        write_safetensors(out,
                          {{"features", st_from_f32({B, N, C}, r.features->value.to_host())},
                           {"velocity", st_from_f32({B, N, 3}, r.velocity->value.to_host())}},
                          {{"config", flow_config_json(m->cfg)},
                           {"encoder", m->encoder_json},
                           {"generator", "rpf debug model-forward"},
                           {"mode", "encoder eval, orders as listed (no shuffle)"}});
        std::printf("wrote %s: features (%lld, %lld, %lld), velocity (%lld, %lld, 3)\n",
                    out.c_str(), (long long)B, (long long)N, (long long)C, (long long)B,
                    (long long)N);
        return 0;
    }
    SafeTensors w = read_checkpoint_file(weights);
    FlowConfig cfg = checkpoint_flow_config(w);
    ag::ParamStore ps;
    FlowModel model(dev, cfg, ps, 0);
    load_parameters(w, ps, /*strict=*/false);
    FlowInputs in = flow_inputs_from_batch(dev, b);
    const int64_t B = in.batch, N = in.points;
    auto feat = b.get_f32("features");
    RPF_CHECK(static_cast<int64_t>(feat.size()) == B * N * cfg.in_dim, batch,
              ": features must be (", B, ", ", N, ", ", cfg.in_dim, ")");
    for (float x : feat) RPF_CHECK(std::isfinite(x), batch, ": features holds NaN or Inf");
    in.features = ag::constant(Tensor::from_host(dev, {B * N, cfg.in_dim}, feat));
    ag::Tape tape;
    tape.enabled = false;
    ag::Var v = model.forward(tape, in);
    write_safetensors(out, {{"velocity", st_from_f32({B, N, 3}, v->value.to_host())}},
                      {{"config", flow_config_json(cfg)}, {"generator", "rpf debug flow-forward"}});
    std::printf("wrote %s: velocity (%lld, %lld, 3)\n", out.c_str(), (long long)B, (long long)N);
    return 0;
}

}  // namespace

RPF_COMMAND("debug", "debug entry points (flow-forward, encoder-forward, model-forward)",
            cmd_debug);
