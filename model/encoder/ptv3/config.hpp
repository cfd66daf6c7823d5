// Configuration of the PTv3 encoder (RPF's PointTransformerV3Objcentric) under the official
// constructor names, its JSON form (the safetensors __metadata__["config"] string of an encoder
// checkpoint), the presets "official" (ptv3-encoder.md §1.1) and "small" (CPU training), and
// validation with errors that name the offending field.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace rpf {

struct Ptv3Config {
    int in_channels = 6;  // cat(coord, normal)
    std::vector<int> enc_depths{2, 2, 2, 6, 2};
    std::vector<int> enc_channels{32, 64, 128, 256, 512};
    std::vector<int> enc_num_head{2, 4, 8, 16, 32};
    std::vector<int> enc_patch_size{1024, 1024, 1024, 1024, 1024};
    std::vector<int> dec_depths{2, 2, 2, 2};
    std::vector<int> dec_channels{64, 64, 128, 256};
    std::vector<int> dec_num_head{4, 4, 8, 16};
    std::vector<int> dec_patch_size{1024, 1024, 1024, 1024};
    double mlp_ratio = 4.0;
    double grid_size = 0.02;
    std::vector<std::string> order{"z", "z-trans", "hilbert", "hilbert-trans"};
    double drop_path = 0.3;

    int num_stages() const { return static_cast<int>(enc_depths.size()); }
    int out_channels() const {
        return dec_channels.empty() ? enc_channels.back() : dec_channels[0];
    }
    int mlp_hidden(int channels) const { return static_cast<int>(channels * mlp_ratio); }
};

// Throws rpf::Error "<source>: PTv3 config: <field> ..." on any inconsistency: list lengths
// (enc_* = stages, dec_* = stages - 1), channels a multiple of the heads (any head dim), positive
// sizes, known order names including "z" (the neighbour table searches the z row), in_channels 6,
// drop_path in [0, 1), grid_size > 0.
void validate(const Ptv3Config& c, const std::string& source = "ptv3");

std::string ptv3_config_to_json(const Ptv3Config& c);
// Parses and validates. Structural lists (enc_*, dec_*) are required; in_channels, mlp_ratio,
// grid_size, order, drop_path default to the official values; "stride" may be present and must
// be all 2; other keys (shuffle_orders, enable_flash, ...) are ignored.
Ptv3Config ptv3_config_from_json(const std::string& json, const std::string& source = "ptv3");

// "official", "small"; throws rpf::Error naming the valid presets otherwise.
Ptv3Config ptv3_preset(const std::string& name);
std::vector<std::string> ptv3_preset_names();

}  // namespace rpf
