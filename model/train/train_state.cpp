// Train state <-> JSON (see train_state.hpp).
#include "model/train/train_state.hpp"

#include <cmath>

#include "host/error.hpp"

namespace rpf {

bool TrainState::improve(double value) {
    if (!std::isfinite(value)) return false;
    const bool better =
        std::isnan(best_val) || (lower_is_better() ? value < best_val : value > best_val);
    if (better) best_val = value;
    return better;
}

std::string to_json(const TrainState& s) {
    nlohmann::json j = {{"step", s.step},
                        {"seed", s.seed},
                        {"num_points", s.num_points},
                        {"preset", s.preset},
                        {"best_metric", s.best_metric},
                        {"wall_s", s.wall_seconds},
                        {"cpu_s", s.cpu_seconds},
                        {"recipe", s.recipe}};
    if (!std::isnan(s.best_val)) j["best_val"] = s.best_val;
    if (s.ema_updates > 0) j["ema"] = {{"updates", s.ema_updates}, {"decay", s.ema_decay}};
    return j.dump();
}

TrainState train_state_from_json(const std::string& text, const std::string& source) {
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(text);
    } catch (const std::exception& e) {
        throw Error(source + ": train_state is not JSON: " + e.what());
    }
    RPF_CHECK(j.is_object() && j.contains("step") && j["step"].is_number_integer(), source,
              ": train_state has no integer 'step' (not a training checkpoint)");
    TrainState s;
    try {
        s.step = j.at("step").get<int64_t>();
        s.seed = j.value("seed", uint64_t(0));
        s.num_points = j.value("num_points", 0);
        s.preset = j.value("preset", "");
        s.best_metric = j.value("best_metric", "");
        s.wall_seconds = j.value("wall_s", 0.0);
        s.cpu_seconds = j.value("cpu_s", 0.0);
        if (j.contains("best_val")) {
            s.best_val = j["best_val"].get<double>();
        } else if (j.contains("best_val_chamfer")) {  // files before the shared train state
            s.best_metric = "object_chamfer";
            const double v = j["best_val_chamfer"].get<double>();
            if (v < 1e299) s.best_val = v;
        } else if (j.contains("best_val_f1")) {
            s.best_metric = "f1";
            const double v = j["best_val_f1"].get<double>();
            if (v >= 0) s.best_val = v;
        }
        if (j.contains("ema")) {
            s.ema_updates = j["ema"].value("updates", int64_t(0));
            s.ema_decay = j["ema"].value("decay", 0.0);
        }
        if (j.contains("recipe")) s.recipe = j["recipe"];
    } catch (const std::exception& e) {
        throw Error(source + ": train_state: " + e.what());
    }
    RPF_CHECK(s.step >= 0, source, ": train_state step ", s.step, " is negative");
    return s;
}

}  // namespace rpf
