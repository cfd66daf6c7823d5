// BatchNorm recalibration (see bn_recalibration.hpp). The encoder updates its running
// statistics as r <- (1 - m) r + m b with the official m; starting each batch from r = 0 makes
// the update leave m b, from which b is read back exactly up to one rounding.
#include "model/train/bn_recalibration.hpp"

#include <chrono>
#include <cstdio>
#include <cstring>

#include "host/error.hpp"
#include "host/ops/norm.hpp"
#include "host/safetensors.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/flow/rectified_flow.hpp"

namespace rpf {
namespace {

bool is_stat(const std::string& name) {
    auto ends = [&](const char* s) {
        const size_t n = std::strlen(s);
        return name.size() >= n && name.compare(name.size() - n, n, s) == 0;
    };
    return ends(".running_mean") || ends(".running_var");
}

StTensor f32_like(const StTensor& t, const std::vector<double>& v) {
    std::vector<float> f(v.begin(), v.end());
    return st_from_f32(t.shape, f);
}

}  // namespace

BnRecalibration recalibrate_batch_norm(Device& dev, PointEncoder& enc,
                                       const std::function<bool(data::Batch&)>& next, int batches) {
    BnRecalibration r;
    std::map<std::string, StTensor> saved = enc.buffers();
    bool any = false;
    for (const auto& [name, t] : saved) any = any || is_stat(name);
    if (!any || batches <= 0) return r;
    const auto t0 = std::chrono::steady_clock::now();

    const bool was_training = enc.training();
    const bool was_det = enc.deterministic();
    enc.set_training(true);
    enc.set_deterministic(true);

    SafeTensors zero;
    zero.source = "BatchNorm recalibration";
    std::map<std::string, std::vector<double>> sum;
    for (const auto& [name, t] : saved) {
        if (is_stat(name)) {
            sum[name].assign(size_t(t.numel()), 0.0);
            zero.tensors[name] = f32_like(t, sum[name]);
        } else {
            zero.tensors[name] = t;
        }
    }
    const double m = ops::kPtv3BnMomentum;
    try {
        data::Batch b;
        while (r.batches < batches && next(b)) {
            enc.load_buffers(zero);
            DeviceBatch db = upload_batch(dev, b);
            ag::Tape tape;
            tape.enabled = false;
            enc.encode(tape, db.enc);
            for (const auto& [name, t] : enc.buffers()) {
                if (!is_stat(name)) continue;
                const std::vector<float> v = st_to_f32(t, name);
                std::vector<double>& s = sum.at(name);
                for (size_t i = 0; i < v.size(); ++i) s[i] += double(v[i]) / m;
            }
            ++r.batches;
            r.points += int64_t(b.B) * b.N;
        }
    } catch (...) {
        SafeTensors back;
        back.tensors = saved;
        enc.load_buffers(back);
        enc.set_training(was_training);
        enc.set_deterministic(was_det);
        throw;
    }
    SafeTensors out;
    out.source = "BatchNorm recalibration";
    for (const auto& [name, t] : saved) {
        if (is_stat(name) && r.batches > 0) {
            std::vector<double> avg = sum.at(name);
            for (double& x : avg) x /= r.batches;
            out.tensors[name] = f32_like(t, avg);
        } else {
            out.tensors[name] = t;  // num_batches_tracked as it was
        }
    }
    enc.load_buffers(out);
    enc.set_training(was_training);
    enc.set_deterministic(was_det);
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return r;
}

BnRecalibrator::BnRecalibrator(
    const PointEncoder& enc,
    const std::function<std::vector<std::shared_ptr<data::Dataset>>()>& train_split,
    const data::LoaderOptions& lo, int batches)
    : batches_(batches) {
    if (batches <= 0 || enc.buffers().empty()) return;
    data::LoaderOptions ro = lo;
    ro.num_workers = 0;
    ro.seed = lo.seed ^ 0x626e2d726563616cull;  // "bn-recal"
    loader_ = std::make_unique<data::DataLoader>(train_split(), ro);
}

void BnRecalibrator::run(Device& dev, PointEncoder& enc, int64_t step, const char* who) {
    if (!loader_) return;
    loader_->start_epoch(uint64_t(step));
    BnRecalibration r = recalibrate_batch_norm(
        dev, enc, [&](data::Batch& b) { return loader_->next(b); }, batches_);
    std::fprintf(stderr,
                 "\n%s: BatchNorm statistics recomputed over %d batches (%lld points, %.1f s)\n",
                 who, r.batches, (long long)r.points, r.seconds);
}

}  // namespace rpf
