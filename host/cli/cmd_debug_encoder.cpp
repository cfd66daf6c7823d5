// `rpf debug encoder-forward`: one PTv3 encoder forward pass on a batch given as tensors
// (pointclouds, pointclouds_normals, points_per_part), writing `features` (B, N, C0) in the
// original point order, so that any reference implementation can be compared with ours.
// Reached through `rpf debug` (host/cli/cmd_flow.cpp dispatches the sub-command here).
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>

#include "host/safetensors.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/encoder/ptv3/inputs.hpp"
#include "model/io/convert.hpp"

namespace rpf::cli {

int cmd_debug_encoder_forward(int argc, char** argv) {
    CLI::App app{"One PTv3 encoder forward pass on a batch given as tensors",
                 "rpf debug encoder-forward"};
    std::string weights, batch, out;
    bool no_shuffle = false, train = false;
    uint64_t seed = 0;
    int device = -1;
    app.add_option("--weights", weights,
                   "encoder weights (official names, optional 'encoder.' or "
                   "'feature_extractor.encoder.' prefix; config in __metadata__)")
        ->required();
    app.add_option("--batch", batch,
                   "batch: pointclouds (B,N,3), pointclouds_normals (B,N,3), "
                   "points_per_part (B,P) int64")
        ->required();
    app.add_option("--out", out, "output safetensors with `features` (B, N, C0)")->required();
    app.add_flag("--no-shuffle", no_shuffle,
                 "orders in their listed order at every stage and no DropPath");
    app.add_flag("--train", train, "BatchNorm batch statistics (and DropPath unless --no-shuffle)");
    app.add_option("--seed", seed, "seed of the order shuffles and DropPath")
        ->capture_default_str();
    app.add_option("--device", device, "OpenCL device index");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    Device dev(device);
    SafeTensors w = read_checkpoint_file(weights), b = read_safetensors(batch);
    Ptv3Config cfg = ptv3_config_from_file(w);
    ag::ParamStore ps;
    Ptv3Encoder enc(dev, ps, cfg, "", seed);
    enc.load_weights(w);
    enc.set_deterministic(no_shuffle);
    enc.set_training(train);
    enc.set_seed(seed);
    EncoderInputs in = encoder_inputs_from_batch(dev, b);
    ag::Tape tape;
    tape.enabled = false;
    auto t0 = std::chrono::steady_clock::now();
    ag::Var f;
    try {
        f = enc.encode(tape, in);
    } catch (const Error& e) {
        throw Error(batch + ": " + e.what());
    }
    std::vector<float> host = f->value.to_host();
    double ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    const int64_t C = enc.out_dim();
    write_safetensors(
        out, {{"features", st_from_f32({in.batch, in.points, C}, host)}},
        {{"config", ptv3_config_to_json(cfg)},
         {"generator", "rpf debug encoder-forward"},
         {"mode", std::string(train ? "train" : "eval") +
                      (no_shuffle ? ", no-shuffle" : ", shuffle seed " + std::to_string(seed))}});
    std::printf("wrote %s: features (%lld, %lld, %lld) in %.1f ms (%s BatchNorm%s)\n", out.c_str(),
                (long long)in.batch, (long long)in.points, (long long)C, ms,
                train ? "train" : "eval", no_shuffle ? ", no shuffle" : "");
    return 0;
}

}  // namespace rpf::cli
