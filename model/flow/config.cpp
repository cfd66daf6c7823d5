// Preset table of the flow model. All presets are the same code; the small ones train on a CPU.
#include "model/flow/config.hpp"

#include "host/error.hpp"

namespace rpf {

FlowConfig flow_preset(const std::string& name) {
    FlowConfig c;
    if (name == "official") return c;
    if (name == "small") {
        c.in_dim = 32, c.embed_dim = 128, c.num_layers = 4, c.num_heads = 2,
        c.num_points = 1000;  // head_dim 64
        return c;
    }
    if (name == "tiny") {
        c.in_dim = 16, c.embed_dim = 64, c.num_layers = 2, c.num_heads = 4, c.num_points = 400;
        return c;
    }
    throw Error("unknown flow preset '" + name + "' (valid: official, small, tiny)");
}

std::vector<std::string> flow_preset_names() { return {"official", "small", "tiny"}; }

}  // namespace rpf
