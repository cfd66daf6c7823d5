// The encoder interface of the flow model (per-point features from the unposed condition
// points) and the point-wise MLP encoder (the paper's "MLP, no pre-training" ablation). The
// PTv3 encoder implements the same interface, so it plugs in without touching the flow model.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "host/autograd.hpp"
#include "host/ops/attention.hpp"
#include "host/safetensors.hpp"

namespace rpf {

struct EncoderInputs {
    Tensor coords;                    // (T, 3) unposed condition points (`pointclouds`, flattened)
    Tensor normals;                   // (T, 3)
    ops::AttnSegments part_segments;  // (P+1,) offsets of the parts
    ops::AttnSegments object_segments;  // (B+1,) offsets of the objects
    int64_t batch = 0, points = 0;
};

class PointEncoder {
public:
    virtual ~PointEncoder() = default;
    // (T, out_dim) features in the input point order.
    virtual ag::Var encode(ag::Tape& tape, const EncoderInputs& in) const = 0;
    virtual int out_dim() const = 0;
    virtual std::string kind() const = 0;         // "mlp", "ptv3"
    virtual std::string config_json() const = 0;  // stored in checkpoints
    // Train/eval mode (BatchNorm statistics, DropPath); encoders without such layers ignore it.
    virtual void set_training(bool) {}
    virtual bool training() const { return true; }
    // The encoder's own random draws (PTv3: order shuffles, DropPath masks): set_seed seeds
    // them, set_deterministic(true) turns them off (rows in the listed order, no DropPath).
    // Encoders without random draws ignore both and report deterministic() == true.
    virtual void set_seed(uint64_t) {}
    virtual void set_deterministic(bool) {}
    virtual bool deterministic() const { return true; }
    // Non-parameter state saved beside the parameters in checkpoints (BatchNorm running
    // statistics), by full tensor name, and its restore (returns the names it consumed).
    virtual std::map<std::string, StTensor> buffers() const { return {}; }
    virtual std::vector<std::string> load_buffers(const SafeTensors&) { return {}; }
};

// feat = Linear(6->h) GELU Linear(h->h) GELU Linear(h->out) on concat(coord, normal).
// Parameters: encoder.mlp.{0,2,4}.{weight,bias}.
class MlpEncoder : public PointEncoder {
public:
    MlpEncoder(Device& dev, ag::ParamStore& params, int out_dim, int hidden, uint64_t seed);
    ag::Var encode(ag::Tape& tape, const EncoderInputs& in) const override;
    int out_dim() const override { return out_dim_; }
    std::string kind() const override { return "mlp"; }
    std::string config_json() const override;

private:
    Device& dev_;
    ag::ParamStore& params_;
    int out_dim_, hidden_;
};

}  // namespace rpf
