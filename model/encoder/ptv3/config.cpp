// PTv3 config: presets, validation and JSON (see config.hpp).
#include "model/encoder/ptv3/config.hpp"

#include <cmath>
#include <nlohmann/json.hpp>

#include "host/error.hpp"

namespace rpf {

namespace {
void check_len(const std::string& src, const char* field, const std::vector<int>& v, size_t want,
               const char* why) {
    RPF_CHECK(v.size() == want, src, ": PTv3 config: ", field, " has ", v.size(),
              " entries, expected ", want, " (", why, ")");
}
void check_positive(const std::string& src, const char* field, const std::vector<int>& v) {
    for (size_t i = 0; i < v.size(); ++i)
        RPF_CHECK(v[i] > 0, src, ": PTv3 config: ", field, "[", i, "] = ", v[i],
                  " must be positive");
}
void check_heads(const std::string& src, const char* prefix, const std::vector<int>& ch,
                 const std::vector<int>& heads) {
    for (size_t i = 0; i < ch.size(); ++i)
        RPF_CHECK(heads[i] > 0 && ch[i] % heads[i] == 0, src, ": PTv3 config: ", prefix,
                  "_channels[", i, "] = ", ch[i], " is not a multiple of ", prefix, "_num_head[", i,
                  "] = ", heads[i], " (head dim = channels / heads)");
}
}  // namespace

void validate(const Ptv3Config& c, const std::string& src) {
    const size_t S = c.enc_depths.size();
    RPF_CHECK(S >= 2, src, ": PTv3 config: enc_depths has ", S,
              " stages; at least 2 are needed (the decoder output is the feature)");
    check_len(src, "enc_channels", c.enc_channels, S, "one per encoder stage");
    check_len(src, "enc_num_head", c.enc_num_head, S, "one per encoder stage");
    check_len(src, "enc_patch_size", c.enc_patch_size, S, "one per encoder stage");
    check_len(src, "dec_depths", c.dec_depths, S - 1, "encoder stages - 1");
    check_len(src, "dec_channels", c.dec_channels, S - 1, "encoder stages - 1");
    check_len(src, "dec_num_head", c.dec_num_head, S - 1, "encoder stages - 1");
    check_len(src, "dec_patch_size", c.dec_patch_size, S - 1, "encoder stages - 1");
    check_positive(src, "enc_depths", c.enc_depths);
    check_positive(src, "enc_patch_size", c.enc_patch_size);
    check_positive(src, "dec_depths", c.dec_depths);
    check_positive(src, "dec_patch_size", c.dec_patch_size);
    check_heads(src, "enc", c.enc_channels, c.enc_num_head);
    check_heads(src, "dec", c.dec_channels, c.dec_num_head);
    RPF_CHECK(c.in_channels == 6, src, ": PTv3 config: in_channels = ", c.in_channels,
              "; this encoder takes cat(coord, normal), 6 channels");
    RPF_CHECK(std::isfinite(c.mlp_ratio) && c.mlp_ratio > 0, src,
              ": PTv3 config: mlp_ratio = ", c.mlp_ratio, " must be positive");
    for (int ch : c.enc_channels)
        RPF_CHECK(c.mlp_hidden(ch) > 0, src, ": PTv3 config: mlp_ratio ", c.mlp_ratio,
                  " gives an empty MLP for ", ch, " channels");
    RPF_CHECK(std::isfinite(c.grid_size) && c.grid_size > 0, src,
              ": PTv3 config: grid_size = ", c.grid_size, " must be positive");
    RPF_CHECK(std::isfinite(c.drop_path) && c.drop_path >= 0 && c.drop_path < 1, src,
              ": PTv3 config: drop_path = ", c.drop_path, " must be in [0, 1)");
    RPF_CHECK(!c.order.empty() && c.order.size() <= 4, src, ": PTv3 config: order has ",
              c.order.size(), " entries, expected 1 to 4");
    bool has_z = false;
    for (size_t i = 0; i < c.order.size(); ++i) {
        const std::string& o = c.order[i];
        RPF_CHECK(o == "z" || o == "z-trans" || o == "hilbert" || o == "hilbert-trans", src,
                  ": PTv3 config: order[", i, "] = '", o,
                  "' is not one of z, z-trans, hilbert, hilbert-trans");
        for (size_t j = 0; j < i; ++j)
            RPF_CHECK(c.order[j] != o, src, ": PTv3 config: order lists '", o, "' twice");
        has_z |= o == "z";
    }
    RPF_CHECK(has_z, src,
              ": PTv3 config: order must include \"z\" (the sparse-conv neighbour "
              "table is searched in the z-order row)");
}

std::string ptv3_config_to_json(const Ptv3Config& c) {
    nlohmann::json j = {{"in_channels", c.in_channels},
                        {"enc_depths", c.enc_depths},
                        {"enc_channels", c.enc_channels},
                        {"enc_num_head", c.enc_num_head},
                        {"enc_patch_size", c.enc_patch_size},
                        {"dec_depths", c.dec_depths},
                        {"dec_channels", c.dec_channels},
                        {"dec_num_head", c.dec_num_head},
                        {"dec_patch_size", c.dec_patch_size},
                        {"mlp_ratio", c.mlp_ratio},
                        {"grid_size", c.grid_size},
                        {"order", c.order},
                        {"drop_path", c.drop_path},
                        {"stride", std::vector<int>(c.enc_depths.size() - 1, 2)}};
    return j.dump();
}

Ptv3Config ptv3_config_from_json(const std::string& text, const std::string& src) {
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(text);
    } catch (const std::exception& e) {
        throw Error(src + ": PTv3 config is not valid JSON: " + e.what());
    }
    RPF_CHECK(j.is_object(), src, ": PTv3 config must be a JSON object, got ", text);
    Ptv3Config c;
    auto ints = [&](const char* key, std::vector<int>& out) {
        RPF_CHECK(j.contains(key), src, ": PTv3 config lacks '", key, "'");
        try {
            out = j.at(key).get<std::vector<int>>();
        } catch (const std::exception& e) {
            throw Error(src + ": PTv3 config: '" + key +
                        "' must be a list of integers: " + e.what());
        }
    };
    ints("enc_depths", c.enc_depths);
    ints("enc_channels", c.enc_channels);
    ints("enc_num_head", c.enc_num_head);
    ints("enc_patch_size", c.enc_patch_size);
    ints("dec_depths", c.dec_depths);
    ints("dec_channels", c.dec_channels);
    ints("dec_num_head", c.dec_num_head);
    ints("dec_patch_size", c.dec_patch_size);
    try {
        if (j.contains("in_channels")) c.in_channels = j["in_channels"].get<int>();
        if (j.contains("mlp_ratio")) c.mlp_ratio = j["mlp_ratio"].get<double>();
        if (j.contains("grid_size")) c.grid_size = j["grid_size"].get<double>();
        if (j.contains("drop_path")) c.drop_path = j["drop_path"].get<double>();
        if (j.contains("order")) {
            if (j["order"].is_string()) c.order = {j["order"].get<std::string>()};
            else c.order = j["order"].get<std::vector<std::string>>();
        }
        if (j.contains("stride")) {
            auto st = j["stride"].get<std::vector<int>>();
            for (size_t i = 0; i < st.size(); ++i)
                RPF_CHECK(st[i] == 2, src, ": PTv3 config: stride[", i, "] = ", st[i],
                          "; only stride 2 (serialized pooling by 3 code bits) is supported");
        }
    } catch (const Error&) {
        throw;
    } catch (const std::exception& e) {
        throw Error(src + ": PTv3 config has a field of the wrong type: " + e.what());
    }
    validate(c, src);
    return c;
}

Ptv3Config ptv3_preset(const std::string& name) {
    Ptv3Config c;  // defaults are the official values
    if (name == "official") {
    } else if (name == "small") {
        c.enc_channels = {16, 32, 64, 128, 256};
        c.enc_num_head = {1, 2, 4, 8, 16};
        c.enc_depths = {1, 1, 1, 2, 1};
        c.enc_patch_size = {256, 256, 256, 256, 256};
        c.dec_channels = {32, 32, 64, 128};
        c.dec_num_head = {2, 2, 4, 8};
        c.dec_depths = {1, 1, 1, 1};
        c.dec_patch_size = {256, 256, 256, 256};
    } else {
        throw Error("unknown PTv3 preset '" + name + "' (valid: official, small)");
    }
    validate(c, "preset " + name);
    return c;
}

std::vector<std::string> ptv3_preset_names() { return {"official", "small"}; }

}  // namespace rpf
