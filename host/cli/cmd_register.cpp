// `rpf register SOURCE TARGET --out DIR`: pairwise registration, as users of Open3D or small_gicp
// expect it: DIR/registration.json with T_target_source (4x4, maps the source into the target's
// frame), the score and the ranked hypotheses; DIR/source_in_target.ply (the source moved);
// DIR/preview.png. The target is the anchor and the source is posed against it (librpf's
// rpf_register_parts).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <filesystem>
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

int cmd_register(int argc, char** argv) {
    CLI::App app{
        "Register two scans or parts: T_target_source in registration.json, the moved source as "
        "PLY, preview.png"};
    std::string source, target;
    InferOptions o;
    app.add_option("source", source, "the part or scan to move (.ply .obj .stl .off)")->required();
    app.add_option("target", target, "the part or scan that stays (the anchor)")->required();
    bool refine = false;
    add_infer_options(app, o, "model (default: the shipped pairs-small weights)");
    app.add_flag("--refine", refine,
                 "refine every hypothesis by point-to-plane ICP on the full scans");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    // read both files before the model, so a bad file is named first
    data::PartMesh src = data::read_part_file(source), tgt = data::read_part_file(target);
    {
        data::ObjectData pair;
        pair.source = std::filesystem::path(source).parent_path().string();
        src.name = std::filesystem::path(source).filename().string();
        tgt.name = std::filesystem::path(target).filename().string();
        pair.parts = {src, tgt};
        try {
            data::validate_object(pair);
        } catch (const data::DataError& e) {
            const bool in_target = e.problem.find("'" + tgt.name + "'") != std::string::npos;
            throw data::DataError(in_target ? target : source, "", e.problem);
        }
    }
    if (o.ckpt.empty()) {
        try {
            o.ckpt = shipped_model(RPF_TASK_REGISTRATION);
        } catch (const std::exception& e) {
            throw Error(std::string(e.what()) +
                        ". The registration model is not installed yet: pass "
                        "one with --ckpt (any `rpf train` checkpoint, e.g. the shipped "
                        "cylinders-small.safetensors)");
        }
    }

    api::Context ctx(o.device);
    api::Model model(ctx, o.ckpt);
    int64_t calls = int64_t(o.steps) * o.generations *
                    (o.integrator == "rk4"   ? 4
                     : o.integrator == "rk2" ? 2
                                             : 1);
    ProgressBar bar("register", calls, "call");
    api::AssembleParams params = infer_params(o, &bar);
    params.refine = refine ? 1 : 0;
    api::Registration reg = model.register_parts(c_part(src), c_part(tgt), params);
    bar.finish();
    print_warnings(reg.all);

    make_output_dir(o.out);
    nlohmann::json j;
    const std::vector<double> best = reg.all.poses(0);  // [0] source -> target (double precision)
    j["T_target_source"] = matrix_json(best.data());
    j["overlap"] = reg.all.overlap(0);
    j["overlap_meaning"] =
        "share of source points within 2 % of the target's bounding-box diagonal of a target "
        "point; higher is better (the ranking)";
    j["score"] = reg.all.score(0);
    j["score_meaning"] =
        "point-weighted RMS of the flow's rigid-fit residuals, file units; lower is better";
    j["refined"] = refine;
    j["hypotheses"] = nlohmann::json::array();
    for (int32_t k = 0; k < reg.all.count(); ++k)
        j["hypotheses"].push_back({{"rank", k + 1},
                                   {"overlap", reg.all.overlap(k)},
                                   {"score", reg.all.score(k)},
                                   {"T_target_source", matrix_json(reg.all.poses(k).data())}});
    j["source"] = source;
    j["target"] = target;
    j["checkpoint"] = o.ckpt;
    j["seed"] = o.seed;
    j["num_points"] = reg.all.num_points();
    j["warnings"] = reg.all.warnings();
    j["convention"] = "column vectors: x_target = R x_source + t, in the files' units";
    data::write_ply(o.out + "/source_in_target.ply", transform_mesh(src, best.data()));
    data::atomic_write_file(o.out + "/registration.json", j.dump(2) + "\n");
    if (!o.no_preview) {
        std::vector<std::vector<float>> before = {preview_points(src, 6000, o.seed),
                                                  preview_points(tgt, 6000, o.seed + 1)};
        std::vector<std::vector<float>> after = {transform_points(before[0], best.data()),
                                                 before[1]};
        write_preview(o.out + "/preview.png", before, after);
    }
    std::printf(
        "registered %s to %s; overlap %.3f; wrote %s/registration.json, "
        "%s/source_in_target.ply%s\n",
        source.c_str(), target.c_str(), reg.all.overlap(0), o.out.c_str(), o.out.c_str(),
        o.no_preview ? "" : (", " + o.out + "/preview.png").c_str());
    return 0;
}

}  // namespace

RPF_COMMAND("register",
            "register two scans: T_target_source (registration.json), moved PLY, preview.png",
            cmd_register);
