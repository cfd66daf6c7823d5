// The shared training loop (see loop.hpp).
#include "model/train/loop.hpp"

#include <sys/resource.h>
#include <sys/stat.h>

#include <chrono>
#include <cmath>
#include <cstdio>

#include "host/progress.hpp"
#include "model/train/run_support.hpp"

namespace rpf {

namespace {
uint64_t splitmix64(uint64_t x) {
    x += 0x9e3779b97f4a7c15ull;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
    return x ^ (x >> 31);
}
constexpr double kLossEma = 0.95;  // smoothing of the loss shown on the bar and in the summary
}  // namespace

ops::RngStream step_stream(uint64_t seed, int64_t step) {
    return ops::RngStream(seed, static_cast<uint64_t>(step) << 32);
}

uint64_t step_seed(uint64_t seed, int64_t step) {
    return splitmix64(splitmix64(seed) ^ static_cast<uint64_t>(step));
}

double process_cpu_seconds() {
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    return double(u.ru_utime.tv_sec) + double(u.ru_stime.tv_sec) +
           1e-6 * double(u.ru_utime.tv_usec + u.ru_stime.tv_usec);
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

data::LoaderOptions training_loader_options(int batch_size, uint64_t seed, int workers,
                                            int num_points) {
    data::LoaderOptions lo;
    lo.batch_size = batch_size;
    lo.seed = seed;
    lo.num_workers = workers;
    lo.shuffle = true;
    lo.drop_last = true;
    lo.keep_samples = false;
    lo.pipeline.num_points = num_points;
    lo.pipeline.train = true;
    return lo;
}

std::unique_ptr<data::DataLoader> open_validation(const std::string& root,
                                                  const std::vector<std::string>& names,
                                                  const std::string& on_bad,
                                                  const data::LoaderOptions& lo,
                                                  const std::string& who) {
    auto ds = open_training_split(root, names, on_bad, "val");
    size_t objects = 0;
    for (const auto& d : ds) objects += d->size();
    if (objects == 0) {
        std::fprintf(stderr, "%s: %s has no objects in a val split; validation skipped\n",
                     who.c_str(), root.c_str());
        return nullptr;
    }
    return std::make_unique<data::DataLoader>(std::move(ds), lo);
}

std::unique_ptr<std::ofstream> open_training_log(const std::string& out_dir, bool resumed,
                                                 const std::string& who) {
    const std::string path = out_dir + "/log.jsonl";
    auto log = std::make_unique<std::ofstream>(path, resumed ? std::ios::app : std::ios::trunc);
    RPF_CHECK(log->good(), who, ": cannot write ", path);
    return log;
}

LoopResult run_training_loop(const LoopOptions& o, data::DataLoader& train, ag::ParamStore& params,
                             ag::AdamW& adamw, TrainState& state, std::ostream& log,
                             const LoopHooks& h) {
    RPF_CHECK(o.log_every >= 1, o.name, ": --log-every must be >= 1");
    RPF_CHECK(h.step && h.lr && h.save_checkpoint, o.name,
              ": the loop needs step, lr and save hooks");
    StopOnSignal stop;
    TrainingStream batches(train, state.step);
    ProgressBar bar(o.name.substr(o.name.find(' ') + 1), o.steps, "step");
    const auto t0 = std::chrono::steady_clock::now();
    const double cpu0 = process_cpu_seconds(), wall_before = state.wall_seconds,
                 cpu_before = state.cpu_seconds;
    auto account = [&]() {
        state.wall_seconds =
            wall_before +
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        state.cpu_seconds = cpu_before + (process_cpu_seconds() - cpu0);
    };
    auto save = [&]() {
        account();
        h.save_checkpoint();
    };
    auto validate = [&]() {
        if (h.validate) h.validate();
    };
    LoopResult r;
    const int64_t start = state.step;
    while (state.step < o.steps && !stop.requested()) {
        data::Batch b;
        batches.next(b);
        params.zero_grad();
        StepResult sr = h.step(b, state.step);
        RPF_CHECK(std::isfinite(sr.loss), o.name, ": loss became ", sr.loss, " at step ",
                  state.step, " (lower --lr); the last checkpoint is intact");
        const float lr = h.lr(state.step);
        const double gnorm = adamw.step(lr, o.clip);
        if (h.after_update) h.after_update();
        ++state.step;
        r.loss_ema =
            state.step == start + 1 ? sr.loss : kLossEma * r.loss_ema + (1 - kLossEma) * sr.loss;
        if (state.step % o.log_every == 0 || state.step == o.steps) {
            account();
            nlohmann::json j = {{"step", state.step},
                                {"epoch", batches.epoch()},
                                {"loss", sr.loss},
                                {"loss_ema", r.loss_ema},
                                {"lr", lr},
                                {"grad_norm", gnorm},
                                {"steps_per_s", bar.rate()},
                                {"wall_s", state.wall_seconds},
                                {"cpu_s", state.cpu_seconds}};
            for (auto it = sr.log.begin(); it != sr.log.end(); ++it) j[it.key()] = it.value();
            log << j.dump() << "\n";
            log.flush();
        }
        if (o.progress) {
            char extra[96];
            std::snprintf(extra, sizeof(extra), "loss %.4f lr %.2g", r.loss_ema, lr);
            bar.update(state.step, extra);
        }
        const bool val_now =
            o.val_every > 0 && state.step % o.val_every == 0 && state.step < o.steps;
        if (val_now) {
            if (h.before_validation) h.before_validation();
            validate();
        }
        if (o.ckpt_every > 0 && state.step % o.ckpt_every == 0 && state.step < o.steps) save();
        if (h.step_end) {
            account();
            h.step_end(state.step);
        }
    }
    r.interrupted = stop.requested();
    if (!r.interrupted && h.before_validation) h.before_validation();
    save();
    if (!r.interrupted) {
        validate();
        save();  // the best score of the final validation
        if (h.finish) h.finish();
    }
    r.steps_done = state.step;
    r.seconds = bar.elapsed_s();
    if (o.progress) {
        char s[160];
        std::snprintf(s, sizeof(s), "%sloss %.6f, checkpoint written",
                      r.interrupted ? "interrupted, " : "", r.loss_ema);
        bar.finish(s);
    }
    RPF_CHECK(!r.interrupted, o.name, ": interrupted at step ", state.step,
              "; the checkpoint is saved, resume with the same command");
    return r;
}

}  // namespace rpf
