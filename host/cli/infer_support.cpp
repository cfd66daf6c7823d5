// Shared parts of `rpf assemble` and `rpf register` (infer_support.hpp).
#include "host/cli/infer_support.hpp"

#include <cstdio>
#include <filesystem>

#include "host/cli/cli_support.hpp"
#include "host/error.hpp"

namespace rpf::cli {

void add_infer_options(CLI::App& app, InferOptions& o, const std::string& ckpt_help) {
    app.add_option("--ckpt", o.ckpt, ckpt_help);
    app.add_option("--out", o.out, "output folder")->required();
    app.add_option("--steps", o.steps, "ODE steps")->capture_default_str();
    app.add_option("--integrator", o.integrator, "euler | rk2 | rk4")->capture_default_str();
    app.add_option("--generations", o.generations, "K hypotheses, ranked best first")
        ->capture_default_str();
    app.add_option("--num-points", o.num_points,
                   "points sampled over all parts (default: the checkpoint's)");
    app.add_option("--seed", o.seed, "seed of the sampling and the noise")->capture_default_str();
    app.add_flag("--deterministic", o.deterministic, kDeterministicHelp);
    app.add_option("--device", o.device, "OpenCL device index");
    app.add_flag("--no-preview", o.no_preview, "do not write preview.png");
}

namespace {
int32_t progress_cb(int64_t done, int64_t total, void* user) {
    auto* bar = static_cast<ProgressBar*>(user);
    (void)total;
    bar->update(done);
    return 0;
}
}  // namespace

rpf::api::AssembleParams infer_params(const InferOptions& o, ProgressBar* bar) {
    rpf::api::AssembleParams p;
    if (o.integrator == "euler") p.integrator = RPF_INTEGRATOR_EULER;
    else if (o.integrator == "rk2") p.integrator = RPF_INTEGRATOR_RK2;
    else if (o.integrator == "rk4") p.integrator = RPF_INTEGRATOR_RK4;
    else throw Error("unknown integrator '" + o.integrator + "' (valid: euler, rk2, rk4)");
    p.n_steps = o.steps;
    p.n_hypotheses = o.generations;
    p.num_points = o.num_points;
    p.seed = o.seed;
    p.deterministic = o.deterministic ? 1 : 0;
    if (bar) {
        p.progress = progress_cb;
        p.user_data = bar;
    }
    return p;
}

rpf_part c_part(const data::PartMesh& m) {
    return rpf_part{m.vertices.data(), m.normals.empty() ? nullptr : m.normals.data(),
                    int64_t(m.num_vertices()), m.faces.empty() ? nullptr : m.faces.data(),
                    int64_t(m.num_faces())};
}

void print_warnings(const rpf::api::Result& r) {
    for (const auto& w : r.warnings()) std::fprintf(stderr, "warning: %s\n", w.c_str());
}

nlohmann::json matrix_json(const double* T) {
    nlohmann::json rows = nlohmann::json::array();
    for (int i = 0; i < 4; ++i)
        rows.push_back({T[4 * i], T[4 * i + 1], T[4 * i + 2], T[4 * i + 3]});
    return rows;
}

data::PartMesh transform_mesh(const data::PartMesh& in, const double* T) {
    data::PartMesh m = in;
    for (size_t v = 0; v < m.num_vertices(); ++v) {
        const double x[3] = {in.vertices[v * 3], in.vertices[v * 3 + 1], in.vertices[v * 3 + 2]};
        for (int i = 0; i < 3; ++i)
            m.vertices[v * 3 + i] =
                float(T[4 * i] * x[0] + T[4 * i + 1] * x[1] + T[4 * i + 2] * x[2] + T[4 * i + 3]);
        if (!m.normals.empty()) {
            const double n[3] = {in.normals[v * 3], in.normals[v * 3 + 1], in.normals[v * 3 + 2]};
            for (int i = 0; i < 3; ++i)
                m.normals[v * 3 + i] =
                    float(T[4 * i] * n[0] + T[4 * i + 1] * n[1] + T[4 * i + 2] * n[2]);
        }
    }
    return m;
}

void make_output_dir(const std::string& dir) {
    std::error_code ec;
    std::filesystem::create_directories(dir, ec);
    RPF_CHECK(std::filesystem::is_directory(dir), dir, ": cannot create the output folder",
              ec ? " (" + ec.message() + ")" : std::string());
}

std::string file_stem(const std::string& path) {
    return std::filesystem::path(path).stem().string();
}

}  // namespace rpf::cli
