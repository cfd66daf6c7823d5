// The debug batch layout of `rpf debug flow-forward` and `rpf debug model-forward` (tensors by
// the official batch names): x_t, pointclouds, pointclouds_normals (B, N, 3), timesteps,
// scales (B), anchor_indices (B, N) bool, points_per_part (B, P) int64 (0 = padding), plus
// features (B, N, in_dim) for the DiT alone.
#pragma once
#include "host/safetensors.hpp"
#include "model/flow/flow_model.hpp"
#include "model/io/bundle.hpp"

namespace rpf {

// The flow model's inputs except the features; throws naming b.source and the tensor.
FlowInputs flow_inputs_from_batch(Device& dev, const SafeTensors& b);

struct ModelForward {
    ag::Var features;  // (B*N, C) encoder output, input point order
    ag::Var velocity;  // (B*N, 3)
    int64_t batch = 0, points = 0;
};
// The whole model on a batch: the encoder in eval mode with its serialization orders as listed
// (no shuffle, no DropPath), then the DiT on its features. No gradients.
ModelForward model_forward(ModelBundle& m, const SafeTensors& b);

}  // namespace rpf
