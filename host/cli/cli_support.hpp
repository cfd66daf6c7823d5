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
#include "model/io/convert.hpp"

namespace rpf::cli {

// Parses; returns 0 to go on, -1 after --help (exit 0), or the exit code of a parse error (2).
int parse_or_exit(CLI::App& app, int argc, char** argv);
// The shipped models, where librpf finds them (rpf_default_model_path): $RPF_WEIGHTS_DIR, then
// <librpf's folder>/../share/rpf (the build tree and the install tree). Throws naming the file.
std::string default_checkpoint();         // the assembly model (cylinders-small)
std::string shipped_model(int32_t task);  // RPF_TASK_ASSEMBLY or RPF_TASK_REGISTRATION

extern const char* const kDeterministicHelp;

// Loads a checkpoint for sampling; when points_per_object <= 0 it becomes the value the model
// was trained with (train_state.num_points), else the preset's. PTv3: order shuffle per
// `deterministic`, seeded from `seed`. A file with an EMA of the weights ("ema.*") gives the
// averages unless `raw_weights`.
std::unique_ptr<ModelBundle> load_model_for_inference(Device& dev, const std::string& ckpt,
                                                      int& points_per_object, bool deterministic,
                                                      uint64_t seed, bool raw_weights = false);
// The contents of a text file (throws naming it).
std::string read_text_file(const std::string& path);
// Conversion options of --encoder-config FILE (read here) and --anchor-fixed.
ConvertOptions convert_options(const std::string& encoder_config, bool anchor_fixed);
// What a conversion found: kind, epoch/step, the configs and where they came from, the dropped
// tensors and the foreign globals (several lines, no trailing newline).
std::string plan_summary(const CheckpointPlan& p);

}  // namespace rpf::cli
