// `rpf train`: flow-model training on datasets in the official layouts (model/train/trainer.hpp).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/strings.hpp"
#include <cstdio>
#include <fstream>
#include <iterator>

#include "model/train/trainer.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

// ------------------------------------------------------------------ rpf train
int cmd_train(int argc, char** argv) {
    CLI::App app{"Train the flow model (rectified flow) on datasets in the official layouts"};
    TrainOptions o;
    int device = -1;
    std::string datasets, milestones, encoder_config;
    bool anchor_fixed = false, no_resume = false;
    app.add_option("--data", o.data_root, "data root (HDF5 files and/or PLY dataset folders)")->required();
    app.add_option("--datasets", datasets, "comma-separated dataset names (default: all)");
    app.add_option("--out", o.out_dir, "output folder (checkpoints, log.jsonl)")->required();
    app.add_option("--preset", o.preset, "official | small | tiny")->capture_default_str();
    app.add_option("--steps", o.steps, "training steps")->capture_default_str();
    app.add_option("--batch-size", o.batch_size, "objects per step")->capture_default_str();
    app.add_option("--num-points", o.num_points, "points per object (default: the preset's)");
    app.add_option("--lr", o.lr, "AdamW learning rate")->capture_default_str();
    app.add_option("--milestones", milestones, "LR milestones in steps, comma-separated (default 50,60,70,80,90 % of --steps)");
    app.add_option("--clip", o.clip, "gradient-norm clipping")->capture_default_str();
    app.add_option("--seed", o.seed, "seed of every random draw")->capture_default_str();
    app.add_option("--workers", o.workers, "data loader threads")->capture_default_str();
    app.add_option("--encoder", o.encoder,
                   "mlp | ptv3: the point encoder, trained jointly from random weights (default: "
                   "mlp, or the kind of --encoder-ckpt)");
    app.add_option("--encoder-config", encoder_config,
                   "with --encoder ptv3: a PTv3 config (JSON text or a .json file; the official "
                   "constructor names) instead of the preset's");
    app.add_option("--encoder-hidden", o.encoder_hidden, "MLP encoder width")->capture_default_str();
    app.add_option("--val-every", o.val_every, "validate every N steps (0: at the end)")->capture_default_str();
    app.add_option("--val-limit", o.val_limit, "validation objects")->capture_default_str();
    app.add_option("--val-steps", o.val_steps, "Euler steps when validating")->capture_default_str();
    app.add_option("--ckpt-every", o.ckpt_every, "write DIR/last.safetensors every N steps")->capture_default_str();
    app.add_option("--init", o.init_ckpt, "start from these weights (fine-tuning)");
    app.add_option("--encoder-ckpt", o.encoder_ckpt, "pretrained encoder weights (rpf pretrain DIR/encoder.safetensors)");
    app.add_flag("--freeze-encoder", o.freeze_encoder,
                 "keep the pretrained encoder fixed (no updates, eval mode); default: fine-tune "
                 "it, as the official v1.1");
    app.add_option("--bn-recalibrate", o.bn_recalibrate,
                   "PTv3 encoder: recompute its BatchNorm running statistics over N training "
                   "batches before each validation and at the end (0: off, the official behaviour)")
        ->capture_default_str();
    app.add_option("--on-bad-object", o.on_bad, "skip | fail")->capture_default_str();
    app.add_flag("--anchor-fixed", anchor_fixed, "anchor-fixed mode (default: anchor-free, as v1.1)");
    app.add_flag("--no-resume", no_resume, "ignore an existing DIR/last.safetensors");
    app.add_option("--device", device, "OpenCL device index (see rpf devices)");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    o.datasets = split_list(datasets);
    o.milestones = parse_int_list(milestones, "--milestones");
    o.ptv3_config_json = encoder_config;
    if (!encoder_config.empty() && encoder_config.front() != '{') {  // a file
        std::ifstream f(encoder_config);
        RPF_CHECK(f.good(), "--encoder-config: cannot read ", encoder_config);
        o.ptv3_config_json.assign(std::istreambuf_iterator<char>(f), {});
    }
    RPF_CHECK(encoder_config.empty() || o.encoder == "ptv3",
              "--encoder-config needs --encoder ptv3");
    o.anchor_free = !anchor_fixed;
    o.resume = !no_resume;
    Device dev(device);
    TrainSummary s = train_flow(dev, o);
    std::printf("{\"steps\":%lld,\"loss\":%.6f,\"val_part_accuracy\":%.6f,\"best_val_object_chamfer\":%.8g,\"seconds\":%.1f}\n",
                (long long)s.steps_done, s.final_loss, s.last_val_part_accuracy, s.best_val_chamfer, s.seconds);
    return 0;
}

}  // namespace

RPF_COMMAND("train", "train the flow model on datasets (resumable)", cmd_train);
