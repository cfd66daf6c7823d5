// Model creation and checkpoint loading.
#include "model/bundle.hpp"

#include <nlohmann/json.hpp>

namespace rpf {

std::unique_ptr<ModelBundle> create_model(Device& dev, const FlowConfig& cfg, int encoder_hidden,
                                          bool anchor_free, uint64_t seed) {
    auto m = std::make_unique<ModelBundle>();
    m->cfg = cfg;
    m->objective.anchor_free = anchor_free;
    auto enc = std::make_unique<MlpEncoder>(dev, m->params, cfg.in_dim, encoder_hidden, seed + 1);
    m->encoder_json = enc->config_json();
    m->rf = std::make_unique<RectifiedFlow>(dev, std::move(enc), cfg, m->params, seed);
    return m;
}

std::string objective_json(const FlowObjective& o) {
    nlohmann::json j = {{"anchor_free", o.anchor_free}, {"u_shape_a", o.u_shape_a}, {"t_min", o.t_min}};
    return j.dump();
}

std::unique_ptr<ModelBundle> load_model(Device& dev, const std::string& path, SafeTensors* keep) {
    SafeTensors st = read_safetensors(path);
    FlowConfig cfg = checkpoint_flow_config(st);
    auto it = st.metadata.find("encoder");
    RPF_CHECK(it != st.metadata.end(), path,
              ": no encoder in this checkpoint (__metadata__ has no 'encoder' entry); a DiT-only "
              "file works with `rpf debug flow-forward`, which takes the features as input");
    nlohmann::json ej;
    try {
        ej = nlohmann::json::parse(it->second);
    } catch (const std::exception& e) {
        throw Error(path + ": encoder metadata is not JSON: " + e.what());
    }
    std::string kind = ej.value("kind", "");
    RPF_CHECK(kind == "mlp", path, ": encoder kind '", kind, "' is not supported by this build");
    bool anchor_free = true;
    if (auto ob = st.metadata.find("objective"); ob != st.metadata.end()) {
        try {
            anchor_free = nlohmann::json::parse(ob->second).value("anchor_free", true);
        } catch (const std::exception& e) {
            throw Error(path + ": objective metadata is not JSON: " + e.what());
        }
    }
    int hidden = ej.value("hidden", 64);
    RPF_CHECK(ej.value("out_dim", cfg.in_dim) == cfg.in_dim, path, ": encoder out_dim ",
              ej.value("out_dim", 0), " does not match the flow model's in_dim ", cfg.in_dim);
    auto m = create_model(dev, cfg, hidden, anchor_free, 0);
    load_parameters(st, m->params, /*strict=*/true);
    if (keep) *keep = std::move(st);
    return m;
}

void save_model(const std::string& path, ModelBundle& m, ag::AdamW* opt,
                const std::string& train_state_json) {
    CheckpointExtras ex;
    ex.encoder_json = m.encoder_json;
    ex.train_state_json = train_state_json;
    ex.optimizer = opt;
    ex.objective_json = objective_json(m.objective);
    save_checkpoint(path, m.params, m.cfg, ex);
}

}  // namespace rpf
