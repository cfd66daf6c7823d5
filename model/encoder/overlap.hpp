// The overlap head of encoder pretraining as the official PointCloudEncoder builds it
// (encoder/point_cloud_encoder.py): norm = LayerNorm(C), overlap_head = Sequential(Linear(C, 16),
// ReLU, Linear(16, 1), Flatten), per-point logits; BCE-with-logits averaged over all points; and
// the binary metrics (accuracy, precision, recall, F1 at probability > 0.5) from confusion counts.
//
// What the official code does (GradientSpaces/Rectified-Point-Flow,
// rectified_point_flow/encoder/point_cloud_encoder.py; two stored versions read: commit 1ed5e78
// and another with a `build_overlap_head` flag, apparently the later one):
// - The LayerNorm is a separate attribute `self.norm`, not part of `overlap_head`, so the keys
//   are norm.{weight,bias}, overlap_head.0.{weight,bias}, overlap_head.2.{weight,bias}
//   (index 1 is the ReLU, 3 the Flatten), next to encoder.* (a full RPF checkpoint prefixes all
//   with feature_extractor.). The flow model is fed the raw decoder features (point.feat), not
//   the normalised ones; the norm only serves the head.
// - Init: `_init_weights` sets Xavier-uniform weights and zero biases on overlap_head.0 and .2.
//   The flagged version calls it from __init__ (1ed5e78 defined it without calling it, leaving
//   PyTorch's default Linear init). We follow the flagged version; LayerNorm keeps ones/zeros.
// - Loss: F.binary_cross_entropy_with_logits(logits, mask.float(), reduction="mean") over the
//   flattened B*N points; no pos_weight, no per-object or per-part weighting (both versions).
// - Metrics: torchmetrics binary accuracy/recall/precision/F1 of `sigmoid(logit) > 0.5` per
//   batch; Lightning averages the per-batch values over the validation epoch (weighted by batch
//   size). We count one confusion matrix over all validation points instead (micro average), so
//   the figures do not depend on the batch size; `val/f1` selects the best checkpoint in both.
// - Precision: 1ed5e78 runs the encoder under fp16 autocast, the flagged version disables autocast
//   for it (fp32); we run fp32.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "host/autograd.hpp"

namespace rpf {

constexpr int kOverlapHeadHidden = 16;  // overlap_head_intermediate_dim (official default)

// Parameters, under the official state_dict names (prefix "" in a pretraining checkpoint,
// "feature_extractor." inside a full RPF checkpoint):
//   norm.weight (C) = 1, norm.bias (C) = 0                 (nn.LayerNorm defaults, eps 1e-5)
//   overlap_head.0.weight (16, C), overlap_head.0.bias (16)  Xavier-uniform, zero bias
//   overlap_head.2.weight (1, 16), overlap_head.2.bias (1)   Xavier-uniform, zero bias
class OverlapHead {
public:
    OverlapHead(Device& dev, ag::ParamStore& params, int in_dim, uint64_t seed,
                const std::string& prefix = "");
    // feats (T, C) -> logits (T, 1).
    ag::Var forward(ag::Tape& tape, const ag::Var& feats) const;
    int in_dim() const { return in_dim_; }
    static std::vector<std::string> param_names(const std::string& prefix = "");

private:
    ag::ParamStore& params_;
    int in_dim_;
    std::string prefix_;
};

// F.binary_cross_entropy_with_logits(logits, labels, reduction="mean"): mean over every point
// of the batch (B*N), no pos_weight, no per-object weighting. logits (T, 1), labels (T, 1) 0/1.
ag::Var overlap_bce_loss(ag::Tape& tape, const ag::Var& logits, const Tensor& labels);

// Confusion counts of the prediction sigmoid(logit) > 0.5 (computed in float as the official
// `overlap_prob > 0.5`) against 0/1 labels.
struct OverlapCounts {
    int64_t tp = 0, fp = 0, tn = 0, fn = 0;
    int64_t total() const { return tp + fp + tn + fn; }
    OverlapCounts& operator+=(const OverlapCounts& o);
};
OverlapCounts count_overlap(const float* logits, const uint8_t* labels, size_t n);
float overlap_probability(float logit);  // 1 / (1 + exp(-logit)) in float

// torchmetrics binary conventions: a ratio whose denominator is 0 is 0.
struct OverlapMetrics {
    double accuracy = 0, precision = 0, recall = 0, f1 = 0;
    double positive_rate = 0;   // labels
    double predicted_rate = 0;  // predictions
    int64_t points = 0;
};
OverlapMetrics overlap_metrics(const OverlapCounts& c);

}  // namespace rpf
