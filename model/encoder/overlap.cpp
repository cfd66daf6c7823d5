// Overlap head, BCE loss and binary metrics (see overlap.hpp).
#include "model/encoder/overlap.hpp"

#include <cmath>
#include <random>

#include "host/autograd_ops.hpp"
#include "host/ops/loss.hpp"

namespace rpf {

namespace {
// nn.init.xavier_uniform_: U(-a, a), a = sqrt(6 / (fan_in + fan_out)).
std::vector<float> xavier_uniform(int fan_out, int fan_in, std::mt19937_64& rng) {
    const float a = std::sqrt(6.0f / static_cast<float>(fan_in + fan_out));
    std::uniform_real_distribution<float> u(-a, a);
    std::vector<float> w(static_cast<size_t>(fan_out) * fan_in);
    for (auto& x : w) x = u(rng);
    return w;
}
}  // namespace

std::vector<std::string> OverlapHead::param_names(const std::string& p) {
    return {p + "norm.weight",           p + "norm.bias",
            p + "overlap_head.0.weight", p + "overlap_head.0.bias",
            p + "overlap_head.2.weight", p + "overlap_head.2.bias"};
}

OverlapHead::OverlapHead(Device& dev, ag::ParamStore& ps, int in_dim, uint64_t seed,
                         const std::string& prefix)
    : params_(ps), in_dim_(in_dim), prefix_(prefix) {
    RPF_CHECK(in_dim > 0, "overlap head: feature width must be positive, got ", in_dim);
    std::mt19937_64 rng(seed ^ 0x6f7665726c6170ull);
    const int h = kOverlapHeadHidden;
    ps.add(prefix + "norm.weight", Tensor::full(dev, {in_dim}, 1.0f));
    ps.add(prefix + "norm.bias", Tensor::zeros(dev, {in_dim}));
    ps.add(prefix + "overlap_head.0.weight",
           Tensor::from_host(dev, {h, in_dim}, xavier_uniform(h, in_dim, rng)));
    ps.add(prefix + "overlap_head.0.bias", Tensor::zeros(dev, {h}));
    ps.add(prefix + "overlap_head.2.weight",
           Tensor::from_host(dev, {1, h}, xavier_uniform(1, h, rng)));
    ps.add(prefix + "overlap_head.2.bias", Tensor::zeros(dev, {1}));
}

ag::Var OverlapHead::forward(ag::Tape& tape, const ag::Var& feats) const {
    RPF_CHECK(feats->value.ndim() == 2 && feats->value.size(1) == in_dim_,
              "overlap head: features must be (T, ", in_dim_, "), got ", feats->value.describe());
    auto p = [&](const char* n) { return params_.get(prefix_ + n); };
    ag::Var x = ag::layer_norm(tape, feats, p("norm.weight"), p("norm.bias"), 1e-5f);
    x = ag::linear(tape, x, p("overlap_head.0.weight"), p("overlap_head.0.bias"));
    x = ag::activation(tape, ops::Act::kRelu, x);
    return ag::linear(tape, x, p("overlap_head.2.weight"), p("overlap_head.2.bias"));
}

ag::Var overlap_bce_loss(ag::Tape& tape, const ag::Var& logits, const Tensor& labels) {
    RPF_CHECK(labels.shape() == logits->value.shape(), "overlap loss: labels ", labels.describe(),
              " do not match the logits ", logits->value.describe());
    ag::Var out = ag::constant(ops::bce_with_logits_fwd(logits->value, labels));
    if (tape.needs({&logits}))
        tape.record(out, [logits, labels](const Tensor& g) {
            ag::accumulate(*logits, ops::bce_with_logits_bwd(logits->value, labels, g));
        });
    return out;
}

OverlapCounts& OverlapCounts::operator+=(const OverlapCounts& o) {
    tp += o.tp, fp += o.fp, tn += o.tn, fn += o.fn;
    return *this;
}

float overlap_probability(float logit) { return 1.0f / (1.0f + std::exp(-logit)); }

OverlapCounts count_overlap(const float* logits, const uint8_t* labels, size_t n) {
    OverlapCounts c;
    for (size_t i = 0; i < n; ++i) {
        const bool pred = overlap_probability(logits[i]) > 0.5f;
        const bool pos = labels[i] != 0;
        if (pred && pos) ++c.tp;
        else if (pred) ++c.fp;
        else if (pos) ++c.fn;
        else ++c.tn;
    }
    return c;
}

OverlapMetrics overlap_metrics(const OverlapCounts& c) {
    auto ratio = [](double a, double b) { return b > 0 ? a / b : 0.0; };
    OverlapMetrics m;
    m.points = c.total();
    m.accuracy = ratio(double(c.tp + c.tn), double(m.points));
    m.precision = ratio(double(c.tp), double(c.tp + c.fp));
    m.recall = ratio(double(c.tp), double(c.tp + c.fn));
    m.f1 = ratio(2.0 * double(c.tp), double(2 * c.tp + c.fp + c.fn));
    m.positive_rate = ratio(double(c.tp + c.fn), double(m.points));
    m.predicted_rate = ratio(double(c.tp + c.fp), double(m.points));
    return m;
}

}  // namespace rpf
