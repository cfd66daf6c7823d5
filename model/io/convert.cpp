// Official RPF checkpoints -> rpf-cl model files (see convert.hpp).
#include "model/io/convert.hpp"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <unordered_map>

#include "host/error.hpp"
#include "model/encoder/overlap.hpp"
#include "model/io/bundle.hpp"
#include "model/io/checkpoint.hpp"

namespace rpf {

namespace {

using Layout = std::vector<std::pair<std::string, std::vector<int64_t>>>;
using Shapes = std::map<std::string, std::vector<int64_t>>;

bool starts_with(const std::string& s, const std::string& p) {
    return s.compare(0, p.size(), p) == 0;
}

std::string dims(const std::vector<int64_t>& s) {
    std::string out = "[";
    for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
    return out + "]";
}
std::string ints(const std::vector<int>& v) {
    std::string out = "[";
    for (size_t i = 0; i < v.size(); ++i) out += (i ? ", " : "") + std::to_string(v[i]);
    return out + "]";
}

std::string base_name(const std::string& p) {
    const size_t s = p.find_last_of('/');
    return s == std::string::npos ? p : p.substr(s + 1);
}

void add_linear(Layout& l, const std::string& n, int64_t in, int64_t out, bool bias = true) {
    l.push_back({n + ".weight", {out, in}});
    if (bias) l.push_back({n + ".bias", {out}});
}
void add_norm(Layout& l, const std::string& n, int64_t c) {
    l.push_back({n + ".weight", {c}});
    l.push_back({n + ".bias", {c}});
}
void add_bn(Layout& l, const std::string& n, int64_t c) {
    add_norm(l, n, c);
    l.push_back({n + ".running_mean", {c}});
    l.push_back({n + ".running_var", {c}});
    l.push_back({n + ".num_batches_tracked", {}});
}
void add_block(Layout& l, const std::string& n, int64_t c, int64_t hidden) {
    l.push_back({n + ".cpe.0.weight", {c, 3, 3, 3, c}});
    l.push_back({n + ".cpe.0.bias", {c}});
    add_linear(l, n + ".cpe.1", c, c);
    add_norm(l, n + ".cpe.2", c);
    add_norm(l, n + ".norm1.0", c);
    add_linear(l, n + ".attn.qkv", c, 3 * c);
    add_linear(l, n + ".attn.proj", c, c);
    add_norm(l, n + ".norm2.0", c);
    add_linear(l, n + ".mlp.0.fc1", c, hidden);
    add_linear(l, n + ".mlp.0.fc2", hidden, c);
}

std::string describe_value(const io::TorchFile& f, uint32_t id) {
    if (const io::TorchTensor* t = f.tensor(id))
        return "tensor " + (t->dtype.empty() ? t->torch_dtype : t->dtype) + " " + dims(t->shape);
    return f.doc().describe(id);
}

// The PTv3 constructor keywords an --encoder-config may give. Structural ones must agree with
// the shapes; the rest complete them. Others of the constructor are accepted only with their
// default value (what this port implements).
const char* const kShapeKeys[] = {"in_channels", "enc_depths",   "enc_channels",
                                  "dec_depths",  "dec_channels", "mlp_ratio"};
const char* const kConfigKeys[] = {"enc_num_head",   "enc_patch_size", "dec_num_head",
                                   "dec_patch_size", "grid_size",      "order",
                                   "stride",         "drop_path"};

}  // namespace

// ------------------------------------------------------------------------- official layouts
Layout official_dit_layout(const FlowConfig& c) {
    Layout l;
    const int64_t C = c.embed_dim, H = c.num_heads, D = c.embed_dim / c.num_heads;
    l.push_back({"anchor_part_emb.weight", {2, C}});
    add_linear(l, "encoding_manager.emb_proj", c.in_dim + 3 * 63 + 21, C);
    for (int i = 0; i < c.num_layers; ++i) {
        const std::string p = "transformer_layers." + std::to_string(i) + ".";
        for (const char* br : {"self", "global"}) {
            const std::string b = p + br;
            add_linear(l, b + "_prenorm.timestep_embedder.linear_1", 256, C);
            add_linear(l, b + "_prenorm.timestep_embedder.linear_2", C, C);
            add_linear(l, b + "_prenorm.linear", C, 2 * C);
            add_linear(l, b + "_qkv_proj", C, 3 * C, false);
            add_linear(l, b + "_out_proj", C, C);
            l.push_back({b + "_q_norm.gamma", {H, D}});
            l.push_back({b + "_k_norm.gamma", {H, D}});
        }
        add_norm(l, p + "ff_norm", C);
        add_linear(l, p + "ff.net.0.proj", C, 8 * C);
        add_linear(l, p + "ff.net.2", 4 * C, C);
    }
    add_linear(l, "final_mlp.0", C, C);
    add_linear(l, "final_mlp.2", C, C / 2);
    add_linear(l, "final_mlp.4", C / 2, c.out_dim, false);
    return l;
}

Layout official_ptv3_layout(const Ptv3Config& c) {
    Layout l;
    const int S = c.num_stages();
    l.push_back({"embedding.stem.conv.weight", {c.enc_channels[0], 5, 5, 5, c.in_channels}});
    add_bn(l, "embedding.stem.norm", c.enc_channels[0]);
    for (int s = 0; s < S; ++s) {
        const std::string e = "enc.enc" + std::to_string(s);
        const int64_t ch = c.enc_channels[s];
        if (s > 0) {
            add_linear(l, e + ".down.proj", c.enc_channels[s - 1], ch);
            add_bn(l, e + ".down.norm.0", ch);
        }
        for (int i = 0; i < c.enc_depths[s]; ++i)
            add_block(l, e + ".block" + std::to_string(i), ch, c.mlp_hidden(ch));
    }
    for (int s = S - 2; s >= 0; --s) {  // the official decoder is built from the coarsest
        const std::string d = "dec.dec" + std::to_string(s);
        const int64_t ch = c.dec_channels[s];
        const int64_t in = s == S - 2 ? c.enc_channels[S - 1] : c.dec_channels[s + 1];
        add_linear(l, d + ".up.proj.0", in, ch);
        add_bn(l, d + ".up.proj.1", ch);
        add_linear(l, d + ".up.proj_skip.0", c.enc_channels[s], ch);
        add_bn(l, d + ".up.proj_skip.1", ch);
        for (int i = 0; i < c.dec_depths[s]; ++i)
            add_block(l, d + ".block" + std::to_string(i), ch, c.mlp_hidden(ch));
    }
    return l;
}

Layout official_overlap_layout(int feat_dim) {
    Layout l;
    add_norm(l, "norm", feat_dim);
    add_linear(l, "overlap_head.0", feat_dim, kOverlapHeadHidden);
    add_linear(l, "overlap_head.2", kOverlapHeadHidden, 1);
    return l;
}

// ------------------------------------------------------------------------------ listing
CheckpointListing list_checkpoint(const io::TorchFile& f) {
    CheckpointListing L;
    L.source = f.label();
    const io::PickleDoc& d = f.doc();
    L.foreign_globals = d.foreign_globals();
    const uint32_t root = d.root();
    RPF_CHECK(d.at(root).kind == io::PyKind::Dict, L.source, ": the checkpoint holds ",
              describe_value(f, root), ", not a dict (a Lightning checkpoint or a state_dict)");
    const auto& items = d.at(root).items;
    for (size_t k = 0; k + 1 < items.size(); k += 2)
        L.entries.push_back({d.is_str(items[k]) ? d.at(items[k]).s : d.describe(items[k]),
                             describe_value(f, items[k + 1])});
    auto int_entry = [&](const char* key, int64_t& out) {
        const uint32_t v = d.dict_get(root, key);
        if (d.is_int(v)) out = d.at(v).i;
    };
    int_entry("epoch", L.epoch);
    int_entry("global_step", L.global_step);
    if (uint32_t v = d.dict_get(root, "pytorch-lightning_version"); d.is_str(v))
        L.lightning_version = d.at(v).s;

    uint32_t sd = d.dict_get(root, "state_dict");
    if (sd == io::kNoObject) {
        bool all_tensors = !items.empty();
        for (size_t k = 1; k < items.size(); k += 2) all_tensors &= f.tensor(items[k]) != nullptr;
        std::string keys;
        for (size_t k = 0; k < L.entries.size() && k < 8; ++k)
            keys += (k ? ", " : "") + L.entries[k].first;
        RPF_CHECK(all_tensors, L.source,
                  ": no 'state_dict' entry (top-level keys: ", keys.empty() ? "none" : keys,
                  "); not a Lightning checkpoint or a state_dict");
        sd = root;
        L.bare_state_dict = true;
    }
    RPF_CHECK(d.at(sd).kind == io::PyKind::Dict, L.source, ": state_dict is ",
              describe_value(f, sd), ", not a dict");
    std::set<std::string> seen;
    const auto& si = d.at(sd).items;
    for (size_t k = 0; k + 1 < si.size(); k += 2) {
        RPF_CHECK(d.is_str(si[k]), L.source, ": a state_dict key is ", d.describe(si[k]),
                  ", not a string");
        const std::string& name = d.at(si[k]).s;
        const io::TorchTensor* t = f.tensor(si[k + 1]);
        RPF_CHECK(t != nullptr, L.source, ": state_dict entry '", name, "' is ",
                  describe_value(f, si[k + 1]), ", not a tensor");
        RPF_CHECK(seen.insert(name).second, L.source, ": state_dict entry '", name,
                  "' appears twice");
        L.state.push_back({name, t});
    }
    return L;
}

// ------------------------------------------------------------------------------ configs
Ptv3Config ptv3_config_from_shapes(const Shapes& shapes, const std::string& prefix,
                                   const ConvertOptions& o, const std::string& src,
                                   std::string* origin) {
    auto get = [&](const std::string& n) -> const std::vector<int64_t>* {
        auto it = shapes.find(prefix + n);
        return it == shapes.end() ? nullptr : &it->second;
    };
    auto need = [&](const std::string& n, size_t rank) -> const std::vector<int64_t>& {
        const std::vector<int64_t>* s = get(n);
        RPF_CHECK(s != nullptr, src, ": missing tensor '", prefix, n, "' (PTv3 encoder)");
        RPF_CHECK(s->size() == rank, src, ": tensor '", prefix, n, "' has shape ", dims(*s),
                  ", expected ", rank, " dimensions");
        return *s;
    };
    auto count_blocks = [&](const std::string& stage) {
        int n = 0;
        while (get(stage + ".block" + std::to_string(n) + ".norm1.0.weight")) ++n;
        return n;
    };
    Ptv3Config c;
    const auto& stem = need("embedding.stem.conv.weight", 5);
    RPF_CHECK(stem[1] == 5 && stem[2] == 5 && stem[3] == 5, src, ": tensor '", prefix,
              "embedding.stem.conv.weight' has shape ", dims(stem),
              "; the PTv3 stem is a 5x5x5 sparse convolution [C, 5, 5, 5, in_channels]");
    c.in_channels = static_cast<int>(stem[4]);
    c.enc_channels.clear(), c.enc_depths.clear(), c.dec_channels.clear(), c.dec_depths.clear();
    for (int s = 0; get("enc.enc" + std::to_string(s) + ".block0.norm1.0.weight"); ++s) {
        const std::string e = "enc.enc" + std::to_string(s);
        c.enc_channels.push_back(static_cast<int>(need(e + ".block0.norm1.0.weight", 1)[0]));
        c.enc_depths.push_back(count_blocks(e));
        RPF_CHECK(s < 32, src, ": more than 32 encoder stages");
    }
    const int S = static_cast<int>(c.enc_channels.size());
    RPF_CHECK(S >= 2, src, ": PTv3 encoder with ", S, " stages under '", prefix,
              "enc.enc<s>.block0'; at least 2 are needed");
    for (int s = 0; s + 1 < S; ++s) {
        const std::string d = "dec.dec" + std::to_string(s);
        c.dec_channels.push_back(static_cast<int>(need(d + ".block0.norm1.0.weight", 1)[0]));
        c.dec_depths.push_back(count_blocks(d));
    }
    const auto& fc1 = need("enc.enc0.block0.mlp.0.fc1.weight", 2);
    c.mlp_ratio = static_cast<double>(fc1[0]) / c.enc_channels[0];
    for (int s = 0; s < S; ++s)  // channels are > 0 by the shapes; check the ratio everywhere
        RPF_CHECK(c.enc_channels[s] > 0 && c.mlp_hidden(c.enc_channels[s]) > 0, src,
                  ": cannot infer mlp_ratio from the shapes");

    const Ptv3Config off;  // the official values (config.hpp defaults = ptv3_object.yaml)
    const bool released = c.in_channels == off.in_channels && c.enc_channels == off.enc_channels &&
                          c.enc_depths == off.enc_depths && c.dec_channels == off.dec_channels &&
                          c.dec_depths == off.dec_depths && c.mlp_ratio == off.mlp_ratio;
    const std::string shape_text = "enc_channels " + ints(c.enc_channels) + ", enc_depths " +
                                   ints(c.enc_depths) + ", dec_channels " + ints(c.dec_channels) +
                                   ", dec_depths " + ints(c.dec_depths);
    if (o.encoder_config_json.empty()) {
        RPF_CHECK(released, src, ": this PTv3 is not the released one (", shape_text,
                  " from the shapes); its head counts and patch sizes are in no tensor: give "
                  "them with --encoder-config FILE.json (official constructor names: "
                  "enc_num_head, enc_patch_size, dec_num_head, dec_patch_size, grid_size, order)");
        c.enc_num_head = off.enc_num_head, c.dec_num_head = off.dec_num_head;
        c.enc_patch_size = off.enc_patch_size, c.dec_patch_size = off.dec_patch_size;
        if (origin) *origin = "shapes + the official ptv3_object.yaml";
    } else {
        const std::string& js = o.encoder_config_source;
        nlohmann::json j;
        try {
            j = nlohmann::json::parse(o.encoder_config_json);
        } catch (const std::exception& e) {
            throw Error(js + ": not valid JSON: " + e.what());
        }
        RPF_CHECK(j.is_object(), js, ": must be a JSON object of PTv3 constructor arguments");
        const std::map<std::string, nlohmann::json> defaults = {
            {"qkv_bias", true},          {"qk_scale", nullptr},
            {"attn_drop", 0.0},          {"proj_drop", 0.0},
            {"pre_norm", true},          {"shuffle_orders", true},
            {"enable_rpe", false},       {"enable_flash", true},
            {"upcast_attention", false}, {"upcast_softmax", false},
            {"cls_mode", false},         {"pdnorm_bn", false},
            {"pdnorm_ln", false},        {"use_object_level_block", true}};
        for (auto it = j.begin(); it != j.end(); ++it) {
            const std::string& k = it.key();
            bool known = k.rfind("pdnorm_", 0) == 0 || k == "_target_" || k == "pc_feat_dim";
            for (const char* n : kShapeKeys) known |= k == n;
            for (const char* n : kConfigKeys) known |= k == n;
            if (auto d = defaults.find(k); d != defaults.end()) {
                RPF_CHECK(it.value() == d->second, js, ": ", k, " = ", it.value().dump(),
                          " is not supported (this port implements ", d->second.dump(), ")");
                known = true;
            }
            RPF_CHECK(known, js, ": unknown key '", k,
                      "' (PTv3 constructor names: in_channels, "
                      "enc_depths, enc_channels, enc_num_head, enc_patch_size, dec_depths, "
                      "dec_channels, dec_num_head, dec_patch_size, mlp_ratio, grid_size, order)");
        }
        try {
            auto agree = [&](const char* k, const std::vector<int>& have) {
                if (j.contains(k))
                    RPF_CHECK(j[k].get<std::vector<int>>() == have, js, ": ", k, " = ", j[k].dump(),
                              " but the checkpoint's shapes give ", ints(have));
            };
            agree("enc_channels", c.enc_channels);
            agree("enc_depths", c.enc_depths);
            agree("dec_channels", c.dec_channels);
            agree("dec_depths", c.dec_depths);
            if (j.contains("in_channels"))
                RPF_CHECK(j["in_channels"].get<int>() == c.in_channels, js,
                          ": in_channels = ", j["in_channels"].dump(), " but the shapes give ",
                          c.in_channels);
            if (j.contains("mlp_ratio"))
                RPF_CHECK(std::fabs(j["mlp_ratio"].get<double>() - c.mlp_ratio) < 1e-9, js,
                          ": mlp_ratio = ", j["mlp_ratio"].dump(), " but the shapes give ",
                          c.mlp_ratio);
            auto heads = [&](const char* k, std::vector<int>& out, const std::vector<int>& def) {
                if (j.contains(k)) {
                    out = j[k].get<std::vector<int>>();
                } else {
                    RPF_CHECK(released, js, ": lacks '", k, "'; the shapes (", shape_text,
                              ") are not the released PTv3's, so the official head counts do "
                              "not apply");
                    out = def;
                }
            };
            heads("enc_num_head", c.enc_num_head, off.enc_num_head);
            heads("dec_num_head", c.dec_num_head, off.dec_num_head);
            c.enc_patch_size = j.contains("enc_patch_size")
                                   ? j["enc_patch_size"].get<std::vector<int>>()
                                   : std::vector<int>(S, off.enc_patch_size[0]);
            c.dec_patch_size = j.contains("dec_patch_size")
                                   ? j["dec_patch_size"].get<std::vector<int>>()
                                   : std::vector<int>(S - 1, off.dec_patch_size[0]);
            if (j.contains("grid_size")) c.grid_size = j["grid_size"].get<double>();
            if (j.contains("drop_path")) c.drop_path = j["drop_path"].get<double>();
            if (j.contains("order"))
                c.order = j["order"].is_string()
                              ? std::vector<std::string>{j["order"].get<std::string>()}
                              : j["order"].get<std::vector<std::string>>();
            if (j.contains("stride"))
                for (int st : j["stride"].get<std::vector<int>>())
                    RPF_CHECK(st == 2, js, ": stride ", j["stride"].dump(),
                              "; only stride 2 (pooling by 3 code bits) is supported");
        } catch (const Error&) {
            throw;
        } catch (const std::exception& e) {
            throw Error(js + ": a field has the wrong type: " + e.what());
        }
        if (origin) *origin = "shapes + " + js;
    }
    validate(c, src);
    return c;
}

// ------------------------------------------------------------------------------ plan
namespace {

// Compares the state_dict entries under `prefix` (except those under `skip`) with the official
// layout behind it; an `optional` part may be absent altogether.
void check_layout(const CheckpointListing& L, const std::string& prefix, const Layout& layout,
                  const char* what, bool optional = false, const std::string& skip = "") {
    std::unordered_map<std::string, const std::vector<int64_t>*> want;
    for (const auto& [n, s] : layout) want[prefix + n] = &s;
    size_t found = 0;
    for (const auto& [name, t] : L.state) {
        if (!starts_with(name, prefix) || (!skip.empty() && starts_with(name, skip))) continue;
        auto it = want.find(name);
        RPF_CHECK(it != want.end(), L.source, ": unexpected tensor '", name, "' (shape ",
                  dims(t->shape), ") that the official ", what, " of this config does not have");
        RPF_CHECK(t->shape == *it->second, L.source, ": tensor '", name, "' has shape ",
                  dims(t->shape), ", the ", what, " of this config expects ", dims(*it->second));
        const bool count =
            name.size() > 20 && name.compare(name.size() - 20, 20, ".num_batches_tracked") == 0;
        const std::string& dt = t->dtype;
        RPF_CHECK(!dt.empty(), L.source, ": tensor '", name, "': dtype ", t->torch_dtype,
                  " is not supported");
        if (count)
            RPF_CHECK(dt[0] == 'I' || dt[0] == 'U', L.source, ": tensor '", name, "' is ", dt,
                      ", expected an integer count");
        else
            RPF_CHECK(dt == "F32" || dt == "F64" || dt == "F16" || dt == "BF16", L.source,
                      ": tensor '", name, "' is ", dt, ", expected a floating-point tensor");
        ++found;
    }
    if (found == layout.size() || (optional && found == 0)) return;
    for (const auto& [n, s] : layout) {
        bool have = false;
        for (const auto& e : L.state) have |= e.first == prefix + n;
        RPF_CHECK(have, L.source, ": missing tensor '", prefix, n, "' (shape ", dims(s),
                  ") of the ", what, "; ", layout.size() - found, " of its ", layout.size(),
                  " tensors are missing");
    }
}

nlohmann::json origin_json(const CheckpointListing& L, const char* kind) {
    nlohmann::json j = {{"file", base_name(L.source)}, {"kind", kind}};
    if (L.epoch >= 0) j["epoch"] = L.epoch;
    if (L.global_step >= 0) j["global_step"] = L.global_step;
    if (!L.lightning_version.empty()) j["pytorch-lightning_version"] = L.lightning_version;
    nlohmann::json fg = nlohmann::json::array();
    for (const auto& [g, n] : L.foreign_globals) fg.push_back(g);
    j["foreign_globals_not_run"] = fg;
    return j;
}

}  // namespace

CheckpointPlan plan_conversion(const io::TorchFile& f, const ConvertOptions& o) {
    CheckpointPlan p;
    p.listing = list_checkpoint(f);
    const CheckpointListing& L = p.listing;
    const std::string& src = L.source;
    Shapes shapes;
    bool has_flow = false, has_enc = false;
    for (const auto& [name, t] : L.state) {
        shapes[name] = t->shape;
        has_flow |= starts_with(name, "flow_model.");
        has_enc |= starts_with(name, "encoder.");
    }
    std::string first;
    for (size_t k = 0; k < L.state.size() && k < 4; ++k)
        first += (k ? ", " : "") + L.state[k].first;
    RPF_CHECK(has_flow || has_enc, src,
              ": not an RPF checkpoint: the state_dict holds neither "
              "flow_model.* (a full model) nor encoder.* (a pretrained encoder); first keys: ",
              first.empty() ? "none" : first);
    p.anchor_free = !o.anchor_fixed;
    const std::string ptv3_prefix = has_flow ? "feature_extractor.encoder." : "encoder.";
    p.ptv3 = ptv3_config_from_shapes(shapes, ptv3_prefix, o, src, &p.ptv3_origin);
    const int C = p.ptv3.out_channels();
    const nlohmann::json ptv3_json = nlohmann::json::parse(ptv3_config_to_json(p.ptv3));
    if (has_flow) {
        p.kind = CheckpointKind::kFullModel;
        for (const auto& [name, t] : L.state)
            RPF_CHECK(starts_with(name, "flow_model.") || starts_with(name, "feature_extractor."),
                      src, ": unexpected tensor '", name, "' (shape ", dims(t->shape),
                      ") in a full RPF checkpoint (flow_model.*, feature_extractor.*)");
        SafeTensors dit;  // shapes only, for infer_flow_config
        dit.source = src;
        for (const auto& [name, t] : L.state)
            if (starts_with(name, "flow_model.")) {
                StTensor s;
                s.dtype = t->dtype;
                s.shape = t->shape;
                dit.tensors[name.substr(11)] = std::move(s);
            }
        p.flow = infer_flow_config(dit);
        RPF_CHECK(p.flow.embed_dim % p.flow.num_heads == 0 && p.flow.embed_dim % 2 == 0, src,
                  ": flow model width ", p.flow.embed_dim, " with ", p.flow.num_heads, " heads");
        RPF_CHECK(p.flow.in_dim == C, src, ": the PTv3 encoder gives ", C,
                  " features per point, the flow model (flow_model.encoding_manager.emb_proj) "
                  "takes ",
                  p.flow.in_dim);
        check_layout(L, "flow_model.", official_dit_layout(p.flow), "PointCloudDiT");
        check_layout(L, "feature_extractor.encoder.", official_ptv3_layout(p.ptv3), "PTv3 encoder");
        // The overlap head (built by default, unused by the flow model): checked, then dropped.
        check_layout(L, "feature_extractor.", official_overlap_layout(C), "overlap head", true,
                     "feature_extractor.encoder.");
        for (const auto& [name, t] : L.state) {
            if (starts_with(name, "flow_model.")) p.outputs.push_back({name.substr(11), t, name});
            else if (starts_with(name, "feature_extractor.encoder."))
                p.outputs.push_back({name, t, name});
            else p.dropped.push_back(name);
        }
        nlohmann::json enc = {
            {"kind", "ptv3"}, {"prefix", "feature_extractor.encoder."}, {"config", ptv3_json}};
        FlowObjective obj;
        obj.anchor_free = p.anchor_free;
        p.metadata = {{"config", flow_config_json(p.flow)},
                      {"encoder", enc.dump()},
                      {"objective", objective_json(obj)},
                      {"format", "pt"},
                      {"converted_from", origin_json(L, "full model").dump()}};
    } else {
        p.kind = CheckpointKind::kPretrain;
        Layout all;
        for (const auto& e : official_ptv3_layout(p.ptv3))
            all.push_back({"encoder." + e.first, e.second});
        for (const auto& e : official_overlap_layout(C)) all.push_back(e);
        check_layout(L, "", all, "PointCloudEncoder (pretraining)");
        for (const auto& [name, t] : L.state) p.outputs.push_back({name, t, name});
        nlohmann::json enc = {{"kind", "ptv3"}, {"prefix", "encoder."}, {"config", ptv3_json}};
        nlohmann::json head = {{"in_dim", C}, {"hidden", kOverlapHeadHidden}};
        p.metadata = {{"encoder", enc.dump()},
                      {"config", ptv3_json.dump()},
                      {"overlap_head", head.dump()},
                      {"format", "pt"},
                      {"converted_from", origin_json(L, "pretrained encoder").dump()}};
    }
    return p;
}

// ------------------------------------------------------------------------------ output
SafeTensors convert_to_memory(const io::TorchFile& f, const CheckpointPlan& p) {
    SafeTensors st;
    st.source = f.label();
    st.metadata = p.metadata;
    for (const auto& o : p.outputs)
        st.tensors[o.name] = f.read(*o.tensor, true, "tensor '" + o.source_name + "'");
    f.release_cache();
    return st;
}

void convert_to_file(const io::TorchFile& f, const CheckpointPlan& p, const std::string& out) {
    std::vector<StEntry> entries;
    std::unordered_map<std::string, const CheckpointPlan::Out*> by_name;
    for (const auto& o : p.outputs) {
        entries.push_back({o.name, io::TorchFile::output_dtype(*o.tensor, true), o.tensor->shape});
        by_name[o.name] = &o;
    }
    write_safetensors_streamed(
        out, std::move(entries), p.metadata, [&](const StEntry& e, uint8_t* dst, size_t) {
            const CheckpointPlan::Out* o = by_name.at(e.name);
            f.read_into(*o->tensor, true, dst, "tensor '" + o->source_name + "'");
        });
    f.release_cache();
}

bool is_torch_checkpoint(const std::string& path) {
    return io::sniff_torch_format(io::ByteSource::open_file(path)) != io::TorchFormat::kUnknown;
}

SafeTensors read_checkpoint_file(const std::string& path, const ConvertOptions& o) {
    io::ByteSource src = io::ByteSource::open_file(path);
    if (io::sniff_torch_format(src) == io::TorchFormat::kUnknown) return read_safetensors(path);
    io::TorchFile f(std::move(src));
    f.set_verify_crc(o.verify_crc);
    return convert_to_memory(f, plan_conversion(f, o));
}

}  // namespace rpf
