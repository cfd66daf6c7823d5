// What `rpf assemble` and `rpf register` share: their sampling options, the parts handed to
// librpf (rpf/rpf.hpp: the CLI is a client of the C API like any other tool), a progress bar
// over the library's callback, warnings, poses as JSON and moved meshes.
#pragma once
#include <CLI/CLI.hpp>
#include <array>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "datasets/common.hpp"
#include "host/progress.hpp"
#include "rpf/rpf.hpp"

namespace rpf::cli {

struct InferOptions {
    std::string ckpt, out, integrator = "euler";
    int steps = 50, generations = 1, device = -1, num_points = 0;
    uint64_t seed = 0;
    bool deterministic = false, no_preview = false;
};
// --ckpt --out --steps --integrator --generations --num-points --seed --deterministic
// --device --no-preview
void add_infer_options(CLI::App& app, InferOptions& o, const std::string& ckpt_help);

// The C parameters; `bar` (may be null) is advanced by the progress callback.
rpf::api::AssembleParams infer_params(const InferOptions& o, ProgressBar* bar);

// Views of the parts for librpf (valid while `obj` lives).
rpf_part c_part(const data::PartMesh& m);

// Prints each of the result's warnings as "warning: ..." on stderr.
void print_warnings(const rpf::api::Result& r);

// [[R | t], [0 0 0 1]] as JSON rows.
nlohmann::json matrix_json(const double* T);
// The part moved by T (x' = R x + t, normals rotated).
data::PartMesh transform_mesh(const data::PartMesh& m, const double* T);

// Creates the output folder (and its parents); throws naming it.
void make_output_dir(const std::string& dir);
// "dir/a.b.ply" -> "a.b"
std::string file_stem(const std::string& path);

}  // namespace rpf::cli
