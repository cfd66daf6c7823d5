// Encoder checkpoints: the files of `rpf pretrain` (an overlap model: encoder + head, with
// optimizer moments and train state in last/best, weights only in encoder.safetensors), and
// loading a pretrained encoder into the flow model (`rpf train --encoder-ckpt`).
#pragma once
#include <cstddef>
#include <memory>
#include <string>

#include "host/autograd.hpp"
#include "host/safetensors.hpp"
#include "model/encoder/overlap_model.hpp"

namespace rpf {

// Loads a file written by save_overlap_model (last/best/encoder.safetensors). Throws naming the
// file and the tensor when the file is not an overlap checkpoint or a tensor does not fit.
std::unique_ptr<OverlapModel> load_overlap_model(Device& dev, const std::string& path,
                                                 SafeTensors* keep = nullptr);
// Atomic write. With `opt`, the AdamW moments go in as optimizer.exp_avg.<name> /
// optimizer.exp_avg_sq.<name>; train_state_json may be empty (weights-only file).
void save_overlap_model(const std::string& path, const OverlapModel& m, ag::AdamW* opt,
                        const std::string& train_state_json);

// ---- `rpf train --encoder-ckpt`: a pretrained encoder inside the flow model
struct ModelBundle;  // model/io/bundle.hpp
struct EncoderCheckpointInfo {
    std::string kind;  // "mlp", "ptv3"
    int out_dim = 0;   // features per point
    int hidden = 0;    // MLP only
};
EncoderCheckpointInfo encoder_checkpoint_info(const SafeTensors& st);
// Copies every parameter of `params` whose name starts with "encoder." or
// "feature_extractor.encoder." from `st`, where the file may name it "encoder.X" (pretraining)
// or "feature_extractor.encoder.X" (full RPF checkpoint). Every such parameter must be present
// with the same shape (error naming file and tensor). Returns the number of tensors copied.
size_t load_encoder_weights(const SafeTensors& st, ag::ParamStore& params);
// The flow model's encoder description (bundle.hpp make_encoder) for the encoder of `st`:
// {"kind":"mlp","out_dim":..,"hidden":..} or {"kind":"ptv3","config":{..}}.
std::string flow_encoder_json(const SafeTensors& st);
// Loads the pretrained encoder of `st` into the flow model's encoder: MLP parameters by
// load_encoder_weights; PTv3 parameters and BatchNorm buffers by Ptv3Encoder::load_weights
// ("encoder." in the file -> "feature_extractor.encoder." in the model). The overlap head is not
// used. Returns the number of tensors loaded.
size_t load_pretrained_encoder(const SafeTensors& st, ModelBundle& m);

}  // namespace rpf
