// `rpf assemble`: a user's unposed part files -> poses.json (file -> assembled frame), the moved
// parts as PLY and preview.png. The files are read here (datasets/mesh_io); the work is librpf's
// rpf_assemble_parts (model/infer/pipeline.hpp), as for every other tool that plugs it in.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "datasets/mesh_io.hpp"
#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/cli/infer_support.hpp"
#include "host/cli/preview.hpp"
#include "host/error.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

int cmd_assemble(int argc, char** argv) {
    CLI::App app{
        "Assemble a user's unposed parts: poses.json (file -> assembled frame), PLY, preview.png"};
    std::vector<std::string> parts;
    InferOptions o;
    app.add_option(
           "parts", parts,
           "part files (.ply .obj .stl .off), any placement and units; or one folder of them")
        ->required();
    add_infer_options(app, o, "model (default: the shipped cylinders-small weights)");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    data::ObjectData obj = data::load_part_files(parts);  // validated: names the bad file
    if (parts.size() == 1) parts = data::list_part_files(parts[0]);
    if (o.ckpt.empty()) o.ckpt = default_checkpoint();

    api::Context ctx(o.device);
    api::Model model(ctx, o.ckpt);
    std::vector<rpf_part> cparts;
    for (const auto& p : obj.parts) cparts.push_back(c_part(p));
    int64_t calls = int64_t(o.steps) * o.generations *
                    (o.integrator == "rk4"   ? 4
                     : o.integrator == "rk2" ? 2
                                             : 1);
    ProgressBar bar("assemble", calls, "call");
    api::Result res = model.assemble_parts(cparts, infer_params(o, &bar));
    bar.finish();
    print_warnings(res);

    make_output_dir(o.out);
    nlohmann::json j;
    j["hypotheses"] = nlohmann::json::array();
    std::vector<double> best;
    for (int32_t k = 0; k < res.count(); ++k) {
        const std::vector<double> T = res.poses(k);
        if (k == 0) best = T;
        nlohmann::json hj = {
            {"rank", k + 1},
            {"score", res.score(k)},
            {"score_meaning",
             "point-weighted RMS of per-part rigid-fit residuals, file units; lower is better"}};
        hj["parts"] = nlohmann::json::array();
        data::PartMesh merged;
        merged.name = "assembled";
        bool merged_normals = true;
        for (size_t p = 0; p < parts.size(); ++p) {
            hj["parts"].push_back({{"file", parts[p]}, {"transform", matrix_json(&T[16 * p])}});
            data::PartMesh mesh = transform_mesh(obj.parts[p], &T[16 * p]);
            const std::string dir = o.out + "/hypothesis_" + std::to_string(k + 1);
            make_output_dir(dir);
            data::write_ply(dir + "/" + std::to_string(p) + "_" + file_stem(parts[p]) + ".ply",
                            mesh);
            const int32_t base = int32_t(merged.num_vertices());
            merged_normals = merged_normals && !mesh.normals.empty();
            merged.vertices.insert(merged.vertices.end(), mesh.vertices.begin(),
                                   mesh.vertices.end());
            merged.normals.insert(merged.normals.end(), mesh.normals.begin(), mesh.normals.end());
            for (int32_t f : mesh.faces) merged.faces.push_back(f + base);
        }
        if (!merged_normals) merged.normals.clear();
        data::write_ply(o.out + "/assembled_" + std::to_string(k + 1) + ".ply", merged);
        j["hypotheses"].push_back(hj);
    }
    j["checkpoint"] = o.ckpt;
    j["seed"] = o.seed;
    j["num_points"] = res.num_points();
    j["warnings"] = res.warnings();
    j["convention"] = "column vectors: x_assembled = R x_file + t, in the files' units";
    data::atomic_write_file(o.out + "/poses.json", j.dump(2) + "\n");
    if (!o.no_preview) {
        std::vector<std::vector<float>> before, after;
        for (size_t p = 0; p < obj.parts.size(); ++p) {
            before.push_back(preview_points(obj.parts[p], 4000, o.seed + p));
            after.push_back(transform_points(before.back(), &best[16 * p]));
        }
        write_preview(o.out + "/preview.png", before, after);
    }
    std::printf(
        "assembled %zu parts, %d hypothesis(es); best score %.6g; wrote %s/poses.json, "
        "%s/assembled_1.ply%s\n",
        parts.size(), res.count(), res.score(0), o.out.c_str(), o.out.c_str(),
        o.no_preview ? "" : (", " + o.out + "/preview.png").c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("assemble", "assemble unposed part files: poses.json, assembled PLY, preview.png",
            cmd_assemble);
