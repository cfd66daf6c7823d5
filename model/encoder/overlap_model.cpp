// Encoder + overlap head (see overlap_model.hpp).
#include "model/encoder/overlap_model.hpp"

#include "model/encoder/ptv3/encoder.hpp"
#include "model/flow/config.hpp"

namespace rpf {

// ptv3: `cfg` (from a checkpoint) or the preset when null.
std::unique_ptr<OverlapModel> build_overlap_model(Device& dev, const EncoderSpec& spec, int mlp_out,
                                                  const Ptv3Config* cfg, uint64_t seed) {
    auto m = std::make_unique<OverlapModel>();
    m->spec = spec;
    if (spec.kind == "mlp") {
        RPF_CHECK(mlp_out > 0 && spec.mlp_hidden > 0,
                  "pretrain: MLP encoder widths must be positive");
        auto enc = std::make_unique<MlpEncoder>(dev, m->params, mlp_out, spec.mlp_hidden, seed + 1);
        m->encoder_json = enc->config_json();
        m->config_json = enc->config_json();
        m->encoder = std::move(enc);
    } else if (spec.kind == "ptv3") {
        const Ptv3Config c = cfg ? *cfg
                             : !spec.ptv3_config_json.empty()
                                 ? ptv3_config_from_json(spec.ptv3_config_json, "pretrain")
                                 : ptv3_preset(spec.preset);
        auto enc = std::make_unique<Ptv3Encoder>(dev, m->params, c, "encoder.", seed + 1);
        m->encoder_json = enc->config_json();
        m->config_json = ptv3_config_to_json(c);
        m->encoder = std::move(enc);
    } else {
        throw Error("pretrain: unknown encoder '" + spec.kind + "' (valid: mlp, ptv3)");
    }
    m->head = std::make_unique<OverlapHead>(dev, m->params, m->encoder->out_dim(), seed + 2);
    return m;
}

void OverlapModel::set_training(bool training) { encoder->set_training(training); }

void OverlapModel::set_seed(uint64_t seed) { encoder->set_seed(seed); }

void OverlapModel::set_deterministic(bool on) { encoder->set_deterministic(on); }

std::unique_ptr<OverlapModel> create_overlap_model(Device& dev, const EncoderSpec& spec,
                                                   uint64_t seed) {
    int mlp_out = 0;
    if (spec.kind == "mlp") mlp_out = flow_preset(spec.preset).in_dim;
    return build_overlap_model(dev, spec, mlp_out, nullptr, seed);
}

std::vector<float> overlap_logits(OverlapModel& m, const DeviceBatch& db) {
    ag::Tape tape;
    tape.enabled = false;
    ag::Var feats = m.encoder->encode(tape, db.enc);
    return m.head->forward(tape, feats)->value.to_host();
}

}  // namespace rpf
