// Encoder pretraining loop, overlap checkpoints, evaluation and overlap prediction on part
// files (see pretrainer.hpp).
#include "model/train/pretrainer.hpp"

#include <sys/stat.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "datasets/mesh_io.hpp"
#include "host/file_io.hpp"
#include "host/progress.hpp"
#include "model/train/bn_recalibration.hpp"
#include "model/io/bundle.hpp"
#include "model/io/checkpoint.hpp"
#include "model/flow/config.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/train/run_support.hpp"
#include "model/train/trainer.hpp"

namespace rpf {

namespace {

nlohmann::json parse_meta_json(const SafeTensors& st, const char* key) {
    auto it = st.metadata.find(key);
    RPF_CHECK(it != st.metadata.end(), st.source, ": no '", key, "' entry in __metadata__");
    try {
        return nlohmann::json::parse(it->second);
    } catch (const std::exception& e) {
        throw Error(st.source + ": __metadata__ '" + key + "' is not valid JSON: " + e.what());
    }
}

// BCE with logits of one point, as F.binary_cross_entropy_with_logits (stable form).
double bce_point(double x, double y) {
    return std::max(x, 0.0) - x * y + std::log1p(std::exp(-std::fabs(x)));
}

// ptv3: `cfg` (from a checkpoint) or the preset when null.
std::unique_ptr<OverlapModel> build_model(Device& dev, const EncoderSpec& spec, int mlp_out,
                                          const Ptv3Config* cfg, uint64_t seed) {
    auto m = std::make_unique<OverlapModel>();
    m->spec = spec;
    if (spec.kind == "mlp") {
        RPF_CHECK(mlp_out > 0 && spec.mlp_hidden > 0,
                  "pretrain: MLP encoder widths must be positive");
        auto enc = std::make_unique<MlpEncoder>(dev, m->params, mlp_out, spec.mlp_hidden, seed + 1);
        m->encoder_json = enc->config_json();
        m->config_json = enc->config_json();
        m->encoder = std::move(enc);
    } else if (spec.kind == "ptv3") {
        const Ptv3Config c = cfg ? *cfg
                             : !spec.ptv3_config_json.empty()
                                 ? ptv3_config_from_json(spec.ptv3_config_json, "pretrain")
                                 : ptv3_preset(spec.preset);
        auto enc = std::make_unique<Ptv3Encoder>(dev, m->params, c, "encoder.", seed + 1);
        m->encoder_json = enc->config_json();
        m->config_json = ptv3_config_to_json(c);
        m->encoder = std::move(enc);
    } else {
        throw Error("pretrain: unknown encoder '" + spec.kind + "' (valid: mlp, ptv3)");
    }
    m->head = std::make_unique<OverlapHead>(dev, m->params, m->encoder->out_dim(), seed + 2);
    return m;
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

void OverlapModel::set_training(bool training) { encoder->set_training(training); }

void OverlapModel::set_seed(uint64_t seed) {
    if (auto* p = dynamic_cast<Ptv3Encoder*>(encoder.get())) p->set_seed(seed);
}

void OverlapModel::set_deterministic(bool on) {
    if (auto* p = dynamic_cast<Ptv3Encoder*>(encoder.get())) p->set_deterministic(on);
}

std::unique_ptr<OverlapModel> create_overlap_model(Device& dev, const EncoderSpec& spec,
                                                   uint64_t seed) {
    int mlp_out = 0;
    if (spec.kind == "mlp") mlp_out = flow_preset(spec.preset).in_dim;
    return build_model(dev, spec, mlp_out, nullptr, seed);
}

std::unique_ptr<OverlapModel> load_overlap_model(Device& dev, const std::string& path,
                                                 SafeTensors* keep) {
    SafeTensors st = read_safetensors(path);
    RPF_CHECK(
        st.contains("overlap_head.0.weight"), path,
        ": not an overlap checkpoint (no tensor 'overlap_head.0.weight'; `rpf pretrain` writes "
        "DIR/encoder.safetensors, DIR/last.safetensors and DIR/best.safetensors)");
    nlohmann::json ej = parse_meta_json(st, "encoder");
    EncoderSpec spec;
    spec.kind = ej.value("kind", "");
    spec.preset = ej.value("preset", "");
    int mlp_out = 0;
    if (spec.kind == "mlp") {
        mlp_out = ej.value("out_dim", 0);
        spec.mlp_hidden = ej.value("hidden", 0);
        RPF_CHECK(mlp_out > 0 && spec.mlp_hidden > 0, path,
                  ": MLP encoder metadata lacks out_dim/hidden: ", ej.dump());
    }
    std::unique_ptr<OverlapModel> m;
    if (spec.kind == "ptv3") {
        const Ptv3Config cfg = ptv3_config_from_file(st);
        m = build_model(dev, spec, 0, &cfg, 0);
    } else {
        m = build_model(dev, spec, mlp_out, nullptr, 0);
    }
    load_parameters(st, m->params, /*strict=*/false);
    std::set<std::string> known;
    for (const auto& p : m->params.all()) known.insert(p->name);
    for (const auto& name : m->encoder->load_buffers(st)) known.insert(name);
    for (const auto& [name, t] : st.tensors) {
        if (known.count(name) || name.rfind("optimizer.", 0) == 0) continue;
        throw Error(path + ": unexpected tensor '" + name + "' (shape " + shape_str(t.shape) +
                    ") that the " + spec.kind + " overlap model does not have");
    }
    if (keep) *keep = std::move(st);
    return m;
}

void save_overlap_model(const std::string& path, const OverlapModel& m, ag::AdamW* opt,
                        const std::string& train_state_json) {
    std::map<std::string, StTensor> tensors;
    const auto& ps = m.params.all();
    for (size_t i = 0; i < ps.size(); ++i) {
        const auto& p = ps[i];
        tensors[p->name] = st_from_f32(p->value.shape(), p->value.to_host());
        if (opt) {
            tensors["optimizer.exp_avg." + p->name] =
                st_from_f32(p->value.shape(), opt->moment1(i).to_host());
            tensors["optimizer.exp_avg_sq." + p->name] =
                st_from_f32(p->value.shape(), opt->moment2(i).to_host());
        }
    }
    for (auto& [name, t] : m.encoder->buffers()) tensors[name] = std::move(t);
    nlohmann::json head = {{"in_dim", m.head->in_dim()}, {"hidden", kOverlapHeadHidden}};
    std::map<std::string, std::string> meta = {{"format", "pt"},
                                               {"encoder", m.encoder_json},
                                               {"config", m.config_json},
                                               {"overlap_head", head.dump()}};
    if (!train_state_json.empty()) meta["train_state"] = train_state_json;
    if (opt) meta["optimizer_step"] = std::to_string(opt->step_count());
    write_safetensors(path, tensors, meta);
}

std::vector<float> overlap_logits(OverlapModel& m, const DeviceBatch& db) {
    ag::Tape tape;
    tape.enabled = false;
    ag::Var feats = m.encoder->encode(tape, db.enc);
    return m.head->forward(tape, feats)->value.to_host();
}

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
        {"counts", {{"tp", r.counts.tp}, {"fp", r.counts.fp}, {"tn", r.counts.tn},
                    {"fn", r.counts.fn}}}};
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

float cosine_restart_lr(float base, int64_t step, int64_t period) {
    RPF_CHECK(period >= 1, "lr schedule: the restart period must be >= 1, got ", period);
    const double tc = double(step % period);
    return static_cast<float>(base * 0.5 * (1.0 + std::cos(M_PI * tc / double(period))));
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
    std::mt19937_64 rng(o.seed);
    int64_t step = 0;
    double best_f1 = -1;
    int num_points = o.num_points;
    bool resumed = false;
    RPF_CHECK(!o.require_resume || path_exists(last), "pretrain: --resume given but ", last,
              " does not exist");
    SafeTensors resume_st;
    if ((o.resume || o.require_resume) && path_exists(last)) {
        m = load_overlap_model(dev, last, &resume_st);
        auto ts = parse_meta_json(resume_st, "train_state");
        step = ts.at("step").get<int64_t>();
        best_f1 = ts.value("best_val_f1", -1.0);
        num_points = ts.value("num_points", num_points);
        std::istringstream(ts.at("rng").get<std::string>()) >> rng;
        m->spec.preset = ts.value("preset", m->spec.preset);
        resumed = true;
        if (m->spec.kind != o.encoder.kind)
            std::fprintf(stderr, "rpf pretrain: %s holds a %s encoder; --encoder %s ignored\n",
                         last.c_str(), m->spec.kind.c_str(), o.encoder.kind.c_str());
    } else {
        m = create_overlap_model(dev, o.encoder, o.seed);
    }
    if (num_points <= 0)
        num_points = flow_preset(m->spec.preset.empty() ? "small" : m->spec.preset).num_points;
    // The schedule follows the command line (the same command resumes exactly); the stored
    // period is informational.
    const int64_t period =
        o.restart_period > 0 ? o.restart_period : std::max<int64_t>(1, o.steps / 6);

    ag::AdamW opt(m->params, ops::AdamWConfig{o.lr, 0.9f, 0.999f, 1e-8f, o.weight_decay});
    if (resumed) load_parameters(resume_st, m->params, false, &opt);
    resume_st = SafeTensors();

    data::LoaderOptions lo;
    lo.batch_size = o.batch_size;
    lo.seed = o.seed;
    lo.num_workers = o.workers;
    lo.shuffle = true;
    lo.drop_last = true;
    lo.keep_samples = false;
    lo.pipeline.num_points = num_points;
    lo.pipeline.train = true;  // random scale, global and per-part rotations, as the official run
    lo.pipeline.compute_overlap = true;
    lo.pipeline.overlap_tau = tau;
    data::DataLoader train(open_split(o, "train"), lo);
    RPF_CHECK(train.num_batches() > 0, "pretrain: the training split has ", train.size(),
              " objects, fewer than one batch of ", o.batch_size);
    data::LoaderOptions vo = lo.for_validation();
    vo.limit_per_dataset = size_t(std::max(0, o.val_limit));  // as limit_val_samples
    std::unique_ptr<data::DataLoader> val;
    try {
        val = std::make_unique<data::DataLoader>(open_split(o, "val"), vo);
        if (val->size() == 0) val.reset();
    } catch (const Error& e) {
        std::fprintf(stderr, "rpf pretrain: no validation split (%s); validation skipped\n",
                     e.what());
    }

    BnRecalibrator recal(*m->encoder, [&] { return open_split(o, "train"); }, lo,
                         o.bn_recalibrate);
    auto recalibrate = [&]() { recal.run(dev, *m->encoder, step, "rpf pretrain"); };

    std::ofstream log(o.out_dir + "/log.jsonl", resumed ? std::ios::app : std::ios::trunc);
    RPF_CHECK(log.good(), "pretrain: cannot write ", o.out_dir, "/log.jsonl");
    std::fprintf(stderr,
                 "rpf pretrain: %s encoder (%s), %lld parameters, %zu training objects, batch %d, "
                 "%d points, "
                 "lr %.3g cosine restarts every %lld steps, device %s%s\n",
                 m->spec.kind.c_str(), m->encoder_json.c_str(),
                 (long long)m->params.num_parameters(), train.size(), o.batch_size, num_points,
                 o.lr, (long long)period, dev.description().c_str(),
                 resumed ? (", resuming at step " + std::to_string(step)).c_str() : "");

    auto train_state = [&](bool with_rng) {
        nlohmann::json ts = {{"step", step},
                             {"best_val_f1", best_f1},
                             {"num_points", num_points},
                             {"preset", m->spec.preset},
                             {"seed", o.seed},
                             {"restart_period", period},
                             {"lr", o.lr},
                             {"weight_decay", o.weight_decay},
                             {"batch", o.batch_size},
                             {"overlap_tau", o.overlap_tau}};
        if (with_rng) {
            std::ostringstream rs;
            rs << rng;
            ts["rng"] = rs.str();
        }
        return ts.dump();
    };
    PretrainSummary sum;
    auto validate = [&]() {
        if (!val) return;
        OverlapEval r = evaluate_overlap(*m, *val, 0, false);
        m->set_training(true);
        sum.last_val = r;
        nlohmann::json j = {{"step", step}};
        const nlohmann::json e = overlap_eval_json(r);
        for (auto it = e.begin(); it != e.end(); ++it)
            if (it.key() != "counts") j["val_" + it.key()] = it.value();
        log << j.dump() << "\n";
        log.flush();
        std::fprintf(stderr,
                     "\nrpf pretrain: step %lld validation: loss %.4f accuracy %.4f precision %.4f "
                     "recall %.4f F1 %.4f (%d objects, %.1f%% positive)\n",
                     (long long)step, r.loss, r.metrics.accuracy, r.metrics.precision,
                     r.metrics.recall, r.metrics.f1, r.objects, 100.0 * r.metrics.positive_rate);
        for (const auto& [name, c] : r.per_dataset) {
            const OverlapMetrics dm = overlap_metrics(c);
            std::fprintf(stderr, "    %s: F1 %.4f precision %.4f recall %.4f (%.1f%% positive)\n",
                         name.c_str(), dm.f1, dm.precision, dm.recall, 100.0 * dm.positive_rate);
        }
        if (r.metrics.f1 > best_f1) {
            best_f1 = r.metrics.f1;
            save_overlap_model(best_path, *m, nullptr, train_state(false));
        }
    };

    StopOnSignal stop;
    m->set_training(true);
    TrainingStream batches(train, step);
    const int64_t start_step = step;
    ProgressBar bar("pretrain", o.steps, "step");
    const auto t_start = std::chrono::steady_clock::now();
    auto steps_per_s = [&]() {
        const double s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
        return s > 0 ? double(step - start_step) / s : 0.0;
    };
    double loss_ema = 0;
    OverlapCounts window;
    while (step < o.steps && !stop.requested()) {
        data::Batch b;
        batches.next(b);
        DeviceBatch db = upload_batch(dev, b);
        Tensor labels = label_tensor(dev, b);
        m->set_seed(rng());
        m->params.zero_grad();
        ag::Tape tape;
        ag::Var feats = m->encoder->encode(tape, db.enc);
        ag::Var logits = m->head->forward(tape, feats);
        ag::Var loss_v = overlap_bce_loss(tape, logits, labels);
        const double loss = loss_v->value.item();
        RPF_CHECK(std::isfinite(loss), "pretrain: loss became ", loss, " at step ", step,
                  " (lower --lr); the last checkpoint is intact");
        std::vector<float> host_logits = logits->value.to_host();
        window += count_overlap(host_logits.data(), b.overlap.data(), host_logits.size());
        tape.backward(loss_v);
        const float lr = cosine_restart_lr(o.lr, step, period);
        const double gnorm = opt.step(lr, o.clip);
        ++step;
        loss_ema = step == start_step + 1 ? loss : 0.95 * loss_ema + 0.05 * loss;
        sum.final_loss = loss_ema;
        if (step % o.log_every == 0 || step == o.steps) {
            OverlapMetrics tm = overlap_metrics(window);
            nlohmann::json j = {{"step", step},
                                {"epoch", batches.epoch()},
                                {"loss", loss},
                                {"loss_ema", loss_ema},
                                {"accuracy", tm.accuracy},
                                {"f1", tm.f1},
                                {"positive_rate", tm.positive_rate},
                                {"lr", lr},
                                {"grad_norm", gnorm},
                                {"steps_per_s", steps_per_s()}};
            log << j.dump() << "\n";
            log.flush();
            window = OverlapCounts();
        }
        if (o.progress) {
            char extra[96];
            std::snprintf(extra, sizeof(extra), "loss %.4f lr %.2g", loss_ema, lr);
            bar.update(step, extra);
        }
        const bool val_now = o.val_every > 0 && step % o.val_every == 0 && step < o.steps;
        if (val_now) recalibrate();  // before the checkpoint, so a resume sees the same
        if (o.ckpt_every > 0 && step % o.ckpt_every == 0)
            save_overlap_model(last, *m, &opt, train_state(true));
        if (val_now) validate();
    }
    if (!stop.requested()) recalibrate();
    save_overlap_model(last, *m, &opt, train_state(true));
    if (!stop.requested()) {
        validate();
        save_overlap_model(last, *m, &opt, train_state(true));  // best_val_f1 updated
        save_overlap_model(enc_path, *m, nullptr, train_state(false));
        sum.encoder_path = enc_path;
    }
    sum.steps_done = step;
    sum.best_val_f1 = best_f1;
    sum.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
    if (o.progress)
        bar.finish(std::string(stop.requested() ? "interrupted, " : "") + "loss " + std::to_string(loss_ema) +
                   ", checkpoint " + last);
    RPF_CHECK(!stop.requested(), "pretrain: interrupted at step ", step, "; ", last,
              " is saved, resume with the same command");
    return sum;
}

// ------------------------------------------------------------------ rpf train --encoder-ckpt
EncoderCheckpointInfo encoder_checkpoint_info(const SafeTensors& st) {
    nlohmann::json ej = parse_meta_json(st, "encoder");
    EncoderCheckpointInfo info;
    info.kind = ej.value("kind", "");
    info.out_dim = ej.value("out_dim", 0);
    info.hidden = ej.value("hidden", 0);
    RPF_CHECK(!info.kind.empty(), st.source, ": encoder metadata has no kind: ", ej.dump());
    if (info.kind == "ptv3") info.out_dim = ptv3_config_from_file(st).out_channels();
    return info;
}

std::string flow_encoder_json(const SafeTensors& st) {
    EncoderCheckpointInfo info = encoder_checkpoint_info(st);
    if (info.kind == "mlp") {
        RPF_CHECK(info.out_dim > 0 && info.hidden > 0, st.source,
                  ": MLP encoder metadata lacks out_dim/hidden");
        return nlohmann::json({{"kind", "mlp"}, {"out_dim", info.out_dim}, {"hidden", info.hidden}})
            .dump();
    }
    RPF_CHECK(info.kind == "ptv3", st.source, ": encoder kind '", info.kind,
              "' is not supported (valid: mlp, ptv3)");
    nlohmann::json cfg = nlohmann::json::parse(ptv3_config_to_json(ptv3_config_from_file(st)));
    return nlohmann::json({{"kind", "ptv3"}, {"config", cfg}}).dump();
}

size_t load_pretrained_encoder(const SafeTensors& st, ModelBundle& m) {
    PointEncoder& enc = m.rf->mutable_encoder();
    if (auto* p = dynamic_cast<Ptv3Encoder*>(&enc)) {
        p->load_weights(st);
        return p->parameter_names().size() + p->buffer_names().size();
    }
    RPF_CHECK(enc.kind() == "mlp", st.source, ": cannot load into a ", enc.kind(), " encoder");
    return load_encoder_weights(st, m.params);
}

size_t load_encoder_weights(const SafeTensors& st, ag::ParamStore& params) {
    const std::string fe = "feature_extractor.";
    size_t copied = 0;
    for (const auto& p : params.all()) {
        const std::string& n = p->name;
        std::vector<std::string> names;
        if (n.rfind("encoder.", 0) == 0)
            names = {n, fe + n};
        else if (n.rfind(fe + "encoder.", 0) == 0)
            names = {n, n.substr(fe.size())};
        else
            continue;
        const StTensor* t = nullptr;
        for (const auto& c : names)
            if (st.contains(c)) {
                t = &st.get(c);
                break;
            }
        RPF_CHECK(t != nullptr, st.source, ": encoder tensor '", names[0],
                  "' is missing (expected shape ", shape_str(p->value.shape()), ")");
        RPF_CHECK(t->shape == p->value.shape(), st.source, ": encoder tensor '", names[0],
                  "' has shape ", shape_str(t->shape), ", the model expects ",
                  shape_str(p->value.shape()));
        std::vector<float> v = st_to_f32(*t, st.source + ": " + names[0]);
        for (float x : v)
            RPF_CHECK(std::isfinite(x), st.source, ": tensor '", names[0], "' holds NaN or Inf");
        p->value.write_host(v);
        ++copied;
    }
    RPF_CHECK(copied > 0, st.source, ": the model has no encoder parameters to load");
    return copied;
}

// ------------------------------------------------------------------ rpf overlap
void overlap_colour(float p, uint8_t rgb[3]) {
    const float q = std::min(1.0f, std::max(0.0f, std::isfinite(p) ? p : 0.0f));
    rgb[0] = static_cast<uint8_t>(std::lround(255.0f * q));
    rgb[1] = 0;
    rgb[2] = static_cast<uint8_t>(255 - rgb[0]);
}

std::string encode_overlap_ply(const float* xyz, const float* normals, const float* prob,
                               size_t n) {
    std::ostringstream h;
    h << "ply\nformat binary_little_endian 1.0\n"
      << "comment rpf overlap: predicted overlap probability, colour blue (0) to red (1)\n"
      << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n";
    if (normals) h << "property float nx\nproperty float ny\nproperty float nz\n";
    h << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      << "property float overlap_probability\nend_header\n";
    std::string out = h.str();
    const size_t stride = (normals ? 6 : 3) * 4 + 3 + 4;
    const size_t base = out.size();
    out.resize(base + n * stride);
    char* w = &out[base];
    for (size_t i = 0; i < n; ++i) {
        std::memcpy(w, xyz + 3 * i, 12), w += 12;
        if (normals) std::memcpy(w, normals + 3 * i, 12), w += 12;
        uint8_t rgb[3];
        overlap_colour(prob[i], rgb);
        std::memcpy(w, rgb, 3), w += 3;
        std::memcpy(w, prob + i, 4), w += 4;
    }
    return out;
}

std::vector<PartOverlap> predict_overlap_files(Device& dev, const std::string& ckpt,
                                               const std::vector<std::string>& parts_in,
                                               const std::string& out_dir,
                                               const OverlapFilesOptions& opt) {
    namespace fs = std::filesystem;
    std::vector<std::string> files = parts_in;
    if (files.size() == 1 && fs::is_directory(files[0])) files = data::list_part_files(files[0]);
    RPF_CHECK(files.size() >= 2, "overlap: at least 2 part files are needed, got ", files.size());
    RPF_CHECK(files.size() <= static_cast<size_t>(data::kMaxParts), "overlap: at most ",
              data::kMaxParts, " parts are supported, got ", files.size());
    SafeTensors st;
    auto m = load_overlap_model(dev, ckpt, &st);
    int n = opt.num_points;
    if (n <= 0) {
        n = data::kNumPoints;
        if (auto it = st.metadata.find("train_state"); it != st.metadata.end())
            n = nlohmann::json::parse(it->second).value("num_points", n);
    }
    RPF_CHECK(n >= int(files.size()) * 3, "overlap: --num-points ", n, " is too small for ",
              files.size(), " parts");
    data::ObjectData obj = data::load_part_files(files);
    for (size_t p = 0; p < obj.parts.size(); ++p)
        RPF_CHECK(obj.parts[p].num_vertices() >= 3, files[p],
                  ": a part needs at least 3 points, this one has ", obj.parts[p].num_vertices());
    data::Sample s =
        data::make_sample(obj, data::PipelineOptions::for_assembly(n), data::UpAxis::Y, opt.seed);
    data::Batch b = data::collate({s}, true);
    DeviceBatch db = upload_batch(dev, b);
    m->set_training(false);
    m->set_seed(opt.seed);
    m->set_deterministic(opt.deterministic);
    std::vector<float> logits = overlap_logits(*m, db);

    mkdir(out_dir.c_str(), 0755);
    RPF_CHECK(path_exists(out_dir), "overlap: cannot create output folder ", out_dir);
    std::vector<PartOverlap> res;
    nlohmann::json j;
    j["checkpoint"] = ckpt;
    j["num_points"] = n;
    j["seed"] = opt.seed;
    j["colour"] = "blue (probability 0) to red (1); PLY property overlap_probability";
    j["parts"] = nlohmann::json::array();
    size_t off = 0;
    for (size_t p = 0; p < files.size(); ++p) {
        const size_t np = static_cast<size_t>(s.points_per_part[p]);
        std::vector<float> xyz(3 * np), nrm, prob(np);
        data::input_to_file(s, int(p), &s.pointclouds[3 * off], np, xyz.data());
        if (s.has_normals) {
            // Directions through the same affine map: f(x + n) - f(x), renormalised.
            std::vector<float> tip(3 * np), tip_file(3 * np);
            for (size_t i = 0; i < 3 * np; ++i)
                tip[i] = s.pointclouds[3 * off + i] + s.normals[3 * off + i];
            data::input_to_file(s, int(p), tip.data(), np, tip_file.data());
            nrm.resize(3 * np);
            for (size_t i = 0; i < np; ++i) {
                double d[3], len = 0;
                for (int k = 0; k < 3; ++k)
                    d[k] = tip_file[3 * i + k] - xyz[3 * i + k], len += d[k] * d[k];
                len = std::sqrt(len);
                for (int k = 0; k < 3; ++k) nrm[3 * i + k] = len > 0 ? float(d[k] / len) : 0.0f;
            }
        }
        PartOverlap po;
        po.file = files[p];
        po.points = static_cast<int64_t>(np);
        double sum = 0;
        int64_t above = 0;
        for (size_t i = 0; i < np; ++i) {
            prob[i] = overlap_probability(logits[off + i]);
            sum += prob[i];
            above += prob[i] > 0.5f;
        }
        po.mean_probability = np ? sum / double(np) : 0.0;
        po.fraction_above_half = np ? double(above) / double(np) : 0.0;
        po.ply =
            out_dir + "/" + std::to_string(p) + "_" + fs::path(files[p]).stem().string() + ".ply";
        data::atomic_write_file(
            po.ply,
            encode_overlap_ply(xyz.data(), nrm.empty() ? nullptr : nrm.data(), prob.data(), np));
        j["parts"].push_back({{"file", po.file},
                              {"ply", po.ply},
                              {"points", po.points},
                              {"mean_probability", po.mean_probability},
                              {"fraction_above_0.5", po.fraction_above_half}});
        res.push_back(po);
        off += np;
    }
    data::atomic_write_file(out_dir + "/overlap.json", j.dump(2) + "\n");
    return res;
}

}  // namespace rpf
