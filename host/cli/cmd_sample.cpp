// `rpf sample`: sample poses on a dataset split and print the metrics.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/strings.hpp"

#include "datasets/loader.hpp"
#include "model/train/trainer.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

// ------------------------------------------------------------------ rpf sample
int cmd_sample(int argc, char** argv) {
    CLI::App app{"Sample poses on a dataset and print the metrics"};
    std::string ckpt, data, split = "val", datasets, integrator = "euler", on_bad = "fail";
    int steps = 50, generations = 1, batch = 4, device = -1, num_points = 0;
    size_t limit = 0;
    uint64_t seed = 0;
    bool json = false, official = false, deterministic = false, raw_weights = false;
    app.add_option("--ckpt", ckpt, "checkpoint (default: the shipped cylinders-small weights)");
    app.add_option("--data", data, "data root")->required();
    app.add_option("--split", split, "train | val")->capture_default_str();
    app.add_option("--datasets", datasets, "comma-separated dataset names (default: all)");
    app.add_option("--steps", steps, "ODE steps, in [1, 10000] (official config: 50)")
        ->capture_default_str();
    app.add_option("--integrator", integrator, "euler | rk2 | rk4")->capture_default_str();
    app.add_option("--generations", generations,
                   "K generations per object, in [1, 100] (best-of-K reported too)")
        ->capture_default_str();
    app.add_option("--batch-size", batch, "objects per batch, in [1, 4096]")->capture_default_str();
    app.add_option("--num-points", num_points,
                   "points per object (default: the checkpoint's training value)");
    app.add_option("--limit", limit, "evaluate the first N objects only");
    app.add_option("--seed", seed, "seed of the noise")->capture_default_str();
    app.add_flag("--deterministic", deterministic, kDeterministicHelp);
    app.add_flag("--raw-weights", raw_weights,
                 "sample from the trained weights even when the checkpoint holds their EMA "
                 "(default: the EMA)");
    app.add_option("--on-bad-object", on_bad, "skip | fail")->capture_default_str();
    app.add_flag("--json", json, "print one JSON object");
    app.add_flag("--official-metrics", official,
                 "reproduce the official evaluator's quirks (see model/eval/metrics.hpp)");
    app.add_option("--device", device, "OpenCL device index");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    RPF_CHECK(steps >= 1 && steps <= 10000, "--steps must be in [1, 10000], got ", steps);
    RPF_CHECK(generations >= 1 && generations <= 100, "--generations must be in [1, 100], got ",
              generations);
    RPF_CHECK(batch >= 1 && batch <= 4096, "--batch-size must be in [1, 4096], got ", batch);
    RPF_CHECK(num_points == 0 || (num_points >= 8 && num_points <= 1000000),
              "--num-points must be in [8, 1000000] (or 0: the checkpoint's), got ", num_points);
    const Integrator integ = parse_integrator(integrator);
    if (ckpt.empty()) ckpt = default_checkpoint();
    Device dev(device);
    int n = num_points;
    auto m = load_model_for_inference(dev, ckpt, n, deterministic, seed, raw_weights);
    data::DatasetOptions dopt;
    dopt.split = split;
    dopt.on_bad = data::parse_on_bad(on_bad);
    auto ds = data::open_data_root(data, split_list(datasets), dopt);
    RPF_CHECK(!ds.empty(), data, ": no dataset found for split '", split, "'");
    data::LoaderOptions lo;
    lo.batch_size = batch;
    lo.seed = seed;
    lo.num_workers = 1;
    lo.keep_samples = false;
    lo.pipeline.num_points = n;
    lo.pipeline.train = false;
    lo.pipeline.anchor_free = m->objective.anchor_free;
    data::DataLoader loader(ds, lo);
    SamplerConfig sc;
    sc.integrator = integ;
    sc.steps = steps;
    sc.generations = generations;
    sc.seed = seed;
    MetricsConfig mc;
    mc.official = official;
    mc.anchor_free = m->objective.anchor_free;
    EvalResult r = evaluate_flow(*m->rf, m->objective, loader, sc, mc, limit, true);
    if (json) {
        nlohmann::json j = {
            {"part_accuracy", r.mean.part_accuracy},
            {"rotation_error_deg", r.mean.rotation_error_deg},
            {"translation_error", r.mean.translation_error},
            {"object_chamfer", r.mean.object_chamfer},
            {"recall_5deg", r.mean.rotation_recall.empty() ? 0.0 : r.mean.rotation_recall[0]},
            {"recall_1cm", r.mean.translation_recall.empty() ? 0.0 : r.mean.translation_recall[0]},
            {"objects", r.objects},
            {"generations", generations},
            {"steps", steps},
            {"integrator", integrator},
            {"official_metrics", official},
            {"seconds", r.seconds}};
        if (generations > 1) {
            nlohmann::json b;
            for (auto& [k, v] : metric_fields(r.best_of_n, mc)) b[k] = v;
            j["best_of_n"] = b;
        }
        nlohmann::json all;
        for (auto& [k, v] : metric_fields(r.mean, mc)) all[k] = v;
        j["all_metrics"] = all;
        std::printf("%s\n", j.dump().c_str());
    } else {
        std::printf("objects %d, generations %d, %s %d steps, %.1f s\n", r.objects, generations,
                    integrator.c_str(), steps, r.seconds);
        for (auto& [k, v] : metric_fields(r.mean, mc)) std::printf("  %-28s %.6g\n", k.c_str(), v);
        if (generations > 1) {
            std::printf("best of %d:\n", generations);
            for (auto& [k, v] : metric_fields(r.best_of_n, mc))
                std::printf("  %-28s %.6g\n", k.c_str(), v);
        }
    }
    return 0;
}

}  // namespace

RPF_COMMAND("sample", "sample poses on a dataset and print metrics", cmd_sample);
