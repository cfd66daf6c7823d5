// `rpf overlap --ckpt C parts... --out DIR`: predicted overlap probability per point of a user's
// part files (loaded and normalised as `rpf assemble` does), written as coloured PLY per part
// plus DIR/overlap.json (model/pretrainer.hpp).
#include <CLI/CLI.hpp>
#include <cstdio>

#include "host/cli/command.hpp"
#include "model/pretrainer.hpp"

using namespace rpf;

namespace {

int cmd_overlap(int argc, char** argv) {
    CLI::App app{"Predict per-point overlap on part files with a pretrained encoder + overlap head"};
    std::vector<std::string> parts;
    std::string ckpt, out;
    OverlapFilesOptions o;
    int device = -1;
    app.add_option("parts", parts, "part files (.ply .obj .stl .off) or one folder of them")->required();
    app.add_option("--ckpt", ckpt, "rpf pretrain output (DIR/encoder.safetensors, best or last)")->required();
    app.add_option("--out", out, "output folder")->required();
    app.add_option("--num-points", o.num_points, "points sampled over all parts (default: the checkpoint's)");
    app.add_option("--seed", o.seed, "seed of the surface sampling")->capture_default_str();
    app.add_option("--device", device, "OpenCL device index");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    Device dev(device);
    auto res = predict_overlap_files(dev, ckpt, parts, out, o);
    for (const auto& p : res)
        std::printf("%-40s %6lld points  mean p %.3f  p > 0.5: %5.1f%%  -> %s\n", p.file.c_str(),
                    (long long)p.points, p.mean_probability, 100.0 * p.fraction_above_half, p.ply.c_str());
    std::printf("wrote %s/overlap.json\n", out.c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("overlap", "predicted overlap on part files: coloured PLY per part + overlap.json", cmd_overlap);
