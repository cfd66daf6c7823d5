// The overlap model of encoder pretraining (`rpf pretrain`, `rpf overlap`): a point encoder
// (MLP or PTv3) and the official overlap head over one ParamStore, as the official
// PointCloudEncoder. Its checkpoint files: model/io/encoder_checkpoint.hpp.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "model/encoder/encoder.hpp"
#include "model/encoder/overlap.hpp"
#include "model/encoder/ptv3/config.hpp"
#include "model/flow/rectified_flow.hpp"

namespace rpf {

// Which encoder to pretrain. kind "mlp": MlpEncoder with out_dim = the flow preset's in_dim
// (official 64, small 32, tiny 16, so the result plugs into `rpf train --preset <same>`) and
// `mlp_hidden` hidden units; kind "ptv3": Ptv3Encoder with the PTv3 preset ("official" or
// "small"), parameters and BatchNorm buffers under "encoder." (a pretraining checkpoint).
struct EncoderSpec {
    std::string kind = "mlp";
    std::string preset = "small";
    int mlp_hidden = 64;
    std::string ptv3_config_json;  // ptv3: this Ptv3Config JSON instead of the preset (tests)
};

// Encoder + overlap head over one ParamStore. Tensor names: encoder parameters and buffers as
// the encoder registers them ("encoder.*"), head parameters as OverlapHead ("norm.*",
// "overlap_head.*"), i.e. the state_dict of the official PointCloudEncoder.
struct OverlapModel {
    EncoderSpec spec;
    std::string encoder_json;  // __metadata__ "encoder": {"kind":..} (+ the MLP's widths)
    std::string config_json;   // __metadata__ "config": the encoder's constructor config
    ag::ParamStore params;
    std::unique_ptr<PointEncoder> encoder;
    std::unique_ptr<OverlapHead> head;

    // Train mode (BatchNorm batch statistics, DropPath) or eval mode (running statistics).
    void set_training(bool training);
    // Seeds the draws of a stochastic encoder (PTv3: order shuffles, DropPath masks).
    void set_seed(uint64_t seed);
    // PTv3: serialization orders in their listed order, no DropPath (reproducible inference
    // independent of the seed); a no-op for the MLP encoder.
    void set_deterministic(bool on);
};

std::unique_ptr<OverlapModel> create_overlap_model(Device& dev, const EncoderSpec& spec,
                                                   uint64_t seed);
// The model of `spec` with MLP output width `mlp_out` (mlp) or the PTv3 config `cfg` (ptv3;
// null: spec's JSON or preset), freshly initialised from `seed`.
std::unique_ptr<OverlapModel> build_overlap_model(Device& dev, const EncoderSpec& spec, int mlp_out,
                                                  const Ptv3Config* cfg, uint64_t seed);

// Per-point logits (T,) of a batch (no gradients; the model's current train/eval mode).
std::vector<float> overlap_logits(OverlapModel& m, const DeviceBatch& db);

}  // namespace rpf
