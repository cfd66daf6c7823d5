// Training loop, validation and checkpointing (see trainer.hpp).
#include "model/train/trainer.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <set>

#include "host/file_io.hpp"
#include "host/progress.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/infer/pose.hpp"
#include "model/io/bundle.hpp"
#include "model/io/convert.hpp"
#include "model/io/encoder_checkpoint.hpp"
#include "model/train/bn_recalibration.hpp"
#include "model/train/ema.hpp"
#include "model/train/run_support.hpp"

namespace rpf {

namespace {

// Validation draws (the sampler's noise of object i: seed + kValSeedOffset + i) are apart from
// the training draws and the same at every validation.
constexpr uint64_t kValSeedOffset = 12345;

std::vector<std::shared_ptr<data::Dataset>> open_split(const TrainOptions& o,
                                                       const std::string& split) {
    return open_training_split(o.data_root, o.datasets, o.on_bad, split);
}

LrScheduleConfig schedule_of(const TrainOptions& o) {
    LrScheduleConfig c;
    c.kind = parse_lr_schedule(o.lr_schedule);
    c.base = o.lr;
    c.total_steps = o.steps;
    c.warmup_steps = o.warmup_steps;
    c.milestones = o.milestones;
    c.gamma = o.lr_gamma;
    c.min_lr = o.min_lr;
    return c;
}

nlohmann::json recipe_json(const TrainOptions& o) {
    return {{"lr", o.lr},
            {"lr_schedule", o.lr_schedule},
            {"warmup_steps", o.warmup_steps},
            {"milestones", o.milestones},
            {"lr_gamma", o.lr_gamma},
            {"min_lr", o.min_lr},
            {"clip", o.clip},
            {"ema", o.ema_decay},
            {"t_sampling", time_sampling_name(o.objective.t_sampling)},
            {"u_shape_a", o.objective.u_shape_a},
            {"logit_mean", o.objective.logit_mean},
            {"logit_std", o.objective.logit_std},
            {"t_min", o.objective.t_min},
            {"batch_size", o.batch_size},
            {"anchor_free", o.anchor_free},
            {"steps", o.steps}};
}
}  // namespace

void check_train_options(const TrainOptions& o) {
    RPF_CHECK(!o.out_dir.empty(), "train: --out is required");
    RPF_CHECK(o.steps >= 1, "train: --steps must be >= 1, got ", o.steps);
    RPF_CHECK(o.batch_size >= 1 && o.batch_size <= 4096,
              "train: --batch-size must be in [1, 4096], got ", o.batch_size);
    RPF_CHECK(o.num_points == 0 || (o.num_points >= 8 && o.num_points <= 1000000),
              "train: --num-points must be in [8, 1000000] (or 0: the preset's), got ",
              o.num_points);
    RPF_CHECK(std::isfinite(o.clip) && o.clip >= 0, "train: --clip must be >= 0 (0: off), got ",
              o.clip);
    RPF_CHECK(o.ema_decay == 0 || (o.ema_decay > 0 && o.ema_decay < 1),
              "train: --ema must be in (0, 1) (e.g. 0.999), got ", o.ema_decay);
    RPF_CHECK(o.val_every >= 0 && o.ckpt_every >= 0 && o.save_every >= 0 && o.log_every >= 1,
              "train: --val-every, --ckpt-every and --save-every must be >= 0, --log-every >= 1");
    RPF_CHECK(o.val_limit >= 1, "train: --val-limit must be >= 1, got ", o.val_limit);
    RPF_CHECK(o.val_steps >= 1 && o.val_steps <= 10000,
              "train: --val-steps must be in [1, 10000], got ", o.val_steps);
    RPF_CHECK(o.workers >= 0 && o.workers <= 64, "train: --workers must be in [0, 64], got ",
              o.workers);
    RPF_CHECK(o.encoder_hidden >= 1, "train: --encoder-hidden must be >= 1, got ",
              o.encoder_hidden);
    RPF_CHECK(o.bn_recalibrate >= 0, "train: --bn-recalibrate must be >= 0, got ",
              o.bn_recalibrate);
    RPF_CHECK(o.task == "assembly" || o.task == "registration",
              "train: --task must be assembly or registration, got '", o.task, "'");
    check_lr_schedule(schedule_of(o));
    check_objective(o.objective);
}

EvalResult evaluate_flow(RectifiedFlow& rf, const FlowObjective& obj, data::DataLoader& loader,
                         const SamplerConfig& sc, const MetricsConfig& mc, size_t limit,
                         bool progress) {
    EvalResult r;
    r.generations = sc.generations;
    std::vector<ObjectMetrics> avg, best;
    size_t total = std::min(limit ? limit : loader.size(), loader.size());
    ProgressBar bar("eval", static_cast<int64_t>(total), "obj");
    loader.start_epoch(0);
    data::Batch b;
    size_t seen = 0;
    while (seen < total && loader.next(b)) {
        DeviceBatch db = upload_batch(rf.device(), b);
        SamplerConfig s2 = sc;
        s2.seed = sc.seed + seen;
        auto gens = rf.sample(db, obj, s2);
        std::vector<std::vector<ObjectMetrics>> per_obj(b.B);
        for (auto& g : gens) {
            auto ms = evaluate_batch(b.pointclouds.data(), b.pointclouds_gt.data(), g.data(), b.B,
                                     b.N, b.points_per_part.data(), b.anchor_parts.data(),
                                     b.scales.data(), b.max_parts, mc);
            for (int i = 0; i < b.B; ++i) per_obj[i].push_back(ms[i]);
        }
        for (int i = 0; i < b.B && seen < total; ++i, ++seen) {
            avg.push_back(mean_metrics(per_obj[i]));
            best.push_back(best_of_n(per_obj[i]));
        }
        if (progress) bar.update(static_cast<int64_t>(seen));
    }
    RPF_CHECK(!avg.empty(), "evaluation: no objects");
    r.mean = mean_metrics(avg);
    r.best_of_n = mean_metrics(best);
    r.objects = static_cast<int>(avg.size());
    r.seconds = bar.elapsed_s();
    if (progress) bar.finish("part accuracy " + std::to_string(r.mean.part_accuracy));
    return r;
}

TrainSummary train_flow(Device& dev, const TrainOptions& o) {
    check_train_options(o);
    mkdir(o.out_dir.c_str(), 0755);
    RPF_CHECK(path_exists(o.out_dir), "train: cannot create output folder ", o.out_dir);
    const std::string last = o.out_dir + "/last.safetensors",
                      best_path = o.out_dir + "/best.safetensors";

    FlowConfig cfg = flow_preset(o.preset);
    if (o.num_points > 0) cfg.num_points = o.num_points;
    std::unique_ptr<ModelBundle> m;
    TrainState state;
    state.seed = o.seed;
    state.preset = o.preset;
    state.best_metric = "object_chamfer";
    bool resumed = false;
    SafeTensors resume_st;
    if (o.resume && path_exists(last)) {
        m = load_model(dev, last, &resume_st, /*ema_weights=*/false);
        auto it = resume_st.metadata.find("train_state");
        RPF_CHECK(it != resume_st.metadata.end(), last,
                  ": not a training checkpoint (no train_state)");
        state = train_state_from_json(it->second, last);
        state.best_metric = "object_chamfer";
        if (state.seed != o.seed)
            std::fprintf(stderr,
                         "rpf train: %s was trained with --seed %llu; continuing with its seed\n",
                         last.c_str(), (unsigned long long)state.seed);
        cfg = m->cfg;
        if (state.num_points > 0) cfg.num_points = state.num_points;
        resumed = true;
    } else if (!o.init_ckpt.empty()) {
        m = load_model(dev, o.init_ckpt);
        cfg.in_dim = m->cfg.in_dim, cfg.embed_dim = m->cfg.embed_dim;
        cfg.num_layers = m->cfg.num_layers, cfg.num_heads = m->cfg.num_heads;
        m->objective.anchor_free = o.anchor_free;
    } else if (!o.encoder_ckpt.empty()) {
        // the encoder is the pretrained one: its kind and widths come from the file
        SafeTensors est = read_checkpoint_file(o.encoder_ckpt);
        EncoderCheckpointInfo info = encoder_checkpoint_info(est);
        RPF_CHECK(o.encoder.empty() || o.encoder == info.kind, o.encoder_ckpt, " holds a ",
                  info.kind, " encoder, but --encoder ", o.encoder, " was given");
        RPF_CHECK(info.out_dim == cfg.in_dim, o.encoder_ckpt, ": the ", info.kind,
                  " encoder gives ", info.out_dim, " features per point, the ", o.preset,
                  " preset expects ", cfg.in_dim, " (pretrain with the same --preset)");
        m = create_model_with_encoder(dev, cfg, flow_encoder_json(est), o.anchor_free, o.seed);
    } else if (o.encoder == "ptv3") {
        nlohmann::json ej = {{"kind", "ptv3"}};
        if (!o.ptv3_config_json.empty()) {
            ej["config"] = nlohmann::json::parse(
                ptv3_config_to_json(ptv3_config_from_json(o.ptv3_config_json, "--encoder-config")));
        } else {
            const auto names = ptv3_preset_names();
            RPF_CHECK(std::find(names.begin(), names.end(), o.preset) != names.end(),
                      "train: --encoder ptv3 has no '", o.preset,
                      "' preset (PTv3 presets: official, small; or give --encoder-config or "
                      "--encoder-ckpt)");
            ej["preset"] = o.preset;
        }
        m = create_model_with_encoder(dev, cfg, ej.dump(), o.anchor_free, o.seed);
    } else {
        RPF_CHECK(o.encoder.empty() || o.encoder == "mlp",
                  "train: --encoder must be mlp or ptv3, got '", o.encoder, "'");
        m = create_model(dev, cfg, o.encoder_hidden, o.anchor_free, o.seed);
    }
    // The objective's timestep sampling follows the command line (also on resume: the same
    // command continues the same run); the mode is the model's.
    {
        const bool anchor_free = m->objective.anchor_free;
        m->objective = o.objective;
        m->objective.anchor_free = anchor_free;
    }
    state.num_points = cfg.num_points;
    state.recipe = recipe_json(o);
    m->task = o.task;
    if (!resumed && !o.encoder_ckpt.empty()) {
        size_t n = load_pretrained_encoder(read_checkpoint_file(o.encoder_ckpt), *m);
        std::fprintf(stderr, "rpf train: %zu encoder tensors from %s\n", n, o.encoder_ckpt.c_str());
    }
    if (o.freeze_encoder) {
        RPF_CHECK(
            resumed || !o.encoder_ckpt.empty() || !o.init_ckpt.empty(),
            "train: --freeze-encoder needs trained encoder weights (--encoder-ckpt or --init)");
        int64_t frozen = 0;
        for (auto& p : m->params.all())
            if (p->name.rfind("encoder.", 0) == 0 || p->name.rfind("feature_extractor.", 0) == 0) {
                p->requires_grad = false;  // off the tape: no backward through the encoder
                frozen += p->value.numel();
            }
        RPF_CHECK(frozen > 0, "train: --freeze-encoder: the model has no encoder parameters");
        m->rf->set_encoder_frozen(true);
        std::fprintf(stderr, "rpf train: encoder frozen (%lld parameters, eval mode)\n",
                     (long long)frozen);
    }
    ag::AdamW opt(m->params, ops::AdamWConfig{o.lr, 0.95f, 0.999f, 1e-8f, 1e-6f});
    std::unique_ptr<ParamEma> ema;
    if (o.ema_decay > 0) ema = std::make_unique<ParamEma>(m->params, o.ema_decay);
    if (resumed) {
        std::set<std::string> known;  // BatchNorm statistics (loaded by load_model) and averages
        for (const auto& [name, t] : m->rf->encoder().buffers()) known.insert(name);
        for (const auto& name : ema_tensor_names(resume_st)) known.insert(name);
        load_parameters(resume_st, m->params, true, &opt, known);
        if (ema && state.ema_updates > 0) {
            RPF_CHECK(state.ema_decay == o.ema_decay, last, " averages its weights with --ema ",
                      state.ema_decay, "; resume with the same --ema");
            ema->load(resume_st, state.ema_updates);
        } else if (ema && state.step > 0) {
            std::fprintf(stderr,
                         "rpf train: %s has no weight average; --ema starts it at step %lld\n",
                         last.c_str(), (long long)state.step);
        } else if (!ema && state.ema_updates > 0) {
            throw Error(last + " averages its weights (--ema " + std::to_string(state.ema_decay) +
                        "); resume with the same --ema");
        }
    }
    resume_st = SafeTensors();
    const LrScheduleConfig sched = schedule_of(o);

    data::LoaderOptions lo =
        training_loader_options(o.batch_size, state.seed, o.workers, cfg.num_points);
    lo.pipeline.anchor_free = m->objective.anchor_free;
    data::DataLoader train(open_split(o, "train"), lo);
    RPF_CHECK(train.num_batches() > 0, "train: the training split has ", train.size(),
              " objects, fewer than one batch of ", o.batch_size);
    std::unique_ptr<data::DataLoader> val =
        open_validation(o.data_root, o.datasets, o.on_bad, lo.for_validation(), "rpf train");
    MetricsConfig mc;
    mc.anchor_free = m->objective.anchor_free;
    SamplerConfig vs;
    vs.steps = o.val_steps;
    vs.seed = state.seed + kValSeedOffset;

    BnRecalibrator recal(
        m->rf->encoder(), [&] { return open_split(o, "train"); }, lo,
        o.freeze_encoder ? 0 : o.bn_recalibrate);  // frozen: keep its statistics

    auto log = open_training_log(o.out_dir, resumed, "rpf train");
    std::fprintf(
        stderr,
        "rpf train: %s preset (%lld parameters), %zu training objects, batch %d, "
        "%d points, %s, lr %.3g %s%s, t %s%s, device %s%s\n",
        o.preset.c_str(), (long long)m->params.num_parameters(), train.size(), o.batch_size,
        cfg.num_points, m->objective.anchor_free ? "anchor-free" : "anchor-fixed", o.lr,
        o.lr_schedule.c_str(),
        o.warmup_steps ? (" after " + std::to_string(o.warmup_steps) + " warm-up steps").c_str()
                       : "",
        time_sampling_name(m->objective.t_sampling).c_str(),
        ema ? (", EMA " + std::to_string(o.ema_decay)).c_str() : "", dev.description().c_str(),
        resumed ? (", resuming at step " + std::to_string(state.step)).c_str() : "");

    auto checkpoint = [&](const std::string& path) {
        if (ema) {
            state.ema_updates = ema->updates();
            state.ema_decay = ema->decay();
        }
        save_model(path, *m, &opt, to_json(state),
                   ema ? ema->tensors() : std::map<std::string, StTensor>{});
    };
    // Validation, BatchNorm recalibration and best.safetensors see the averaged weights.
    auto with_served_weights = [&](const std::function<void()>& f) {
        if (ema) ema->swap();
        try {
            f();
        } catch (...) {
            if (ema) ema->swap();
            throw;
        }
        if (ema) ema->swap();
    };
    TrainSummary sum;
    LoopHooks hooks;
    hooks.step = [&](const data::Batch& b, int64_t step) {
        DeviceBatch db = upload_batch(dev, b);
        // PTv3: this step's order shuffles and DropPath masks, from (seed, step)
        m->rf->mutable_encoder().set_seed(step_seed(state.seed, step));
        ops::RngStream rng = step_stream(state.seed, step);
        StepResult r;
        r.loss = m->rf->loss_and_backward(db, m->objective, rng);
        return r;
    };
    hooks.lr = [&](int64_t step) { return lr_at(sched, step); };
    if (ema) hooks.after_update = [&] { ema->update(); };
    hooks.before_validation = [&] {
        with_served_weights(
            [&] { recal.run(dev, m->rf->mutable_encoder(), state.step, "rpf train"); });
    };
    if (val)
        hooks.validate = [&] {
            EvalResult r;
            with_served_weights(
                [&] { r = evaluate_flow(*m->rf, m->objective, *val, vs, mc, o.val_limit, false); });
            ++sum.validations;
            sum.last_val_part_accuracy = r.mean.part_accuracy;
            sum.last_val_chamfer = r.mean.object_chamfer;
            nlohmann::json j = {{"step", state.step},
                                {"val_part_accuracy", r.mean.part_accuracy},
                                {"val_object_chamfer", r.mean.object_chamfer},
                                {"val_rotation_error_deg", r.mean.rotation_error_deg},
                                {"val_objects", r.objects},
                                {"val_weights", ema ? "ema" : "raw"},
                                {"wall_s", state.wall_seconds},
                                {"cpu_s", state.cpu_seconds}};
            *log << j.dump() << "\n";
            log->flush();
            std::fprintf(stderr,
                         "\nrpf train: step %lld validation%s: part accuracy %.4f, object chamfer "
                         "%.6f (%d objects)\n",
                         (long long)state.step, ema ? " (EMA weights)" : "", r.mean.part_accuracy,
                         r.mean.object_chamfer, r.objects);
            if (state.improve(r.mean.object_chamfer)) checkpoint(best_path);
        };
    hooks.save_checkpoint = [&] { checkpoint(last); };
    if (o.save_every > 0)
        hooks.step_end = [&](int64_t done) {
            if (done % o.save_every != 0) return;
            char name[64];
            std::snprintf(name, sizeof(name), "/step-%07lld.safetensors", (long long)done);
            save_model(o.out_dir + name, *m, nullptr, to_json(state),
                       ema ? ema->tensors() : std::map<std::string, StTensor>{});
        };

    const LoopOptions lopt{"rpf train", o.steps, o.ckpt_every, o.val_every, o.log_every, o.clip};
    const int64_t first_step = state.step;
    LoopResult lr = run_training_loop(lopt, train, m->params, opt, state, *log, hooks);
    sum.steps_done = lr.steps_done;
    sum.steps_this_call = lr.steps_done - first_step;
    sum.samples_per_step = o.batch_size;
    sum.final_loss = lr.loss_ema;
    sum.best_val_chamfer = std::isnan(state.best_val) ? 0 : state.best_val;
    sum.seconds = lr.seconds;
    sum.cpu_seconds = state.cpu_seconds;
    return sum;
}

}  // namespace rpf
