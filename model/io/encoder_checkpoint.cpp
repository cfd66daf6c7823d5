// Encoder checkpoints (see encoder_checkpoint.hpp).
#include "model/io/encoder_checkpoint.hpp"

#include <map>
#include <set>

#include <nlohmann/json.hpp>

#include "host/tensor_io.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/io/bundle.hpp"
#include "model/io/checkpoint.hpp"
#include "model/io/convert.hpp"

namespace rpf {

namespace {
nlohmann::json parse_meta_json(const SafeTensors& st, const char* key) {
    auto it = st.metadata.find(key);
    RPF_CHECK(it != st.metadata.end(), st.source, ": no '", key, "' entry in __metadata__");
    try {
        return nlohmann::json::parse(it->second);
    } catch (const std::exception& e) {
        throw Error(st.source + ": __metadata__ '" + key + "' is not valid JSON: " + e.what());
    }
}
}  // namespace

std::unique_ptr<OverlapModel> load_overlap_model(Device& dev, const std::string& path,
                                                 SafeTensors* keep) {
    SafeTensors st = read_checkpoint_file(path);  // a torch .ckpt is converted in memory
    RPF_CHECK(
        st.contains("overlap_head.0.weight"), path,
        ": not an overlap checkpoint (no tensor 'overlap_head.0.weight'; `rpf pretrain` writes "
        "DIR/encoder.safetensors, DIR/last.safetensors and DIR/best.safetensors)");
    nlohmann::json ej = parse_meta_json(st, "encoder");
    EncoderSpec spec;
    spec.kind = ej.value("kind", "");
    spec.preset = ej.value("preset", "");
    int mlp_out = 0;
    if (spec.kind == "mlp") {
        mlp_out = ej.value("out_dim", 0);
        spec.mlp_hidden = ej.value("hidden", 0);
        RPF_CHECK(mlp_out > 0 && spec.mlp_hidden > 0, path,
                  ": MLP encoder metadata lacks out_dim/hidden: ", ej.dump());
    }
    std::unique_ptr<OverlapModel> m;
    if (spec.kind == "ptv3") {
        const Ptv3Config cfg = ptv3_config_from_file(st);
        m = build_overlap_model(dev, spec, 0, &cfg, 0);
    } else {
        m = build_overlap_model(dev, spec, mlp_out, nullptr, 0);
    }
    load_parameters(st, m->params, /*strict=*/false);
    std::set<std::string> known;
    for (const auto& p : m->params.all()) known.insert(p->name);
    for (const auto& name : m->encoder->load_buffers(st)) known.insert(name);
    for (const auto& [name, t] : st.tensors) {
        if (known.count(name) || name.rfind("optimizer.", 0) == 0) continue;
        throw Error(path + ": unexpected tensor '" + name + "' (shape " + shape_str(t.shape) +
                    ") that the " + spec.kind + " overlap model does not have");
    }
    if (keep) *keep = std::move(st);
    return m;
}

void save_overlap_model(const std::string& path, const OverlapModel& m, ag::AdamW* opt,
                        const std::string& train_state_json) {
    std::map<std::string, StTensor> tensors;
    const auto& ps = m.params.all();
    for (size_t i = 0; i < ps.size(); ++i) {
        const auto& p = ps[i];
        tensors[p->name] = st_from_f32(p->value.shape(), p->value.to_host());
        if (opt) {
            tensors["optimizer.exp_avg." + p->name] =
                st_from_f32(p->value.shape(), opt->moment1(i).to_host());
            tensors["optimizer.exp_avg_sq." + p->name] =
                st_from_f32(p->value.shape(), opt->moment2(i).to_host());
        }
    }
    for (auto& [name, t] : m.encoder->buffers()) tensors[name] = std::move(t);
    nlohmann::json head = {{"in_dim", m.head->in_dim()}, {"hidden", kOverlapHeadHidden}};
    std::map<std::string, std::string> meta = {{"format", "pt"},
                                               {"encoder", m.encoder_json},
                                               {"config", m.config_json},
                                               {"overlap_head", head.dump()}};
    if (!train_state_json.empty()) meta["train_state"] = train_state_json;
    if (opt) meta["optimizer_step"] = std::to_string(opt->step_count());
    write_safetensors(path, tensors, meta);
}

EncoderCheckpointInfo encoder_checkpoint_info(const SafeTensors& st) {
    nlohmann::json ej = parse_meta_json(st, "encoder");
    EncoderCheckpointInfo info;
    info.kind = ej.value("kind", "");
    info.out_dim = ej.value("out_dim", 0);
    info.hidden = ej.value("hidden", 0);
    RPF_CHECK(!info.kind.empty(), st.source, ": encoder metadata has no kind: ", ej.dump());
    if (info.kind == "ptv3") info.out_dim = ptv3_config_from_file(st).out_channels();
    return info;
}

std::string flow_encoder_json(const SafeTensors& st) {
    EncoderCheckpointInfo info = encoder_checkpoint_info(st);
    if (info.kind == "mlp") {
        RPF_CHECK(info.out_dim > 0 && info.hidden > 0, st.source,
                  ": MLP encoder metadata lacks out_dim/hidden");
        return nlohmann::json({{"kind", "mlp"}, {"out_dim", info.out_dim}, {"hidden", info.hidden}})
            .dump();
    }
    RPF_CHECK(info.kind == "ptv3", st.source, ": encoder kind '", info.kind,
              "' is not supported (valid: mlp, ptv3)");
    nlohmann::json cfg = nlohmann::json::parse(ptv3_config_to_json(ptv3_config_from_file(st)));
    return nlohmann::json({{"kind", "ptv3"}, {"config", cfg}}).dump();
}

size_t load_pretrained_encoder(const SafeTensors& st, ModelBundle& m) {
    PointEncoder& enc = m.rf->mutable_encoder();
    if (auto* p = dynamic_cast<Ptv3Encoder*>(&enc)) {
        p->load_weights(st);
        return p->parameter_names().size() + p->buffer_names().size();
    }
    RPF_CHECK(enc.kind() == "mlp", st.source, ": cannot load into a ", enc.kind(), " encoder");
    return load_encoder_weights(st, m.params);
}

size_t load_encoder_weights(const SafeTensors& st, ag::ParamStore& params) {
    const std::string fe = "feature_extractor.";
    size_t copied = 0;
    for (const auto& p : params.all()) {
        const std::string& n = p->name;
        std::vector<std::string> names;
        if (n.rfind("encoder.", 0) == 0) names = {n, fe + n};
        else if (n.rfind(fe + "encoder.", 0) == 0) names = {n, n.substr(fe.size())};
        else continue;
        const StTensor* t = nullptr;
        for (const auto& c : names)
            if (st.contains(c)) {
                t = &st.get(c);
                break;
            }
        RPF_CHECK(t != nullptr, st.source, ": encoder tensor '", names[0],
                  "' is missing (expected shape ", shape_str(p->value.shape()), ")");
        load_checked(st, names[0], *t, p->value);
        ++copied;
    }
    RPF_CHECK(copied > 0, st.source, ": the model has no encoder parameters to load");
    return copied;
}

}  // namespace rpf
