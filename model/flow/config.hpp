// Model configurations. FlowConfig uses the official PointCloudDiT constructor names
// (in_dim, embed_dim, num_layers, num_heads); presets: official (6x512x8), small, tiny.
#pragma once
#include <string>
#include <vector>

namespace rpf {

struct FlowConfig {
    int in_dim = 64;      // per-point feature width from the encoder
    int embed_dim = 512;  // transformer width
    int num_layers = 6;
    int num_heads = 8;  // head_dim = embed_dim / num_heads
    int out_dim = 3;
    int num_points = 5000;  // points per object the preset is meant for
    int head_dim() const { return embed_dim / num_heads; }
};

// "official", "small", "tiny"; throws rpf::Error naming the valid presets otherwise.
FlowConfig flow_preset(const std::string& name);
std::vector<std::string> flow_preset_names();

}  // namespace rpf
