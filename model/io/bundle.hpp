// A ready model: parameters, encoder and flow model together, created from a preset or loaded
// from a checkpoint (config, encoder config and objective mode from its __metadata__).
#pragma once
#include <memory>
#include <string>

#include "model/flow/rectified_flow.hpp"
#include "model/io/checkpoint.hpp"

namespace rpf {

struct ModelBundle {
    FlowConfig cfg;
    std::string encoder_json;  // {"kind":"mlp","out_dim":..,"hidden":..}
    FlowObjective objective;
    std::string task;  // __metadata__ "task" ("assembly" | "registration"; "" when absent)
    ag::ParamStore params;
    std::unique_ptr<RectifiedFlow> rf;
};

std::unique_ptr<ModelBundle> create_model(Device& dev, const FlowConfig& cfg, int encoder_hidden,
                                          bool anchor_free, uint64_t seed);
// An encoder from its checkpoint JSON, parameters registered in `params`:
//   {"kind":"mlp","out_dim":..,"hidden":..}            MlpEncoder ("encoder.mlp.*")
//   {"kind":"ptv3","config":{Ptv3Config}} or {"kind":"ptv3","preset":"small"|"official"}
//                                                       Ptv3Encoder ("feature_extractor.encoder.*")
// `source` names the file or option in errors.
std::unique_ptr<PointEncoder> make_encoder(Device& dev, ag::ParamStore& params,
                                           const std::string& encoder_json, uint64_t seed,
                                           const std::string& source = "encoder");
// A model with the encoder described by `encoder_json` (as make_encoder). The encoder's out_dim
// must equal cfg.in_dim (PTv3 official: 64, small: 32, as the flow presets official/small).
std::unique_ptr<ModelBundle> create_model_with_encoder(Device& dev, const FlowConfig& cfg,
                                                       const std::string& encoder_json,
                                                       bool anchor_free, uint64_t seed);
// Loads a checkpoint written by save_model (or any file with an "encoder" entry), or an
// official torch .ckpt (recognised by content, converted in memory with the defaults of
// model/io/convert.hpp: official PTv3 config, anchor-free). Throws naming the file and the
// tensor on any mismatch. A file of a run with an EMA of the weights holds the averages as
// "ema.<name>" (model/train/ema.hpp): with `ema_weights` (inference) they replace the weights
// they average; without (resuming), the raw weights load.
std::unique_ptr<ModelBundle> load_model(Device& dev, const std::string& path,
                                        SafeTensors* keep = nullptr, bool ema_weights = true);
// The same from a file already read (st.source names it in errors).
std::unique_ptr<ModelBundle> load_model_from(Device& dev, SafeTensors st,
                                             SafeTensors* keep = nullptr, bool ema_weights = true);
std::string objective_json(const FlowObjective& o);
// `extra` (e.g. the EMA tensors) is written beside the weights as is.
void save_model(const std::string& path, ModelBundle& m, ag::AdamW* opt,
                const std::string& train_state_json,
                const std::map<std::string, StTensor>& extra = {});

}  // namespace rpf
