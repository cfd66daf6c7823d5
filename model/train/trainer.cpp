// Training loop, validation and checkpointing (see trainer.hpp).
#include "model/train/trainer.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "host/file_io.hpp"
#include "host/progress.hpp"
#include "model/train/bn_recalibration.hpp"
#include "model/io/bundle.hpp"
#include "model/infer/pose.hpp"
#include "model/train/pretrainer.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/train/run_support.hpp"

namespace rpf {

namespace {

std::vector<std::shared_ptr<data::Dataset>> open_split(const TrainOptions& o, const std::string& split) {
    return open_training_split(o.data_root, o.datasets, o.on_bad, split);
}

float lr_at(const TrainOptions& o, const std::vector<int64_t>& ms, int64_t step) {
    float lr = o.lr;
    for (int64_t m : ms)
        if (step >= m) lr *= o.lr_gamma;
    return lr;
}
}  // namespace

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

std::vector<std::shared_ptr<data::Dataset>> open_training_split(
    const std::string& root, const std::vector<std::string>& names, const std::string& on_bad,
    const std::string& split) {
    data::DatasetOptions dopt;
    dopt.split = split;
    dopt.on_bad = data::parse_on_bad(on_bad);
    auto ds = data::open_data_root(root, names, dopt);
    RPF_CHECK(!ds.empty(), root, ": no dataset found for split '", split, "'");
    return ds;
}

TrainSummary train_flow(Device& dev, const TrainOptions& o) {
    RPF_CHECK(!o.out_dir.empty(), "train: --out is required");
    RPF_CHECK(o.steps >= 1, "train: --steps must be >= 1");
    RPF_CHECK(o.batch_size >= 1, "train: --batch-size must be >= 1");
    mkdir(o.out_dir.c_str(), 0755);
    RPF_CHECK(path_exists(o.out_dir), "train: cannot create output folder ", o.out_dir);
    const std::string last = o.out_dir + "/last.safetensors", best_path = o.out_dir + "/best.safetensors";

    FlowConfig cfg = flow_preset(o.preset);
    if (o.num_points > 0) cfg.num_points = o.num_points;
    std::unique_ptr<ModelBundle> m;
    std::mt19937_64 rng(o.seed);
    int64_t step = 0;
    double best_chamfer = 1e300;
    bool resumed = false;
    if (o.resume && path_exists(last)) {
        SafeTensors st;
        m = load_model(dev, last, &st);
        auto it = st.metadata.find("train_state");
        RPF_CHECK(it != st.metadata.end(), last, ": not a training checkpoint (no train_state)");
        nlohmann::json ts = nlohmann::json::parse(it->second);
        step = ts.at("step").get<int64_t>();
        best_chamfer = ts.value("best_val_chamfer", 1e300);
        std::istringstream(ts.at("rng").get<std::string>()) >> rng;
        cfg = m->cfg;
        cfg.num_points = ts.value("num_points", cfg.num_points);
        resumed = true;
    } else if (!o.init_ckpt.empty()) {
        m = load_model(dev, o.init_ckpt);
        cfg.in_dim = m->cfg.in_dim, cfg.embed_dim = m->cfg.embed_dim;
        cfg.num_layers = m->cfg.num_layers, cfg.num_heads = m->cfg.num_heads;
        m->objective.anchor_free = o.anchor_free;
    } else if (!o.encoder_ckpt.empty()) {
        // the encoder is the pretrained one: its kind and widths come from the file
        SafeTensors est = read_safetensors(o.encoder_ckpt);
        EncoderCheckpointInfo info = encoder_checkpoint_info(est);
        RPF_CHECK(o.encoder.empty() || o.encoder == info.kind, o.encoder_ckpt, " holds a ",
                  info.kind, " encoder, but --encoder ", o.encoder, " was given");
        RPF_CHECK(info.out_dim == cfg.in_dim, o.encoder_ckpt, ": the ", info.kind, " encoder gives ",
                  info.out_dim, " features per point, the ", o.preset, " preset expects ", cfg.in_dim,
                  " (pretrain with the same --preset)");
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
        RPF_CHECK(o.encoder.empty() || o.encoder == "mlp", "train: --encoder must be mlp or ptv3, got '",
                  o.encoder, "'");
        m = create_model(dev, cfg, o.encoder_hidden, o.anchor_free, o.seed);
    }
    if (!resumed && !o.encoder_ckpt.empty()) {
        size_t n = load_pretrained_encoder(read_safetensors(o.encoder_ckpt), *m);
        std::fprintf(stderr, "rpf train: %zu encoder tensors from %s\n", n, o.encoder_ckpt.c_str());
    }
    if (o.freeze_encoder) {
        RPF_CHECK(resumed || !o.encoder_ckpt.empty() || !o.init_ckpt.empty(),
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
    if (resumed) {
        SafeTensors st = read_safetensors(last);
        std::set<std::string> buffers;  // BatchNorm statistics: loaded by load_model above
        for (const auto& [name, t] : m->rf->encoder().buffers()) buffers.insert(name);
        load_parameters(st, m->params, true, &opt, buffers);
    }
    std::vector<int64_t> ms = o.milestones;
    if (ms.empty())
        for (double f : {0.5, 0.6, 0.7, 0.8, 0.9}) ms.push_back(static_cast<int64_t>(f * o.steps));

    data::LoaderOptions lo;
    lo.batch_size = o.batch_size;
    lo.seed = o.seed;
    lo.num_workers = o.workers;
    lo.shuffle = true;
    lo.drop_last = true;
    lo.keep_samples = false;
    lo.pipeline.num_points = cfg.num_points;
    lo.pipeline.train = true;
    lo.pipeline.anchor_free = m->objective.anchor_free;
    auto train_ds = open_split(o, "train");
    data::DataLoader train(train_ds, lo);
    RPF_CHECK(train.num_batches() > 0, "train: the training split has ", train.size(),
              " objects, fewer than one batch of ", o.batch_size);
    data::LoaderOptions vo = lo.for_validation();
    std::unique_ptr<data::DataLoader> val;
    try {
        val = std::make_unique<data::DataLoader>(open_split(o, "val"), vo);
    } catch (const Error& e) {
        std::fprintf(stderr, "rpf train: no validation split (%s); validation skipped\n", e.what());
    }
    MetricsConfig mc;
    mc.anchor_free = m->objective.anchor_free;
    SamplerConfig vs;
    vs.steps = o.val_steps;
    vs.seed = o.seed + 12345;

    BnRecalibrator recal(m->rf->encoder(), [&] { return open_split(o, "train"); }, lo,
                         o.freeze_encoder ? 0 : o.bn_recalibrate);  // frozen: keep its statistics
    auto recalibrate = [&]() { recal.run(dev, m->rf->mutable_encoder(), step, "rpf train"); };

    std::ofstream log(o.out_dir + "/log.jsonl", std::ios::app);
    std::fprintf(stderr, "rpf train: %s preset (%lld parameters), %zu training objects, batch %d, "
                 "%d points, %s, device %s%s\n", o.preset.c_str(),
                 (long long)m->params.num_parameters(), train.size(), o.batch_size, cfg.num_points,
                 m->objective.anchor_free ? "anchor-free" : "anchor-fixed", dev.description().c_str(),
                 resumed ? (", resuming at step " + std::to_string(step)).c_str() : "");

    auto checkpoint = [&](const std::string& path) {
        std::ostringstream rs;
        rs << rng;
        nlohmann::json ts = {{"step", step}, {"rng", rs.str()}, {"best_val_chamfer", best_chamfer},
                             {"num_points", cfg.num_points}, {"preset", o.preset}, {"seed", o.seed}};
        save_model(path, *m, &opt, ts.dump());
    };
    TrainSummary sum;
    double last_val_pa = 0;
    auto validate = [&]() {
        if (!val) return;
        EvalResult r = evaluate_flow(*m->rf, m->objective, *val, vs, mc, o.val_limit, false);
        last_val_pa = r.mean.part_accuracy;
        nlohmann::json j = {{"step", step}, {"val_part_accuracy", r.mean.part_accuracy},
                            {"val_object_chamfer", r.mean.object_chamfer},
                            {"val_rotation_error_deg", r.mean.rotation_error_deg},
                            {"val_objects", r.objects}};
        log << j.dump() << "\n";
        log.flush();
        std::fprintf(stderr, "\nrpf train: step %lld validation: part accuracy %.4f, object chamfer %.6f (%d objects)\n",
                     (long long)step, r.mean.part_accuracy, r.mean.object_chamfer, r.objects);
        if (r.mean.object_chamfer < best_chamfer) {
            best_chamfer = r.mean.object_chamfer;
            checkpoint(best_path);
        }
    };

    StopOnSignal stop;
    TrainingStream batches(train, step);
    ProgressBar bar("train", o.steps, "step");
    double loss_ema = 0;
    int64_t start_step = step;
    while (step < o.steps && !stop.requested()) {
        data::Batch b;
        batches.next(b);
        DeviceBatch db = upload_batch(dev, b);
        m->params.zero_grad();
        // PTv3: this step's order shuffles and DropPath masks flow from the saved RNG, so a
        // resumed run draws exactly what an uninterrupted one would (the MLP draws nothing).
        if (auto* p = dynamic_cast<Ptv3Encoder*>(&m->rf->mutable_encoder())) p->set_seed(rng());
        double loss = m->rf->loss_and_backward(db, m->objective, rng);
        RPF_CHECK(std::isfinite(loss), "train: loss became ", loss, " at step ", step,
                  " (lower --lr); the last checkpoint is intact");
        float lr = lr_at(o, ms, step);
        double gnorm = opt.step(lr, o.clip);
        ++step;
        loss_ema = step == start_step + 1 ? loss : 0.95 * loss_ema + 0.05 * loss;
        sum.final_loss = loss_ema;
        if (step % o.log_every == 0 || step == o.steps) {
            nlohmann::json j = {{"step", step}, {"epoch", batches.epoch()}, {"loss", loss}, {"loss_ema", loss_ema},
                                {"lr", lr}, {"grad_norm", gnorm}, {"steps_per_s", bar.rate()}};
            log << j.dump() << "\n";
            log.flush();
        }
        char extra[128];
        std::snprintf(extra, sizeof(extra), "loss %.4f lr %.2g", loss_ema, lr);
        bar.update(step, extra);
        const bool val_now = o.val_every > 0 && step % o.val_every == 0;
        if (val_now) recalibrate();  // before the checkpoint, so a resume sees the same
        if (o.ckpt_every > 0 && step % o.ckpt_every == 0) checkpoint(last);
        if (val_now) validate();
    }
    if (!stop.requested()) recalibrate();
    checkpoint(last);
    if (!stop.requested()) validate();
    sum.steps_done = step;
    sum.best_val_chamfer = best_chamfer;
    sum.last_val_part_accuracy = last_val_pa;
    sum.seconds = bar.elapsed_s();
    bar.finish(std::string(stop.requested() ? "interrupted, " : "") + "loss " + std::to_string(loss_ema) +
               ", checkpoint " + last);
    RPF_CHECK(!stop.requested(), "train: interrupted at step ", step, "; resume with the same command");
    return sum;
}

}  // namespace rpf
