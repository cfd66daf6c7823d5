// `rpf train`: flow-model training on datasets in the official layouts (model/train/trainer.hpp).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <fstream>
#include <iterator>
#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/strings.hpp"

#include "model/train/trainer.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

// ------------------------------------------------------------------ rpf train
int cmd_train(int argc, char** argv) {
    CLI::App app{"Train the flow model (rectified flow) on datasets in the official layouts"};
    TrainOptions o;
    int device = -1;
    std::string datasets, milestones, encoder_config, t_sampling = "u_shaped";
    bool anchor_fixed = false, no_resume = false;
    app.add_option("--data", o.data_root, "data root (HDF5 files and/or PLY dataset folders)")
        ->required();
    app.add_option("--datasets", datasets, "comma-separated dataset names (default: all)");
    app.add_option("--out", o.out_dir, "output folder (checkpoints, log.jsonl)")->required();
    app.add_option("--preset", o.preset, "official | small | tiny")->capture_default_str();
    app.add_option("--steps", o.steps, "training steps")->capture_default_str();
    app.add_option("--batch-size", o.batch_size, "objects per step")->capture_default_str();
    app.add_option("--num-points", o.num_points, "points per object (default: the preset's)");
    app.add_option("--lr", o.lr, "AdamW learning rate, in [0, 1]")->capture_default_str();
    app.add_option(
           "--lr-schedule", o.lr_schedule,
           "multistep (official: halved at --milestones) | cosine (to --min-lr at the last step)")
        ->capture_default_str();
    app.add_option("--warmup-steps", o.warmup_steps,
                   "linear learning-rate warm-up over the first N steps, before either schedule")
        ->capture_default_str();
    app.add_option(
        "--milestones", milestones,
        "multistep: LR milestones in steps, comma-separated (default 50,60,70,80,90 % of --steps)");
    app.add_option("--lr-gamma", o.lr_gamma, "multistep: factor at each milestone, in (0, 1]")
        ->capture_default_str();
    app.add_option("--min-lr", o.min_lr, "cosine: the final learning rate, in [0, --lr]")
        ->capture_default_str();
    app.add_option("--clip", o.clip, "gradient-norm clipping (0: off)")->capture_default_str();
    CLI::Option* ema_opt = app.add_option(
        "--ema", o.ema_decay,
        "keep an exponential moving average of the weights with this decay, in (0, 1) "
        "(e.g. 0.999); validation and sampling use it, checkpoints hold it (default: off, "
        "as the official code)");
    app.add_option("--t-sampling", t_sampling,
                   "timestep distribution: u_shaped (official) | logit_normal | uniform")
        ->capture_default_str();
    app.add_option("--t-ushape-a", o.objective.u_shape_a, "u_shaped: a, in (0, 20]")
        ->capture_default_str();
    app.add_option("--t-logit-mean", o.objective.logit_mean, "logit_normal: mean, in [-10, 10]")
        ->capture_default_str();
    app.add_option("--t-logit-std", o.objective.logit_std,
                   "logit_normal: standard deviation, in (0, 10]")
        ->capture_default_str();
    app.add_option("--seed", o.seed, "seed of every random draw")->capture_default_str();
    app.add_option("--workers", o.workers, "data loader threads")->capture_default_str();
    app.add_option("--encoder", o.encoder,
                   "mlp | ptv3: the point encoder, trained jointly from random weights (default: "
                   "mlp, or the kind of --encoder-ckpt)");
    app.add_option("--encoder-config", encoder_config,
                   "with --encoder ptv3: a PTv3 config (JSON text or a .json file; the official "
                   "constructor names) instead of the preset's");
    app.add_option("--encoder-hidden", o.encoder_hidden, "MLP encoder width")
        ->capture_default_str();
    app.add_option("--val-every", o.val_every, "validate every N steps (0: at the end)")
        ->capture_default_str();
    app.add_option("--val-limit", o.val_limit, "validation objects")->capture_default_str();
    app.add_option("--val-steps", o.val_steps, "Euler steps when validating")
        ->capture_default_str();
    app.add_option("--ckpt-every", o.ckpt_every, "write DIR/last.safetensors every N steps")
        ->capture_default_str();
    app.add_option("--save-every", o.save_every,
                   "also keep the weights of every N-th step as DIR/step-<N>.safetensors (learning "
                   "curves; 0: never)")
        ->capture_default_str();
    app.add_option("--log-every", o.log_every, "a DIR/log.jsonl line every N steps")
        ->capture_default_str();
    app.add_option("--init", o.init_ckpt, "start from these weights (fine-tuning)");
    app.add_option("--encoder-ckpt", o.encoder_ckpt,
                   "pretrained encoder weights (rpf pretrain DIR/encoder.safetensors)");
    app.add_flag("--freeze-encoder", o.freeze_encoder,
                 "keep the pretrained encoder fixed (no updates, eval mode); default: fine-tune "
                 "it, as the official v1.1");
    app.add_option("--bn-recalibrate", o.bn_recalibrate,
                   "PTv3 encoder: recompute its BatchNorm running statistics over N training "
                   "batches before each validation and at the end (0: off, the official behaviour)")
        ->capture_default_str();
    app.add_option("--on-bad-object", o.on_bad, "skip | fail")->capture_default_str();
    app.add_option("--task", o.task,
                   "assembly | registration: what the model is for, written into every checkpoint "
                   "(__metadata__ task; rpf register / assemble warn on a model of the other task)")
        ->capture_default_str();
    app.add_flag("--anchor-fixed", anchor_fixed,
                 "anchor-fixed mode (default: anchor-free, as v1.1)");
    app.add_flag("--no-resume", no_resume, "ignore an existing DIR/last.safetensors");
    app.add_option("--device", device, "OpenCL device index (see rpf devices)");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    // --ema 0 would silently mean "off" (the internal encoding): a given decay must be in (0, 1)
    RPF_CHECK(ema_opt->count() == 0 || (o.ema_decay > 0 && o.ema_decay < 1),
              "--ema must be in (0, 1) (e.g. 0.999), got ", o.ema_decay);
    o.datasets = split_list(datasets);
    o.milestones = parse_int_list(milestones, "--milestones");
    o.objective.t_sampling = parse_time_sampling(t_sampling);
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
    check_train_options(o);  // before the device starts
    Device dev(device);
    TrainSummary s = train_flow(dev, o);
    nlohmann::json j = {{"steps", s.steps_done},
                        {"loss", s.final_loss},
                        {"seconds", s.seconds},
                        {"cpu_seconds", s.cpu_seconds}};
    if (s.steps_this_call > 0 && s.seconds > 0) {  // rates of this call (a resumed run: its part)
        j["steps_per_s"] = double(s.steps_this_call) / s.seconds;
        j["samples_per_s"] = double(s.steps_this_call) * s.samples_per_step / s.seconds;
    }
    if (s.validations > 0) {
        j["val_part_accuracy"] = s.last_val_part_accuracy;
        j["val_object_chamfer"] = s.last_val_chamfer;
        j["best_val_object_chamfer"] = s.best_val_chamfer;
    }
    std::printf("%s\n", j.dump().c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("train", "train the flow model on datasets (resumable)", cmd_train);
