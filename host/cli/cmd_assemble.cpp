// `rpf assemble`: a user's unposed part files -> poses.json (file -> assembled frame) and PLY.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/file_io.hpp"
#include <sys/stat.h>

#include <cstdio>

#include "datasets/loader.hpp"
#include "datasets/mesh_io.hpp"
#include "model/infer/assemble.hpp"
#include "model/infer/pose.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

// ------------------------------------------------------------------ rpf assemble
std::string stem(const std::string& path) {
    std::string f = path.substr(path.find_last_of('/') + 1);
    return f.substr(0, f.find_last_of('.'));
}

int cmd_assemble(int argc, char** argv) {
    CLI::App app{"Assemble a user's unposed parts: poses.json (file -> assembled frame) and PLY"};
    std::vector<std::string> parts;
    std::string ckpt, out, integrator = "euler";
    int steps = 50, generations = 1, device = -1, num_points = 0;
    uint64_t seed = 0;
    bool deterministic = false;
    app.add_option("parts", parts, "part files (.ply .obj .stl .off), any placement and units")->required();
    app.add_option("--ckpt", ckpt, "checkpoint (default: the shipped cylinders-small weights)");
    app.add_option("--out", out, "output folder")->required();
    app.add_option("--steps", steps, "ODE steps")->capture_default_str();
    app.add_option("--integrator", integrator, "euler | rk2 | rk4")->capture_default_str();
    app.add_option("--generations", generations, "K hypotheses, ranked best first")->capture_default_str();
    app.add_option("--num-points", num_points, "points sampled over all parts (default: the checkpoint's)");
    app.add_option("--seed", seed, "seed of the sampling and the noise")->capture_default_str();
    app.add_flag("--deterministic", deterministic, kDeterministicHelp);
    app.add_option("--device", device, "OpenCL device index");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    RPF_CHECK(parts.size() >= 2, "assemble: at least 2 part files are needed, got ", parts.size());
    RPF_CHECK(parts.size() <= static_cast<size_t>(data::kMaxParts), "assemble: at most ",
              data::kMaxParts, " parts are supported, got ", parts.size());
    if (ckpt.empty()) ckpt = default_checkpoint();
    Device dev(device);
    int n = num_points;
    auto m = load_model_for_inference(dev, ckpt, n, deterministic, seed);
    data::ObjectData obj = data::load_part_files(parts);
    for (size_t p = 0; p < obj.parts.size(); ++p)
        RPF_CHECK(obj.parts[p].num_vertices() >= 3, parts[p], ": a part needs at least 3 points, this one has ",
                  obj.parts[p].num_vertices());
    data::PipelineOptions po = data::PipelineOptions::for_assembly(n);
    po.anchor_free = m->objective.anchor_free;
    data::Sample s = data::make_sample(obj, po, data::UpAxis::Y, seed);
    data::Batch b = data::collate({s}, true);
    DeviceBatch db = upload_batch(dev, b);
    SamplerConfig sc;
    sc.integrator = parse_integrator(integrator);
    sc.steps = steps;
    sc.generations = generations;
    sc.seed = seed;
    auto gens = m->rf->sample(db, m->objective, sc);

    auto hyps = rank_assembly_hypotheses(s, b, gens);

    mkdir(out.c_str(), 0755);
    RPF_CHECK(path_exists(out), "assemble: cannot create output folder ", out);
    nlohmann::json j;
    j["hypotheses"] = nlohmann::json::array();
    for (size_t k = 0; k < hyps.size(); ++k) {
        nlohmann::json hj = {{"rank", k + 1}, {"score", hyps[k].score},
                             {"score_meaning", "point-weighted RMS of per-part rigid-fit residuals, file units; lower is better"}};
        hj["parts"] = nlohmann::json::array();
        data::PartMesh merged;
        merged.name = "assembled";
        for (size_t p = 0; p < parts.size(); ++p) {
            const auto& rp = hyps[k].poses[p];
            nlohmann::json T = nlohmann::json::array();
            for (int i = 0; i < 3; ++i)
                T.push_back({rp.R[i * 3 + 0], rp.R[i * 3 + 1], rp.R[i * 3 + 2], rp.t[i]});
            T.push_back({0.0, 0.0, 0.0, 1.0});
            hj["parts"].push_back({{"file", parts[p]}, {"transform", T}});
            // transformed part: x' = R x + t (normals rotated)
            data::PartMesh mesh = obj.parts[p];
            for (size_t v = 0; v < mesh.num_vertices(); ++v) {
                double x[3] = {mesh.vertices[v * 3], mesh.vertices[v * 3 + 1], mesh.vertices[v * 3 + 2]};
                for (int i = 0; i < 3; ++i)
                    mesh.vertices[v * 3 + i] = static_cast<float>(rp.R[i * 3] * x[0] + rp.R[i * 3 + 1] * x[1] + rp.R[i * 3 + 2] * x[2] + rp.t[i]);
                if (!mesh.normals.empty()) {
                    double nn[3] = {mesh.normals[v * 3], mesh.normals[v * 3 + 1], mesh.normals[v * 3 + 2]};
                    for (int i = 0; i < 3; ++i)
                        mesh.normals[v * 3 + i] = static_cast<float>(rp.R[i * 3] * nn[0] + rp.R[i * 3 + 1] * nn[1] + rp.R[i * 3 + 2] * nn[2]);
                }
            }
            std::string dir = out + "/hypothesis_" + std::to_string(k + 1);
            mkdir(dir.c_str(), 0755);
            data::write_ply(dir + "/" + std::to_string(p) + "_" + stem(parts[p]) + ".ply", mesh);
            int32_t base = static_cast<int32_t>(merged.num_vertices());
            bool merged_normals = merged.vertices.empty() ? !mesh.normals.empty() : !merged.normals.empty();
            merged.vertices.insert(merged.vertices.end(), mesh.vertices.begin(), mesh.vertices.end());
            if (merged_normals && !mesh.normals.empty())
                merged.normals.insert(merged.normals.end(), mesh.normals.begin(), mesh.normals.end());
            else
                merged.normals.clear();
            for (int32_t f : mesh.faces) merged.faces.push_back(f + base);
        }
        if (!merged.faces.empty() || merged.normals.size() == merged.vertices.size()) {
            data::write_ply(out + "/assembled_" + std::to_string(k + 1) + ".ply", merged);
        } else {
            merged.normals.clear();
            data::write_ply(out + "/assembled_" + std::to_string(k + 1) + ".ply", merged);
        }
        j["hypotheses"].push_back(hj);
    }
    j["checkpoint"] = ckpt;
    j["convention"] = "column vectors: x_assembled = R x_file + t, in the files' units";
    data::atomic_write_file(out + "/poses.json", j.dump(2) + "\n");
    std::printf("assembled %zu parts, %zu hypothesis(es); best score %.6g; wrote %s/poses.json and %s/assembled_1.ply\n",
                parts.size(), hyps.size(), hyps[0].score, out.c_str(), out.c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("assemble", "assemble unposed part files: poses.json + assembled PLY", cmd_assemble);
