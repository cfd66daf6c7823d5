// `rpf overlap --ckpt C parts... --out DIR`: predicted overlap probability per point of a user's
// part files (loaded and normalised as `rpf assemble` does), written as coloured PLY per part
// plus DIR/overlap.json; `rpf overlap --ckpt C --data ROOT`: accuracy, precision, recall and F1
// of the checkpoint on a dataset split (model/train/pretrainer.hpp).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "host/cli/command.hpp"
#include "host/strings.hpp"
#include "model/train/pretrainer.hpp"

using namespace rpf;

namespace {

int evaluate(Device& dev, const std::string& ckpt, const std::string& root,
             const std::string& datasets, const std::string& split, size_t limit, int batch,
             int num_points, const std::string& tau, uint64_t seed, bool deterministic) {
    SafeTensors st;
    auto m = load_overlap_model(dev, ckpt, &st);
    m->set_deterministic(deterministic);
    nlohmann::json ts;
    if (auto it = st.metadata.find("train_state"); it != st.metadata.end())
        ts = nlohmann::json::parse(it->second);
    if (num_points <= 0) num_points = ts.value("num_points", data::kNumPoints);
    // Labels as the checkpoint was trained on them unless --overlap-tau says otherwise.
    const std::string tau_used = !tau.empty() ? tau : ts.value("overlap_tau", "normalized");
    const data::OverlapTau tau_kind = parse_overlap_tau(tau_used);
    data::DatasetOptions dopt;
    dopt.split = split;
    auto ds = data::open_data_root(root, split_list(datasets), dopt);
    RPF_CHECK(!ds.empty(), root, ": no dataset found for split '", split, "'");
    data::LoaderOptions lo;
    lo.batch_size = batch;
    lo.seed = seed;
    lo.keep_samples = false;
    lo.limit_per_dataset = limit;
    lo.pipeline.num_points = num_points;
    lo.pipeline.compute_overlap = true;
    lo.pipeline.overlap_tau = tau_kind;
    data::DataLoader loader(ds, lo);
    OverlapEval r = evaluate_overlap(*m, loader, 0, true);
    nlohmann::json j = overlap_eval_json(r);
    j["checkpoint"] = ckpt;
    j["split"] = split;
    j["num_points"] = num_points;
    j["overlap_tau"] = tau_used;
    std::printf("%s\n", j.dump().c_str());
    return 0;
}

int cmd_overlap(int argc, char** argv) {
    CLI::App app{
        "Predict per-point overlap on part files with a pretrained encoder + overlap head, "
        "or evaluate it on a dataset split (--data)"};
    std::vector<std::string> parts;
    std::string ckpt, out, data_root, datasets, split = "val", tau;
    OverlapFilesOptions o;
    size_t limit = 0;
    int batch = 4, device = -1;
    app.add_option("parts", parts, "part files (.ply .obj .stl .off) or one folder of them");
    app.add_option("--ckpt", ckpt, "rpf pretrain output (DIR/encoder.safetensors, best or last)")
        ->required();
    app.add_option("--out", out, "output folder (with part files)");
    app.add_option("--num-points", o.num_points, "points per object (default: the checkpoint's)");
    app.add_option("--seed", o.seed, "seed of the surface sampling and the PTv3 order shuffle")
        ->capture_default_str();
    app.add_flag("--deterministic", o.deterministic,
                 "PTv3: the four serialization orders in their listed order at every stage (no "
                 "shuffle), for inference that does not depend on the seed");
    app.add_option("--data", data_root, "evaluate on this data root instead of part files");
    app.add_option("--datasets", datasets,
                   "with --data: comma-separated dataset names (default: all)");
    app.add_option("--split", split, "with --data: train | val")->capture_default_str();
    app.add_option("--limit", limit, "with --data: the first N objects of each dataset (0: all)");
    app.add_option("--batch", batch, "with --data: objects per batch")->capture_default_str();
    app.add_option("--overlap-tau", tau,
                   "with --data: official | normalized (default: the checkpoint's, else "
                   "normalized)");
    app.add_option("--device", device, "OpenCL device index");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    if (!data_root.empty()) {
        RPF_CHECK(parts.empty(), "overlap: give part files or --data, not both");
        Device dev(device);
        return evaluate(dev, ckpt, data_root, datasets, split, limit, batch, o.num_points, tau,
                        o.seed, o.deterministic);
    }
    RPF_CHECK(!parts.empty(), "overlap: no part files given (or use --data ROOT to evaluate)");
    RPF_CHECK(!out.empty(), "overlap: --out is required with part files");
    Device dev(device);
    auto res = predict_overlap_files(dev, ckpt, parts, out, o);
    for (const auto& p : res)
        std::printf("%-40s %6lld points  mean p %.3f  p > 0.5: %5.1f%%  -> %s\n", p.file.c_str(),
                    (long long)p.points, p.mean_probability, 100.0 * p.fraction_above_half,
                    p.ply.c_str());
    std::printf("wrote %s/overlap.json\n", out.c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("overlap",
            "predicted overlap on part files (coloured PLY + overlap.json), or metrics on a split",
            cmd_overlap);
