// PointCloudDiT, layer for layer as the official Rectified Point Flow code builds it
// (flow_model/{point_cloud_dit,layer,norm,embedding}.py), on rpf-cl's autograd. Parameters
// are registered under the official state_dict names (dit-state-dict.txt), so official
// weights load as they are. Points of all objects are flattened to T = B*N rows in part order.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "host/autograd.hpp"
#include "host/ops/attention.hpp"
#include "model/flow/config.hpp"

namespace rpf {

// Inputs of one forward pass; every object has the same N points (the batch contract).
struct FlowInputs {
    ag::Var features;      // (T, in_dim) encoder output; gradients flow back into the encoder
    Tensor cond_coords;    // (T, 3) unposed condition points (`pointclouds`)
    Tensor cond_normals;   // (T, 3) their normals
    Tensor x_t;            // (T, 3) noisy points at time t
    Tensor timesteps;      // (B,) t in [0, 1], raw (not x1000)
    Tensor scales;         // (B,) per-object normalisation scale
    Tensor anchor_onehot;  // (T, 2): [1,0] non-anchor point, [0,1] anchor point
    ops::AttnSegments part_segments;    // (P+1,) int32 offsets of the valid parts over T
    ops::AttnSegments object_segments;  // (B+1,) int32 offsets of the objects over T (= b*N)
    Tensor point_object;  // (T,) int32 object index of every point (made from B, N if absent)
    int64_t batch = 0, points = 0;  // B and N
};

// Host-side description of a batch from which FlowInputs' index tensors are made.
struct FlowLayout {
    int64_t batch = 0, points = 0;
    std::vector<std::vector<int64_t>> points_per_part;  // per object, the valid parts' counts
    std::vector<std::vector<int>> anchor_parts;         // per object, 1 for anchor parts
};
// Fills part_segments, object_segments, anchor_onehot and point_object; throws if counts don't sum
// to N.
void make_flow_layout_tensors(Device& dev, const FlowLayout& layout, FlowInputs& in);

class FlowModel {
public:
    // Registers the parameters (official names, PyTorch default initialisation from `seed`).
    FlowModel(Device& dev, const FlowConfig& cfg, ag::ParamStore& params, uint64_t seed);

    // Velocity prediction v̂(x_t, t | condition): (T, 3).
    ag::Var forward(ag::Tape& tape, const FlowInputs& in) const;

    const FlowConfig& config() const { return cfg_; }
    static constexpr int kTimeChannels = 256;  // diffusers Timesteps(num_channels=256)
    static constexpr int kMultires = 10;       // NeRF frequencies 2^0 .. 2^9
    static int embed_input_dim(int in_dim) { return in_dim + 3 * 63 + 21; }

private:
    ag::Var p(const std::string& name) const { return params_.get(name); }
    ag::Var adaln_mod(ag::Tape& tape, const std::string& prefix, const ag::Var& temb) const;
    ag::Var attention_block(ag::Tape& tape, const std::string& prefix, const ag::Var& h,
                            const ag::Var& temb, const ops::AttnSegments& seg, int64_t B,
                            int64_t N) const;

    Device& dev_;
    FlowConfig cfg_;
    ag::ParamStore& params_;
};

}  // namespace rpf
