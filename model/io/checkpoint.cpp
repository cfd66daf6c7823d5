// Checkpoint save/load over safetensors (see checkpoint.hpp).
#include "model/io/checkpoint.hpp"

#include <nlohmann/json.hpp>
#include <set>

#include "host/tensor_io.hpp"

namespace rpf {

std::string flow_config_json(const FlowConfig& c) {
    nlohmann::json j = {{"in_dim", c.in_dim},
                        {"embed_dim", c.embed_dim},
                        {"num_layers", c.num_layers},
                        {"num_heads", c.num_heads},
                        {"out_dim", c.out_dim}};
    return j.dump();
}

FlowConfig flow_config_from_json(const std::string& text, const std::string& source) {
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(text);
    } catch (const std::exception& e) {
        throw Error(source + ": __metadata__ config is not valid JSON: " + e.what());
    }
    FlowConfig c;
    try {
        c.in_dim = j.at("in_dim").get<int>();
        c.embed_dim = j.at("embed_dim").get<int>();
        c.num_layers = j.at("num_layers").get<int>();
        c.num_heads = j.at("num_heads").get<int>();
        if (j.contains("out_dim")) c.out_dim = j["out_dim"].get<int>();
    } catch (const std::exception& e) {
        throw Error(source + ": __metadata__ config lacks in_dim/embed_dim/num_layers/num_heads: " +
                    e.what());
    }
    RPF_CHECK(c.in_dim > 0 && c.embed_dim > 0 && c.num_layers > 0 && c.num_heads > 0 &&
                  c.embed_dim % c.num_heads == 0,
              source, ": invalid flow config ", text);
    return c;
}

static std::string strip_prefix(const std::string& n) {
    const std::string pre = "flow_model.";
    return n.compare(0, pre.size(), pre) == 0 ? n.substr(pre.size()) : n;
}

static const StTensor* find_tensor(const SafeTensors& st, const std::string& name) {
    auto it = st.tensors.find(name);
    if (it != st.tensors.end()) return &it->second;
    it = st.tensors.find("flow_model." + name);
    return it != st.tensors.end() ? &it->second : nullptr;
}

FlowConfig infer_flow_config(const SafeTensors& st) {
    const StTensor* emb = find_tensor(st, "encoding_manager.emb_proj.weight");
    RPF_CHECK(emb && emb->shape.size() == 2, st.source,
              ": not a PointCloudDiT checkpoint (no encoding_manager.emb_proj.weight)");
    FlowConfig c;
    c.embed_dim = static_cast<int>(emb->shape[0]);
    c.in_dim = static_cast<int>(emb->shape[1]) - (3 * 63 + 21);
    int layers = 0;
    for (const auto& [name, t] : st.tensors) {
        std::string n = strip_prefix(name);
        const std::string pre = "transformer_layers.";
        if (n.compare(0, pre.size(), pre) != 0) continue;
        int idx = 0;
        size_t i = pre.size();
        for (; i < n.size() && n[i] >= '0' && n[i] <= '9' && idx < 100000; ++i)
            idx = idx * 10 + (n[i] - '0');
        RPF_CHECK(i > pre.size() && i < n.size() && n[i] == '.', st.source, ": tensor '", name,
                  "' does not name a layer (transformer_layers.<index>.*)");
        layers = std::max(layers, idx + 1);
    }
    c.num_layers = layers;
    const StTensor* g = find_tensor(st, "transformer_layers.0.self_q_norm.gamma");
    RPF_CHECK(g && g->shape.size() == 2, st.source,
              ": cannot infer num_heads (no transformer_layers.0.self_q_norm.gamma of shape "
              "(heads, head_dim))");
    c.num_heads = static_cast<int>(g->shape[0]);
    const StTensor* out = find_tensor(st, "final_mlp.4.weight");
    if (out && out->shape.size() == 2) c.out_dim = static_cast<int>(out->shape[0]);
    RPF_CHECK(c.in_dim > 0 && layers > 0, st.source,
              ": cannot infer the flow config from the shapes");
    return c;
}

FlowConfig checkpoint_flow_config(const SafeTensors& st) {
    auto it = st.metadata.find("config");
    if (it != st.metadata.end()) return flow_config_from_json(it->second, st.source);
    return infer_flow_config(st);
}

void save_checkpoint(const std::string& path, const ag::ParamStore& params, const FlowConfig& cfg,
                     const CheckpointExtras& ex) {
    std::map<std::string, StTensor> tensors;
    const auto& ps = params.all();
    for (size_t i = 0; i < ps.size(); ++i) {
        const auto& p = ps[i];
        tensors[p->name] = st_from_f32(p->value.shape(), p->value.to_host());
        if (ex.optimizer) {
            tensors["optimizer.exp_avg." + p->name] =
                st_from_f32(p->value.shape(), ex.optimizer->moment1(i).to_host());
            tensors["optimizer.exp_avg_sq." + p->name] =
                st_from_f32(p->value.shape(), ex.optimizer->moment2(i).to_host());
        }
    }
    for (const auto& [name, t] : ex.buffers) tensors[name] = t;
    std::map<std::string, std::string> meta = {{"config", flow_config_json(cfg)}, {"format", "pt"}};
    if (!ex.encoder_json.empty()) meta["encoder"] = ex.encoder_json;
    if (!ex.train_state_json.empty()) meta["train_state"] = ex.train_state_json;
    if (!ex.objective_json.empty()) meta["objective"] = ex.objective_json;
    if (!ex.task.empty()) meta["task"] = ex.task;
    if (ex.optimizer) meta["optimizer_step"] = std::to_string(ex.optimizer->step_count());
    write_safetensors(path, tensors, meta);
}

void load_parameters(const SafeTensors& st, ag::ParamStore& params, bool strict, ag::AdamW* opt,
                     const std::set<std::string>& also_known) {
    std::set<std::string> used;
    const auto& ps = params.all();
    for (size_t i = 0; i < ps.size(); ++i) {
        const auto& p = ps[i];
        const StTensor* t = find_tensor(st, p->name);
        RPF_CHECK(t != nullptr, st.source, ": missing tensor '", p->name, "' (expected shape ",
                  shape_str(p->value.shape()), ")");
        load_checked(st, p->name, *t, p->value);
        used.insert(st.tensors.count(p->name) ? p->name : "flow_model." + p->name);
        if (opt) {
            auto m = st.tensors.find("optimizer.exp_avg." + p->name);
            auto s = st.tensors.find("optimizer.exp_avg_sq." + p->name);
            if (m != st.tensors.end() && s != st.tensors.end()) {
                opt->moment1(i).write_host(st_to_f32(m->second, st.source));
                opt->moment2(i).write_host(st_to_f32(s->second, st.source));
            }
        }
    }
    if (opt) {
        auto it = st.metadata.find("optimizer_step");
        if (it != st.metadata.end()) opt->set_step_count(std::stoll(it->second));
    }
    if (strict)
        for (const auto& [name, t] : st.tensors) {
            if (used.count(name) || also_known.count(name) || name.rfind("optimizer.", 0) == 0)
                continue;
            throw Error(st.source + ": unexpected tensor '" + name + "' (shape " +
                        shape_str(t.shape) + ") that the model does not have");
        }
}

}  // namespace rpf
