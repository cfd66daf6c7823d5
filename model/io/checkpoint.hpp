// Checkpoints as safetensors files. Weights use the official state_dict names: the DiT's keys
// as they are (a Lightning-style "flow_model." prefix is accepted on load), encoder keys under
// "encoder."; optimizer moments under "optimizer.exp_avg.<name>" / "optimizer.exp_avg_sq.<name>".
// __metadata__ holds "config" (the official PointCloudDiT constructor names), "encoder"
// (encoder config JSON) and "train_state" (step, epoch, RNG state, ...). Writes are atomic.
#pragma once
#include <map>
#include <set>
#include <string>

#include "host/autograd.hpp"
#include "host/safetensors.hpp"
#include "model/flow/config.hpp"

namespace rpf {

std::string flow_config_json(const FlowConfig& c);
FlowConfig flow_config_from_json(const std::string& json, const std::string& source);
// Infers in_dim, embed_dim, num_layers, num_heads from the tensor shapes (no metadata).
FlowConfig infer_flow_config(const SafeTensors& st);
// The flow config of a checkpoint: metadata "config" if present, else inferred from shapes.
FlowConfig checkpoint_flow_config(const SafeTensors& st);

struct CheckpointExtras {
    std::string encoder_json;  // "" for weights-only files
    std::string train_state_json;
    std::string objective_json;      // {"anchor_free":..}
    std::string task;                // __metadata__ "task": "assembly" | "registration" ("" : none)
    ag::AdamW* optimizer = nullptr;  // moments saved when non-null
    // Non-parameter state saved as is (the PTv3 encoder's BatchNorm running statistics).
    std::map<std::string, StTensor> buffers;
};

void save_checkpoint(const std::string& path, const ag::ParamStore& params, const FlowConfig& cfg,
                     const CheckpointExtras& extras);

// Loads every parameter of `params` from `st` (names and shapes must match: the error names
// the tensor); extra tensors in the file that are not parameters, optimizer state or listed
// in `also_known` (e.g. encoder buffers, loaded separately) are an error too when `strict`.
// Restores optimizer moments when `optimizer` is non-null and present.
void load_parameters(const SafeTensors& st, ag::ParamStore& params, bool strict,
                     ag::AdamW* optimizer = nullptr, const std::set<std::string>& also_known = {});

}  // namespace rpf
