// Encoder pretraining on the shared loop, and the overlap evaluation (see pretrainer.hpp).
#include "model/train/pretrainer.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "host/file_io.hpp"
#include "host/progress.hpp"
#include "model/flow/config.hpp"
#include "model/io/checkpoint.hpp"
#include "model/train/bn_recalibration.hpp"
#include "model/train/loop.hpp"
#include "model/train/run_support.hpp"

namespace rpf {

namespace {

// BCE with logits of one point, as F.binary_cross_entropy_with_logits (stable form).
double bce_point(double x, double y) {
    return std::max(x, 0.0) - x * y + std::log1p(std::exp(-std::fabs(x)));
}

std::vector<std::shared_ptr<data::Dataset>> open_split(const PretrainOptions& o,
                                                       const std::string& split) {
    return open_training_split(o.data_root, o.datasets, o.on_bad, split);
}

Tensor label_tensor(Device& dev, const data::Batch& b) {
    const int64_t T = int64_t(b.B) * b.N;
    RPF_CHECK(static_cast<int64_t>(b.overlap.size()) == T,
              "pretrain: the batch has no overlap labels (compute_overlap off?)");
    std::vector<float> y(b.overlap.begin(), b.overlap.end());
    return Tensor::from_host(dev, {T, 1}, y);
}
}  // namespace

data::OverlapTau parse_overlap_tau(const std::string& s) {
    if (s == "official") return data::OverlapTau::Official;
    if (s == "normalized") return data::OverlapTau::Normalized;
    throw Error("--overlap-tau must be official or normalized, got '" + s + "'");
}

OverlapEval evaluate_overlap(OverlapModel& m, data::DataLoader& loader, size_t limit,
                             bool progress) {
    OverlapEval r;
    const size_t total = std::min(limit ? limit : loader.size(), loader.size());
    ProgressBar bar("validate", static_cast<int64_t>(total), "obj");
    m.set_training(false);
    m.set_seed(0x76616c6964ull);  // eval draws (PTv3 order shuffle) independent of the step
    loader.start_epoch(0);
    data::Batch b;
    size_t seen = 0;
    double loss_sum = 0;
    Device& dev = m.params.all().front()->value.device();
    while (seen < total && loader.next(b)) {
        const size_t take = std::min<size_t>(b.B, total - seen);
        DeviceBatch db = upload_batch(dev, b);
        std::vector<float> logits = overlap_logits(m, db);
        RPF_CHECK(b.overlap.size() == logits.size(), "validate: the batch has no overlap labels");
        const size_t pts = take * size_t(b.N);
        for (size_t i = 0; i < take; ++i) {  // object by object: totals and per dataset
            const size_t o = i * size_t(b.N);
            const OverlapCounts c =
                count_overlap(logits.data() + o, b.overlap.data() + o, size_t(b.N));
            r.counts += c;
            r.per_dataset[b.dataset_name.at(i)] += c;
        }
        for (size_t i = 0; i < pts; ++i) loss_sum += bce_point(logits[i], b.overlap[i]);
        seen += take;
        if (progress) bar.update(static_cast<int64_t>(seen));
    }
    RPF_CHECK(seen > 0, "validate: no objects");
    r.objects = static_cast<int>(seen);
    r.metrics = overlap_metrics(r.counts);
    r.loss = loss_sum / double(r.counts.total());
    r.seconds = bar.elapsed_s();
    if (progress) bar.finish("F1 " + std::to_string(r.metrics.f1));
    return r;
}

nlohmann::json overlap_eval_json(const OverlapEval& r) {
    const OverlapMetrics& v = r.metrics;
    nlohmann::json j = {
        {"loss", r.loss},
        {"accuracy", v.accuracy},
        {"precision", v.precision},
        {"recall", v.recall},
        {"f1", v.f1},
        {"positive_rate", v.positive_rate},
        {"predicted_rate", v.predicted_rate},
        {"objects", r.objects},
        {"points", v.points},
        {"counts",
         {{"tp", r.counts.tp}, {"fp", r.counts.fp}, {"tn", r.counts.tn}, {"fn", r.counts.fn}}}};
    for (const auto& [name, c] : r.per_dataset) {
        const OverlapMetrics dm = overlap_metrics(c);
        j["per_dataset"][name] = {{"f1", dm.f1},
                                  {"precision", dm.precision},
                                  {"recall", dm.recall},
                                  {"accuracy", dm.accuracy},
                                  {"positive_rate", dm.positive_rate},
                                  {"points", dm.points}};
    }
    return j;
}

PretrainSummary pretrain_encoder(Device& dev, const PretrainOptions& o) {
    RPF_CHECK(!o.out_dir.empty(), "pretrain: --out is required");
    RPF_CHECK(o.steps >= 1, "pretrain: --steps must be >= 1");
    RPF_CHECK(o.batch_size >= 1, "pretrain: --batch must be >= 1");
    RPF_CHECK(o.log_every >= 1, "pretrain: --log-every must be >= 1");
    mkdir(o.out_dir.c_str(), 0755);
    RPF_CHECK(path_exists(o.out_dir), "pretrain: cannot create output folder ", o.out_dir);
    const std::string last = o.out_dir + "/last.safetensors",
                      best_path = o.out_dir + "/best.safetensors",
                      enc_path = o.out_dir + "/encoder.safetensors";
    const data::OverlapTau tau = parse_overlap_tau(o.overlap_tau);

    std::unique_ptr<OverlapModel> m;
    TrainState state;
    state.seed = o.seed;
    state.num_points = o.num_points;
    state.best_metric = "f1";
    bool resumed = false;
    RPF_CHECK(!o.require_resume || path_exists(last), "pretrain: --resume given but ", last,
              " does not exist");
    SafeTensors resume_st;
    if ((o.resume || o.require_resume) && path_exists(last)) {
        m = load_overlap_model(dev, last, &resume_st);
        auto it = resume_st.metadata.find("train_state");
        RPF_CHECK(it != resume_st.metadata.end(), last,
                  ": not a training checkpoint (no train_state)");
        state = train_state_from_json(it->second, last);
        state.best_metric = "f1";
        if (state.num_points <= 0) state.num_points = o.num_points;
        if (!state.preset.empty()) m->spec.preset = state.preset;
        resumed = true;
        if (m->spec.kind != o.encoder.kind)
            std::fprintf(stderr, "rpf pretrain: %s holds a %s encoder; --encoder %s ignored\n",
                         last.c_str(), m->spec.kind.c_str(), o.encoder.kind.c_str());
    } else {
        m = create_overlap_model(dev, o.encoder, o.seed);
    }
    state.preset = m->spec.preset;
    if (state.num_points <= 0)
        state.num_points =
            flow_preset(m->spec.preset.empty() ? "small" : m->spec.preset).num_points;
    const int num_points = state.num_points;
    // The schedule follows the command line (the same command resumes exactly); the stored
    // period is informational.
    const int64_t period =
        o.restart_period > 0 ? o.restart_period : std::max<int64_t>(1, o.steps / 6);
    state.recipe = {{"restart_period", period},       {"lr", o.lr},
                    {"weight_decay", o.weight_decay}, {"batch", o.batch_size},
                    {"overlap_tau", o.overlap_tau},   {"clip", o.clip}};

    ag::AdamW opt(m->params, ops::AdamWConfig{o.lr, 0.9f, 0.999f, 1e-8f, o.weight_decay});
    if (resumed) load_parameters(resume_st, m->params, false, &opt);
    resume_st = SafeTensors();

    data::LoaderOptions lo =
        training_loader_options(o.batch_size, state.seed, o.workers, num_points);
    lo.pipeline.compute_overlap = true;
    lo.pipeline.overlap_tau = tau;
    data::DataLoader train(open_split(o, "train"), lo);
    RPF_CHECK(train.num_batches() > 0, "pretrain: the training split has ", train.size(),
              " objects, fewer than one batch of ", o.batch_size);
    data::LoaderOptions vo = lo.for_validation();
    vo.limit_per_dataset = size_t(std::max(0, o.val_limit));  // as limit_val_samples
    std::unique_ptr<data::DataLoader> val =
        open_validation(o.data_root, o.datasets, o.on_bad, vo, "rpf pretrain");

    BnRecalibrator recal(
        *m->encoder, [&] { return open_split(o, "train"); }, lo, o.bn_recalibrate);

    auto log = open_training_log(o.out_dir, resumed, "rpf pretrain");
    std::fprintf(stderr,
                 "rpf pretrain: %s encoder (%s), %lld parameters, %zu training objects, batch %d, "
                 "%d points, "
                 "lr %.3g cosine restarts every %lld steps, device %s%s\n",
                 m->spec.kind.c_str(), m->encoder_json.c_str(),
                 (long long)m->params.num_parameters(), train.size(), o.batch_size, num_points,
                 o.lr, (long long)period, dev.description().c_str(),
                 resumed ? (", resuming at step " + std::to_string(state.step)).c_str() : "");

    PretrainSummary sum;
    OverlapCounts window;  // training predictions since the last log line
    LoopHooks hooks;
    hooks.step = [&](const data::Batch& b, int64_t step) {
        DeviceBatch db = upload_batch(dev, b);
        Tensor labels = label_tensor(dev, b);
        m->set_seed(step_seed(state.seed, step));
        ag::Tape tape;
        ag::Var feats = m->encoder->encode(tape, db.enc);
        ag::Var logits = m->head->forward(tape, feats);
        ag::Var loss_v = overlap_bce_loss(tape, logits, labels);
        StepResult r;
        r.loss = loss_v->value.item();
        if (!std::isfinite(r.loss)) return r;  // the loop reports it
        std::vector<float> host_logits = logits->value.to_host();
        window += count_overlap(host_logits.data(), b.overlap.data(), host_logits.size());
        tape.backward(loss_v);
        if ((step + 1) % o.log_every == 0 || step + 1 == o.steps) {
            const OverlapMetrics tm = overlap_metrics(window);
            r.log = {{"accuracy", tm.accuracy}, {"f1", tm.f1}, {"positive_rate", tm.positive_rate}};
            window = OverlapCounts();
        }
        return r;
    };
    hooks.lr = [&](int64_t step) { return cosine_restart_lr(o.lr, step, period); };
    hooks.before_validation = [&] { recal.run(dev, *m->encoder, state.step, "rpf pretrain"); };
    if (val)
        hooks.validate = [&] {
            OverlapEval r = evaluate_overlap(*m, *val, 0, false);
            m->set_training(true);
            sum.last_val = r;
            nlohmann::json j = {{"step", state.step}};
            const nlohmann::json e = overlap_eval_json(r);
            for (auto it = e.begin(); it != e.end(); ++it)
                if (it.key() != "counts") j["val_" + it.key()] = it.value();
            *log << j.dump() << "\n";
            log->flush();
            std::fprintf(
                stderr,
                "\nrpf pretrain: step %lld validation: loss %.4f accuracy %.4f precision %.4f "
                "recall %.4f F1 %.4f (%d objects, %.1f%% positive)\n",
                (long long)state.step, r.loss, r.metrics.accuracy, r.metrics.precision,
                r.metrics.recall, r.metrics.f1, r.objects, 100.0 * r.metrics.positive_rate);
            for (const auto& [name, c] : r.per_dataset) {
                const OverlapMetrics dm = overlap_metrics(c);
                std::fprintf(
                    stderr, "    %s: F1 %.4f precision %.4f recall %.4f (%.1f%% positive)\n",
                    name.c_str(), dm.f1, dm.precision, dm.recall, 100.0 * dm.positive_rate);
            }
            if (state.improve(r.metrics.f1))
                save_overlap_model(best_path, *m, nullptr, to_json(state));
        };
    hooks.save_checkpoint = [&] { save_overlap_model(last, *m, &opt, to_json(state)); };
    hooks.finish = [&] {
        save_overlap_model(enc_path, *m, nullptr, to_json(state));
        sum.encoder_path = enc_path;
    };

    const LoopOptions lopt{"rpf pretrain", o.steps, o.ckpt_every, o.val_every,
                           o.log_every,    o.clip,  o.progress};
    m->set_training(true);
    LoopResult lr = run_training_loop(lopt, train, m->params, opt, state, *log, hooks);
    sum.steps_done = lr.steps_done;
    sum.final_loss = lr.loss_ema;
    sum.best_val_f1 = std::isnan(state.best_val) ? -1 : state.best_val;
    sum.seconds = state.wall_seconds;
    return sum;
}

}  // namespace rpf
