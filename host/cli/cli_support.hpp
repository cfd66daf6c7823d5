// Helpers shared by the `rpf` commands: CLI11 parsing with the tool's exit codes, the shipped
// default model, loading a model for inference, list options.
#pragma once
#include <CLI/CLI.hpp>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "host/device.hpp"
#include "model/io/bundle.hpp"

namespace rpf::cli {

// Parses; returns 0 to go on, -1 after --help (exit 0), or the exit code of a parse error (2).
int parse_or_exit(CLI::App& app, int argc, char** argv);
// The folder of the running executable.
std::string exe_dir();
// The shipped weights: $RPF_WEIGHTS_DIR, then <exe>/../model/weights (build tree), then
// <exe>/../share/rpf-cl/weights (installed). Throws naming the places it looked.
std::string default_checkpoint();

extern const char* const kDeterministicHelp;

// Loads a checkpoint for sampling; when points_per_object <= 0 it becomes the value the model
// was trained with (train_state.num_points), else the preset's. PTv3: order shuffle per
// `deterministic`, seeded from `seed`.
std::unique_ptr<ModelBundle> load_model_for_inference(Device& dev, const std::string& ckpt,
                                                      int& points_per_object, bool deterministic,
                                                      uint64_t seed);
}  // namespace rpf::cli
