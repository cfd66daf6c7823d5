// The released RPF checkpoints (Lightning .ckpt files written by torch.save) as rpf-cl models,
// read with host/io's pickle machine and ZIP reader: nothing from the file is ever run.
//
// Which file is which (HF gradient-spaces/Rectified-Point-Flow, reference-model.md §14):
//   RPF_base_full_anchorfree_ep2000.ckpt  full model, anchor-free (v1.1)     -> the default
//   RPF_base_full_ep2000.ckpt             full model, anchor-fixed (v1.0)    -> --anchor-fixed
//   RPF_base_pretrain_ep600.ckpt          PTv3 encoder + overlap head        -> an encoder file
// A full checkpoint's state_dict holds flow_model.* (PointCloudDiT), feature_extractor.encoder.*
// (PTv3 with its BatchNorm buffers), feature_extractor.norm.* and .overlap_head.* (built but
// unused by the flow model: checked, then dropped); a pretraining one encoder.*, norm.* and
// overlap_head.*. The DiT config comes from the shapes; PTv3 channels, depths, in_channels and
// mlp_ratio from the shapes, its heads, patch sizes, grid size and orders (which no shape holds)
// from the official config/model/encoder/ptv3_object.yaml (with the PTv3 constructor's order
// and PointCloudEncoder's grid_size 0.02) or from an --encoder-config JSON with the official
// constructor names. The objective mode is in no file: anchor-free unless anchor_fixed.
//
// The output is what rpf-cl writes itself: a full checkpoint becomes a model file that every
// --ckpt loads (model/io/bundle.hpp); a pretraining one the overlap-model file of `rpf
// pretrain` (DIR/encoder.safetensors), which `rpf overlap --ckpt` and `rpf train
// --encoder-ckpt` load. Every state_dict entry must be a tensor of the official layout
// (missing, unexpected and misshapen tensors are errors naming the tensor); floats become F32
// (F16/BF16 exactly, F64 rounded), num_batches_tracked stays I64.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "host/io/torch_file.hpp"
#include "host/safetensors.hpp"
#include "model/encoder/ptv3/config.hpp"
#include "model/flow/config.hpp"

namespace rpf {

struct ConvertOptions {
    std::string encoder_config_json;  // --encoder-config contents; "" = official yaml
    std::string encoder_config_source = "--encoder-config";
    bool anchor_fixed = false;
    bool verify_crc = true;
};

enum class CheckpointKind { kFullModel, kPretrain };

// What the file holds (no tensor data read, no config inferred): for `rpf ckpt inspect`.
struct CheckpointListing {
    std::string source;
    std::vector<std::pair<std::string, std::string>> entries;  // top-level key, description
    bool bare_state_dict = false;                              // the root is the state_dict itself
    int64_t epoch = -1, global_step = -1;
    std::string lightning_version;
    std::vector<std::pair<std::string, const io::TorchTensor*>> state;  // file order
    std::map<std::string, size_t> foreign_globals;
};
// Throws when the root is not a dict or the state_dict is not a dict of str -> tensor (a value
// that is a call, e.g. to os.system, is named with the key).
CheckpointListing list_checkpoint(const io::TorchFile& f);

// The conversion: kind, configs and the tensors to write (file order), validated against the
// official layout of those configs.
struct CheckpointPlan {
    CheckpointListing listing;
    CheckpointKind kind = CheckpointKind::kFullModel;
    FlowConfig flow;  // full model only
    Ptv3Config ptv3;
    std::string ptv3_origin;  // where heads, patch sizes, grid and orders came from
    bool anchor_free = true;
    struct Out {
        std::string name;  // in the output file
        const io::TorchTensor* tensor;
        std::string source_name;  // in the state_dict
    };
    std::vector<Out> outputs;
    std::vector<std::string> dropped;  // state_dict names not written
    std::map<std::string, std::string> metadata;
};
CheckpointPlan plan_conversion(const io::TorchFile& f, const ConvertOptions& o = {});

// The PTv3 config of a state_dict's shapes (names relative to `prefix`) completed by the JSON
// or the official yaml; throws naming the file and what is missing.
Ptv3Config ptv3_config_from_shapes(const std::map<std::string, std::vector<int64_t>>& shapes,
                                   const std::string& prefix, const ConvertOptions& o,
                                   const std::string& source, std::string* origin = nullptr);

// The official state_dict layout (name, shape; num_batches_tracked has shape []) of a config:
// PointCloudDiT (no prefix), PTv3 (no prefix), PointCloudEncoder's norm + overlap head.
std::vector<std::pair<std::string, std::vector<int64_t>>> official_dit_layout(const FlowConfig& c);
std::vector<std::pair<std::string, std::vector<int64_t>>> official_ptv3_layout(const Ptv3Config& c);
std::vector<std::pair<std::string, std::vector<int64_t>>> official_overlap_layout(int feat_dim);

// Materialises the plan in memory / streams it to a safetensors file (atomic).
SafeTensors convert_to_memory(const io::TorchFile& f, const CheckpointPlan& p);
void convert_to_file(const io::TorchFile& f, const CheckpointPlan& p, const std::string& out);

// By content: a torch.save file (ZIP or legacy magic), not a safetensors one.
bool is_torch_checkpoint(const std::string& path);
// What every --ckpt reads: a safetensors file as is, a torch checkpoint converted in memory.
SafeTensors read_checkpoint_file(const std::string& path, const ConvertOptions& o = {});

}  // namespace rpf
