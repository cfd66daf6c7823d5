// `rpf pretrain`: overlap-aware encoder pretraining (model/train/pretrainer.hpp) with the official
// optimizer and schedule, resumable checkpoints in DIR, and DIR/encoder.safetensors for
// `rpf train --encoder-ckpt`.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "host/cli/command.hpp"
#include "host/strings.hpp"
#include "model/train/pretrainer.hpp"

using namespace rpf;

namespace {

int cmd_pretrain(int argc, char** argv) {
    CLI::App app{"Pretrain an encoder on per-point overlap labels (BCE), as RPF_base_pretrain"};
    PretrainOptions o;
    std::string datasets;
    int device = -1;
    bool no_resume = false, quiet = false;
    app.add_option("--data", o.data_root, "data root (HDF5 files and/or PLY dataset folders)")
        ->required();
    app.add_option("--datasets", datasets, "comma-separated dataset names (default: all)");
    app.add_option("--out", o.out_dir, "output folder (last/best/encoder.safetensors, log.jsonl)")
        ->required();
    app.add_option("--encoder", o.encoder.kind, "mlp | ptv3")->capture_default_str();
    app.add_option("--preset", o.encoder.preset,
                   "ptv3: official | small; mlp: official | small | tiny (feature width of that "
                   "flow preset)")
        ->capture_default_str();
    app.add_option("--mlp-hidden", o.encoder.mlp_hidden, "MLP encoder width")
        ->capture_default_str();
    app.add_option("--steps", o.steps, "optimizer steps")->capture_default_str();
    app.add_option("--batch", o.batch_size, "objects per step")->capture_default_str();
    app.add_option("--points", o.num_points,
                   "points per object (default: the preset's; official 5000)");
    app.add_option("--lr", o.lr, "AdamW learning rate (official 1e-4)")->capture_default_str();
    app.add_option("--weight-decay", o.weight_decay, "AdamW weight decay (official 1e-5)")
        ->capture_default_str();
    app.add_option("--restart-period", o.restart_period,
                   "cosine warm-restart period T_0 in steps (default steps/6: official T_0 100 of "
                   "600 epochs)");
    app.add_option("--clip", o.clip, "gradient-norm clipping (official 1.0)")
        ->capture_default_str();
    app.add_option("--seed", o.seed, "seed of every random draw")->capture_default_str();
    app.add_option("--workers", o.workers, "data loader threads")->capture_default_str();
    app.add_option("--val-every", o.val_every, "validate every N steps (0: at the end only)")
        ->capture_default_str();
    app.add_option("--val-limit", o.val_limit,
                   "validation objects per dataset (0: the whole split)")
        ->capture_default_str();
    app.add_option("--ckpt-every", o.ckpt_every, "write DIR/last.safetensors every N steps")
        ->capture_default_str();
    app.add_option("--log-every", o.log_every, "training log line every N steps")
        ->capture_default_str();
    app.add_option("--overlap-tau", o.overlap_tau, "official | normalized (see datasets/README.md)")
        ->capture_default_str();
    app.add_option("--bn-recalibrate", o.bn_recalibrate,
                   "recompute the BatchNorm running statistics over N training batches before "
                   "each validation and at the end (0: off, the official behaviour; short runs "
                   "need it, see model/README.md)")
        ->capture_default_str();
    app.add_option("--on-bad-object", o.on_bad, "skip | fail")->capture_default_str();
    app.add_flag("--resume", o.require_resume,
                 "continue DIR/last.safetensors (fail if it is missing); "
                 "without either flag an existing one is continued too");
    app.add_flag("--no-resume", no_resume, "ignore an existing DIR/last.safetensors");
    app.add_flag("--quiet", quiet, "no progress bar");
    app.add_option("--device", device, "OpenCL device index (see rpf devices)");
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    RPF_CHECK(!(no_resume && o.require_resume),
              "pretrain: --resume and --no-resume exclude each other");
    o.datasets = split_list(datasets);
    o.resume = !no_resume;
    o.progress = !quiet;
    Device dev(device);
    PretrainSummary s = pretrain_encoder(dev, o);
    nlohmann::json j = {{"steps", s.steps_done},
                        {"loss", s.final_loss},
                        {"seconds", s.seconds},
                        {"encoder", s.encoder_path},
                        {"best_val_f1", s.best_val_f1}};
    if (s.last_val.objects > 0) j["val"] = overlap_eval_json(s.last_val);
    std::printf("%s\n", j.dump().c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("pretrain", "pretrain an encoder on overlap labels (resumable)", cmd_pretrain);
