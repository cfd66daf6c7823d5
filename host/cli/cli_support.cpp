// Helpers shared by the `rpf` commands (cli_support.hpp).
#include "host/cli/cli_support.hpp"

#include <unistd.h>

#include <cstdlib>
#include <nlohmann/json.hpp>
#include <sstream>

#include "host/error.hpp"
#include "host/env.hpp"
#include "host/file_io.hpp"
#include "model/encoder/ptv3/encoder.hpp"

namespace rpf::cli {

int parse_or_exit(CLI::App& app, int argc, char** argv) {
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e) == 0 ? -1 : 2;
    }
    return 0;
}

std::string exe_dir() {
    char buf[4096];
    ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
    if (n <= 0) return ".";
    std::string p(buf, n);
    return p.substr(0, p.find_last_of('/'));
}

std::string default_checkpoint() {
    const std::string file = "cylinders-small.safetensors";
    std::vector<std::string> dirs;
    if (const auto d = env::text(env::Knob::kWeightsDir)) dirs.push_back(*d);
    dirs.push_back(exe_dir() + "/../model/weights");
    dirs.push_back(exe_dir() + "/../share/rpf-cl/weights");
    for (const auto& d : dirs)
        if (path_exists(d + "/" + file)) return d + "/" + file;
    throw Error("no --ckpt given and the default weights " + file +
                " were not found (looked in $RPF_WEIGHTS_DIR, <exe>/../model/weights, "
                "<exe>/../share/rpf-cl/weights)");
}

const char* const kDeterministicHelp =
    "PTv3 encoder: the four serialization orders in their listed order at every stage (no "
    "shuffle), so the encoding does not depend on the seed";

std::unique_ptr<ModelBundle> load_model_for_inference(Device& dev, const std::string& ckpt,
                                                      int& points_per_object, bool deterministic,
                                                      uint64_t seed) {
    SafeTensors st;
    auto m = load_model(dev, ckpt, &st);
    // PTv3: no order shuffle at inference (the official encoder shuffles in eval mode too)
    if (auto* p = dynamic_cast<Ptv3Encoder*>(&m->rf->mutable_encoder())) {
        p->set_deterministic(deterministic);
        p->set_seed(seed ^ 0x70747633ull);  // otherwise the shuffles flow from --seed
    }
    if (points_per_object <= 0) {
        points_per_object = m->cfg.num_points;
        if (auto it = st.metadata.find("train_state"); it != st.metadata.end())
            points_per_object = nlohmann::json::parse(it->second).value("num_points", points_per_object);
    }
    return m;
}

}  // namespace rpf::cli
