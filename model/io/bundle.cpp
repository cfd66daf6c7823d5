// Model creation and checkpoint loading.
#include "model/io/bundle.hpp"

#include <nlohmann/json.hpp>
#include <set>

#include "host/tensor_io.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/io/convert.hpp"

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

std::unique_ptr<PointEncoder> make_encoder(Device& dev, ag::ParamStore& params,
                                           const std::string& encoder_json, uint64_t seed,
                                           const std::string& source) {
    nlohmann::json ej;
    try {
        ej = nlohmann::json::parse(encoder_json);
    } catch (const std::exception& e) {
        throw Error(source + ": encoder description is not JSON: " + e.what());
    }
    const std::string kind = ej.is_object() ? ej.value("kind", "") : "";
    if (kind == "mlp")
        return std::make_unique<MlpEncoder>(dev, params, ej.value("out_dim", 64),
                                            ej.value("hidden", 64), seed);
    if (kind == "ptv3") {
        Ptv3Config c = ej.contains("config") ? ptv3_config_from_json(ej["config"].dump(), source)
                                             : ptv3_preset(ej.value("preset", "official"));
        return std::make_unique<Ptv3Encoder>(dev, params, c, "feature_extractor.encoder.", seed);
    }
    throw Error(source + ": encoder kind '" + kind + "' is not supported (valid: mlp, ptv3)");
}

std::unique_ptr<ModelBundle> create_model_with_encoder(Device& dev, const FlowConfig& cfg,
                                                       const std::string& encoder_json,
                                                       bool anchor_free, uint64_t seed) {
    auto m = std::make_unique<ModelBundle>();
    m->cfg = cfg;
    m->objective.anchor_free = anchor_free;
    auto enc = make_encoder(dev, m->params, encoder_json, seed + 1);
    RPF_CHECK(enc->out_dim() == cfg.in_dim, "model: the ", enc->kind(), " encoder gives ",
              enc->out_dim(), " features per point, the flow model expects in_dim ", cfg.in_dim);
    m->encoder_json = enc->config_json();
    m->rf = std::make_unique<RectifiedFlow>(dev, std::move(enc), cfg, m->params, seed);
    return m;
}

std::string objective_json(const FlowObjective& o) {
    nlohmann::json j = {
        {"anchor_free", o.anchor_free}, {"timestep_sampling", time_sampling_name(o.t_sampling)},
        {"u_shape_a", o.u_shape_a},     {"logit_mean", o.logit_mean},
        {"logit_std", o.logit_std},     {"t_min", o.t_min}};
    return j.dump();
}

namespace {
// "ema.<name>" tensors (EMA of the weights): known to the strict load; with `use`, their
// values replace the parameters they average.
std::set<std::string> apply_ema(const SafeTensors& st, ag::ParamStore& params, bool use) {
    std::set<std::string> names;
    for (const auto& p : params.all()) {
        const std::string e = "ema." + p->name;
        if (!st.contains(e)) continue;
        names.insert(e);
        if (!use) continue;
        load_checked(st, e, st.get(e), p->value);
    }
    return names;
}
}  // namespace

std::unique_ptr<ModelBundle> load_model(Device& dev, const std::string& path, SafeTensors* keep,
                                        bool ema_weights) {
    // a .ckpt: converted in memory
    return load_model_from(dev, read_checkpoint_file(path), keep, ema_weights);
}

std::unique_ptr<ModelBundle> load_model_from(Device& dev, SafeTensors st, SafeTensors* keep,
                                             bool ema_weights) {
    const std::string path = st.source;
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
    RPF_CHECK(kind == "mlp" || kind == "ptv3", path, ": encoder kind '", kind,
              "' is not supported by this build");
    bool anchor_free = true;
    if (auto ob = st.metadata.find("objective"); ob != st.metadata.end()) {
        try {
            anchor_free = nlohmann::json::parse(ob->second).value("anchor_free", true);
        } catch (const std::exception& e) {
            throw Error(path + ": objective metadata is not JSON: " + e.what());
        }
    }
    if (kind == "ptv3") {
        auto m = create_model_with_encoder(dev, cfg, it->second, anchor_free, 0);
        std::set<std::string> buffers = apply_ema(st, m->params, false);
        for (const auto& [name, t] : m->rf->encoder().buffers()) buffers.insert(name);
        load_parameters(st, m->params, /*strict=*/true, nullptr, buffers);
        apply_ema(st, m->params, ema_weights);
        m->rf->mutable_encoder().load_buffers(st);
        if (auto t = st.metadata.find("task"); t != st.metadata.end()) m->task = t->second;
        if (keep) *keep = std::move(st);
        return m;
    }
    int hidden = ej.value("hidden", 64);
    RPF_CHECK(ej.value("out_dim", cfg.in_dim) == cfg.in_dim, path, ": encoder out_dim ",
              ej.value("out_dim", 0), " does not match the flow model's in_dim ", cfg.in_dim);
    auto m = create_model(dev, cfg, hidden, anchor_free, 0);
    load_parameters(st, m->params, /*strict=*/true, nullptr, apply_ema(st, m->params, false));
    apply_ema(st, m->params, ema_weights);
    if (auto t = st.metadata.find("task"); t != st.metadata.end()) m->task = t->second;
    if (keep) *keep = std::move(st);
    return m;
}

void save_model(const std::string& path, ModelBundle& m, ag::AdamW* opt,
                const std::string& train_state_json, const std::map<std::string, StTensor>& extra) {
    CheckpointExtras ex;
    ex.encoder_json = m.encoder_json;
    ex.train_state_json = train_state_json;
    ex.optimizer = opt;
    ex.objective_json = objective_json(m.objective);
    ex.task = m.task;
    ex.buffers = m.rf->encoder().buffers();
    for (const auto& [name, t] : extra) ex.buffers[name] = t;
    save_checkpoint(path, m.params, m.cfg, ex);
}

}  // namespace rpf
