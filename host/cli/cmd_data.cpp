// `rpf data ...`: dataset tools. info [--json] [--deep]; gen cylinders|fracture|pairs (written
// in the official HDF5 or PLY layout); export-ply (HDF5 -> PLY folder); import-ply (back).
// Every random draw flows from --seed; long work shows a progress bar and ends with a summary.
#include <unistd.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <numeric>
#include <set>

#include "datasets/dataset.hpp"
#include "datasets/generators.hpp"
#include "datasets/mesh_io.hpp"
#include "datasets/pairs.hpp"
#include "datasets/tools.hpp"
#include "host/cli/command.hpp"

namespace fs = std::filesystem;
using namespace rpf::data;

namespace {

// One-line progress bar on stderr: done/total, rate and ETA.
class ProgressBar {
public:
    explicit ProgressBar(std::string what)
        : what_(std::move(what)), t0_(clock::now()), tty_(::isatty(2)) {}
    void update(size_t done, size_t total) {
        const double el = std::chrono::duration<double>(clock::now() - t0_).count();
        if (!tty_ && done < total) return;  // not a terminal: only the final line
        if (done < total && el - last_ < 0.2) return;
        last_ = el;
        const double rate = el > 0 ? done / el : 0;
        const double eta = rate > 0 ? (total - done) / rate : 0;
        const int width = 30, fill = total ? int(width * done / total) : width;
        std::fprintf(stderr, "%s%s [%s%s] %zu/%zu %.1f/s ETA %.0fs   ", tty_ ? "\r" : "",
                     what_.c_str(), std::string(size_t(fill), '#').c_str(),
                     std::string(size_t(width - fill), ' ').c_str(), done, total, rate, eta);
        if (done >= total) std::fprintf(stderr, "\n");
        std::fflush(stderr);
    }
    double elapsed() const { return std::chrono::duration<double>(clock::now() - t0_).count(); }

private:
    using clock = std::chrono::steady_clock;
    std::string what_;
    clock::time_point t0_;
    bool tty_;
    double last_ = -1;
};

std::string key_of(const std::string& name, const std::string& obj, const std::string& frag) {
    return name + "/" + obj + "/" + frag;
}

int cmd_info(const std::string& path, bool json, bool deep) {
    ProgressBar bar("checking");
    auto sums = summarize(
        path, deep, deep ? Progress([&](size_t d, size_t t) { bar.update(d, t); }) : Progress());
    if (json) {
        std::cout << summary_json(sums).dump() << "\n";
        for (const auto& s : sums)
            for (const auto& p : s.problems) std::fprintf(stderr, "problem: %s\n", p.c_str());
        return 0;
    }
    std::printf("%-20s %-6s %8s %7s %-6s %-5s %s\n", "name", "split", "objects", "parts", "type",
                "fmt", "path");
    size_t nprob = 0;
    for (const auto& s : sums) {
        const std::string parts = std::to_string(s.parts_min) + "-" + std::to_string(s.parts_max);
        std::printf("%-20s %-6s %8zu %7s %-6s %-5s %s\n", s.name.c_str(), s.split.c_str(),
                    s.objects, parts.c_str(), s.meshes ? "mesh" : "points", s.format.c_str(),
                    s.path.c_str());
        nprob += s.problems.size();
    }
    if (sums.empty()) std::printf("(no splits found)\n");
    if (nprob) {
        std::printf("\nproblems (%zu):\n", nprob);
        for (const auto& s : sums)
            for (const auto& p : s.problems) std::printf("  %s\n", p.c_str());
    } else {
        std::printf("\nno problems found%s\n",
                    deep ? "" : " (structure only; --deep reads every object)");
    }
    return 0;
}

struct GenCommon {
    std::string out, format = "hdf5", name;
    uint64_t seed = 0;
    bool overwrite = false;
    double val_fraction = 0.2;
    std::string on_bad = "fail";
};

void add_common(CLI::App* c, GenCommon& g, const std::string& default_name) {
    g.name = default_name;
    c->add_option("--out", g.out, "data root to write into")->required();
    c->add_option("--format", g.format, "hdf5 (official <name>.hdf5) or ply (official folder)")
        ->check(CLI::IsMember({"hdf5", "ply"}));
    c->add_option("--name", g.name, "dataset name");
    c->add_option("--seed", g.seed, "seed of every random draw");
    c->add_flag("--overwrite", g.overwrite, "replace an existing dataset of that name");
}

// train_cuts "horizontal" (the paper's set) or "all" (training object j cut horizontally, axially
// or by a random plane for j mod 3 = 0, 1, 2; the anchor-free model of `rpf assemble`).
int gen_cylinders(const GenCommon& g, size_t n_train, size_t n_test,
                  const std::string& train_cuts) {
    if (train_cuts != "horizontal" && train_cuts != "all")
        throw rpf::Error("--train-cuts must be horizontal or all, got '" + train_cuts + "'");
    ProgressBar bar("cylinders");
    const size_t total = n_train + 3 * n_test;
    size_t done = 0;
    auto dims = [&](Rng& rng, double& h, double& d) {
        h = rng.uniform(0.2, 1.0);
        d = rng.uniform(0.2, 1.0);
    };
    char obj[32];
    {
        auto w = make_dataset_writer(g.out, g.name, g.format, g.overwrite);
        std::vector<std::string> tr, va;
        for (size_t j = 0; j < n_train + n_test; ++j) {
            const bool test = j >= n_train;
            const size_t idx = test ? j - n_train : j;
            Rng rng(derive_seed(g.seed, test ? 2 : 1, idx));
            double h, d;
            dims(rng, h, d);
            Rng cut_rng(derive_seed(g.seed, test ? 12 : 11, idx));
            static const CylinderCut kCuts[3] = {CylinderCut::Horizontal, CylinderCut::Axial,
                                                 CylinderCut::Random};
            static const char* const kCutNames[3] = {"horizontal", "axial", "random"};
            const int kind = (!test && train_cuts == "all") ? int(idx % 3) : 0;
            ObjectData o = make_cut_cylinder(h, d, kCuts[kind], cut_rng);
            std::snprintf(obj, sizeof(obj), "%s_%05zu", test ? "test" : "train", idx);
            const std::string key = key_of(g.name, obj, kCutNames[kind]);
            w->add_object(key, o);
            (test ? va : tr).push_back(key);
            bar.update(++done, total);
        }
        w->finish(tr, va);
    }
    // out-of-distribution test sets: the same test cylinders, axial and random-plane cuts
    for (auto [cut, suffix, stream] : {std::tuple{CylinderCut::Axial, "axial", 13},
                                       std::tuple{CylinderCut::Random, "random", 14}}) {
        const std::string name = g.name + "_" + suffix;
        auto w = make_dataset_writer(g.out, name, g.format, g.overwrite);
        std::vector<std::string> va;
        for (size_t j = 0; j < n_test; ++j) {
            Rng rng(derive_seed(g.seed, 2, j));
            double h, d;
            dims(rng, h, d);
            Rng cut_rng(derive_seed(g.seed, uint64_t(stream), j));
            ObjectData o = make_cut_cylinder(h, d, cut, cut_rng);
            std::snprintf(obj, sizeof(obj), "test_%05zu", j);
            const std::string key = key_of(name, obj, suffix);
            w->add_object(key, o);
            va.push_back(key);
            bar.update(++done, total);
        }
        w->finish({}, va);
    }
    std::fprintf(stderr,
                 "wrote %s (%zu train with %s cuts + %zu val with horizontal cuts), %s_axial and "
                 "%s_random (%zu val each) "
                 "to %s as %s in %.1fs\n",
                 g.name.c_str(), n_train,
                 train_cuts == "all" ? "horizontal/axial/random" : "horizontal", n_test,
                 g.name.c_str(), g.name.c_str(), n_test, g.out.c_str(), g.format.c_str(),
                 bar.elapsed());
    return 0;
}

int gen_fracture(const GenCommon& g, const std::vector<std::string>& meshes, int min_parts,
                 int max_parts, int per_mesh) {
    if (min_parts < 2 || max_parts > kMaxParts || min_parts > max_parts)
        throw rpf::Error("need 2 <= --min-parts <= --max-parts <= 64");
    const OnBad on_bad = parse_on_bad(g.on_bad);
    auto w = make_dataset_writer(g.out, g.name, g.format, g.overwrite);
    std::vector<std::string> tr, va;
    ProgressBar bar("fracture");
    const size_t total = meshes.size() * size_t(per_mesh);
    size_t done = 0, skipped = 0;
    for (size_t m = 0; m < meshes.size(); ++m) {
        PartMesh mesh;
        try {
            mesh = read_part_file(meshes[m]);
            std::string problem = closed_mesh_problem(weld_vertices(mesh));
            if (!problem.empty())
                throw DataError(meshes[m], "", "cannot fracture this mesh: " + problem);
        } catch (const DataError& e) {
            if (on_bad == OnBad::Fail) throw;
            warn(std::string(e.what()) + " (skipped)");
            ++skipped;
            done += size_t(per_mesh);
            continue;
        }
        const std::string stem = fs::path(meshes[m]).stem().string();
        for (int j = 0; j < per_mesh; ++j) {
            Rng rng(derive_seed(g.seed, m, uint64_t(j)));
            const int k = min_parts + int(rng.below(uint64_t(max_parts - min_parts + 1)));
            ObjectData o = fracture_mesh(mesh, k, rng, meshes[m]);
            const std::string key = key_of(g.name, stem, "fracture_" + std::to_string(j));
            w->add_object(key, o);
            (rng.uniform() < g.val_fraction ? va : tr).push_back(key);
            bar.update(++done, total);
        }
    }
    if (tr.empty() && va.empty()) throw rpf::Error("no mesh could be fractured");
    w->finish(tr, va);
    std::fprintf(stderr,
                 "wrote %s: %zu train + %zu val objects (%d-%d parts) from %zu meshes (%zu "
                 "skipped) in %.1fs\n",
                 g.name.c_str(), tr.size(), va.size(), min_parts, max_parts,
                 meshes.size() - skipped, skipped, bar.elapsed());
    return 0;
}

// Registration pairs from meshes, split BY MESH: every pair of a validation mesh goes to val, so
// evaluation pairs come from meshes never seen in training. Besides the official layout (both
// scans in the object frame) it writes the unposed scans to <out>/<name>_scans/ (pairs.hpp).
struct PairsArgs {
    std::vector<std::string> inputs, val_inputs;
    int per_input = 20, val_per_input = -1;
    std::string outliers = "0.05,0.40", distance = "1.5,3.0", coverage = "0.20,0.55",
                overlap = "0.30,0.90";
    ScanOptions scan;
};

int gen_pairs(const GenCommon& g, PairsArgs a) {
    const OnBad on_bad = parse_on_bad(g.on_bad);
    a.scan.outliers = parse_range(a.outliers, "--outliers");
    a.scan.distance = parse_range(a.distance, "--distance");
    a.scan.coverage = parse_range(a.coverage, "--coverage");
    a.scan.overlap = parse_range(a.overlap, "--overlap");
    a.scan.validate();
    if (a.per_input < 0) throw rpf::Error("--per-input must be >= 0");
    if (a.val_per_input < 0) a.val_per_input = a.per_input;
    // which meshes are validation meshes: the listed ones, else a seeded share of the inputs
    std::vector<std::pair<std::string, bool>> meshes;  // (path, is_val)
    const std::vector<uint8_t> val =
        choose_val_meshes(a.val_inputs.empty() ? a.inputs.size() : 0, g.val_fraction, g.seed);
    for (size_t i = 0; i < a.inputs.size(); ++i)
        meshes.push_back({a.inputs[i], i < val.size() && val[i]});
    for (const auto& p : a.val_inputs) meshes.push_back({p, true});
    std::set<std::string> stems;
    for (const auto& [p, v] : meshes)
        if (!stems.insert(fs::path(p).stem().string()).second)
            throw rpf::Error("two inputs share the name '" + fs::path(p).stem().string() +
                             "' (the object key)");
    auto w = make_dataset_writer(g.out, g.name, g.format, g.overwrite);
    ScanFolderWriter scans((fs::path(g.out) / (g.name + "_scans")).string(), g.overwrite);
    std::vector<std::string> tr, va, tr_meshes, va_meshes;
    ProgressBar bar("pairs");
    size_t total = 0, done = 0, skipped = 0, skipped_pairs = 0;
    for (const auto& [p, v] : meshes) total += size_t(v ? a.val_per_input : a.per_input);
    for (size_t m = 0; m < meshes.size(); ++m) {
        const auto& [path, is_val] = meshes[m];
        const int count = is_val ? a.val_per_input : a.per_input;
        const std::string stem = fs::path(path).stem().string();
        PartMesh mesh;
        std::vector<ScanPair> pairs;
        try {
            mesh = normalize_to_unit_diagonal(read_part_file(path), path);
        } catch (const DataError& e) {
            if (on_bad == OnBad::Fail) throw;
            warn(std::string(e.what()) + " (mesh skipped)");
            ++skipped;
            done += size_t(count);
            continue;
        }
        for (int j = 0; j < count; ++j) {
            Rng rng(derive_seed(g.seed, 1000 + m, uint64_t(j)));
            try {
                pairs.push_back(make_scan_pair(mesh, a.scan, rng, path));
            } catch (const DataError& e) {
                if (on_bad == OnBad::Fail) throw;
                warn(std::string(e.what()) + " (pair " + std::to_string(j) + " skipped)");
                ++skipped_pairs;
            }
            bar.update(++done, total);
        }
        if (pairs.empty()) {
            ++skipped;
            continue;
        }
        (is_val ? va_meshes : tr_meshes).push_back(stem);
        for (size_t j = 0; j < pairs.size(); ++j) {
            const std::string key = key_of(g.name, stem, "pair_" + std::to_string(j));
            w->add_object(key, pairs[j].object());
            scans.add(key, is_val ? "val" : "train", stem, pairs[j]);
            (is_val ? va : tr).push_back(key);
        }
    }
    if (tr.empty() && va.empty()) throw rpf::Error("no input could be used");
    w->finish(tr, va);
    scans.finish();
    std::string vm;
    for (const auto& s : va_meshes) vm += (vm.empty() ? "" : " ") + s;
    std::fprintf(
        stderr,
        "wrote %s: %zu train pairs from %zu meshes + %zu val pairs from %zu other meshes (%s), "
        "%zu meshes and %zu pairs skipped, unposed scans in %s_scans/, in %.1fs\n",
        g.name.c_str(), tr.size(), tr_meshes.size(), va.size(), va_meshes.size(), vm.c_str(),
        skipped, skipped_pairs, g.name.c_str(), bar.elapsed());
    return 0;
}

int run_data(int argc, char** argv) {
    CLI::App app{"Dataset tools: inspect, generate and convert data in the official layouts"};
    app.require_subcommand(1);

    auto* info = app.add_subcommand(
        "info", "per dataset and split: objects, part-count range, meshes or points, problems");
    std::string info_path;
    bool json = false, deep = false;
    info->add_option("path", info_path, "data root, .hdf5 file or PLY dataset folder")->required();
    info->add_flag("--json", json, "one JSON object on stdout (problems go to stderr)");
    info->add_flag("--deep", deep, "read and validate every object (slow on big files)");

    auto* gen = app.add_subcommand("gen", "generate assembly data");
    gen->require_subcommand(1);
    GenCommon gc, gf, gp;
    auto* cyl = gen->add_subcommand("cylinders",
                                    "the paper's cylinder toy set (train: horizontal cuts; "
                                    "val: horizontal, axial and random cuts)");
    add_common(cyl, gc, "cylinders");
    size_t n_train = 6000, n_test = 600;
    cyl->add_option("--train", n_train, "training objects");
    cyl->add_option("--test", n_test, "test objects (per cut scheme)");
    std::string train_cuts = "horizontal";
    cyl->add_option(
           "--train-cuts", train_cuts,
           "horizontal (the paper's training set) | all (horizontal, axial and random-plane "
           "cuts in turn)")
        ->check(CLI::IsMember({"horizontal", "all"}));

    auto* fr =
        gen->add_subcommand("fracture", "cut watertight meshes into closed parts by random planes");
    add_common(fr, gf, "fracture");
    std::vector<std::string> meshes;
    int min_parts = 2, max_parts = 20, per_mesh = 10;
    fr->add_option("--mesh", meshes, "watertight meshes (.ply .obj .stl .off)")
        ->required()
        ->check(CLI::ExistingFile);
    fr->add_option("--min-parts", min_parts, "fewest parts per object");
    fr->add_option("--max-parts", max_parts, "most parts per object");
    fr->add_option("--per-mesh", per_mesh, "fractured objects per mesh");
    fr->add_option("--val-fraction", gf.val_fraction, "share of objects in the val split");
    fr->add_option("--on-bad-object", gf.on_bad, "a mesh that is not closed/manifold: skip or fail")
        ->check(CLI::IsMember({"skip", "fail"}));

    auto* pr =
        gen->add_subcommand("pairs",
                            "registration pairs: two depth scans of one mesh (z-buffer views with "
                            "depth noise, outliers and estimated normals), split by mesh");
    add_common(pr, gp, "pairs");
    PairsArgs pa;
    pr->add_option("--input", pa.inputs, "triangle meshes (.ply .obj .stl .off)")
        ->required()
        ->check(CLI::ExistingFile);
    pr->add_option("--val-input", pa.val_inputs,
                   "meshes for the val split only (default: --val-fraction of the inputs)")
        ->check(CLI::ExistingFile);
    pr->add_option("--val-fraction", gp.val_fraction,
                   "share of the MESHES whose pairs form the val split")
        ->capture_default_str();
    pr->add_option("--per-input", pa.per_input, "pairs per training mesh")->capture_default_str();
    pr->add_option("--val-per-input", pa.val_per_input,
                   "pairs per val mesh (default: --per-input)");
    pr->add_option("--points", pa.scan.points, "points per scan, outliers included")
        ->capture_default_str();
    pr->add_option("--noise", pa.scan.noise, "std of the depth error along each ray, in diagonals")
        ->capture_default_str();
    pr->add_option("--outliers", pa.outliers,
                   "share of outliers per scan, MIN,MAX (drawn uniformly)")
        ->capture_default_str();
    pr->add_option("--outlier-distance", pa.scan.outlier_distance,
                   "outliers lie farther than this from the surface (diagonals)")
        ->capture_default_str();
    pr->add_option("--distance", pa.distance,
                   "camera distance from the object centre, MIN,MAX diagonals")
        ->capture_default_str();
    pr->add_option("--coverage", pa.coverage,
                   "accepted visible share of the surface per scan, MIN,MAX")
        ->capture_default_str();
    pr->add_option("--overlap", pa.overlap,
                   "target overlap of the two views, MIN,MAX (visible area in both / the smaller)")
        ->capture_default_str();
    pr->add_option("--image", pa.scan.image, "depth image side in pixels")->capture_default_str();
    pr->add_option("--normal-k", pa.scan.normal_k, "neighbours of the PCA normal estimate")
        ->capture_default_str();
    pr->add_option("--on-bad-object", gp.on_bad,
                   "an unreadable mesh or a pair without usable views: skip or fail")
        ->check(CLI::IsMember({"skip", "fail"}));

    std::string conv_in, conv_out, conv_bad = "fail";
    bool conv_over = false;
    auto* ex = app.add_subcommand("export-ply", "official HDF5 file -> official PLY folder layout");
    auto* im = app.add_subcommand("import-ply", "official PLY dataset folder -> <out>/<name>.hdf5");
    for (auto* c : {ex, im}) {
        c->add_option("input", conv_in,
                      c == ex ? "the .hdf5 file" : "the PLY dataset folder (holding data_split/)")
            ->required();
        c->add_option("--out", conv_out, "data root to write into")->required();
        c->add_option("--on-bad-object", conv_bad, "skip or fail")
            ->check(CLI::IsMember({"skip", "fail"}));
        c->add_flag("--overwrite", conv_over, "replace an existing dataset of that name");
    }

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        return app.exit(e);
    }
    if (info->parsed()) return cmd_info(info_path, json, deep);
    if (cyl->parsed()) return gen_cylinders(gc, n_train, n_test, train_cuts);
    if (fr->parsed()) return gen_fracture(gf, meshes, min_parts, max_parts, per_mesh);
    if (pr->parsed()) return gen_pairs(gp, pa);
    if (ex->parsed() || im->parsed()) {
        ProgressBar bar(ex->parsed() ? "export-ply" : "import-ply");
        auto prog = [&](size_t d, size_t t) { bar.update(d, t); };
        const size_t n =
            ex->parsed() ? export_ply(conv_in, conv_out, parse_on_bad(conv_bad), conv_over, prog)
                         : import_ply(conv_in, conv_out, parse_on_bad(conv_bad), conv_over, prog);
        std::fprintf(stderr, "wrote %zu objects to %s in %.1fs\n", n, conv_out.c_str(),
                     bar.elapsed());
        return 0;
    }
    return 2;
}

}  // namespace

RPF_COMMAND("data", "dataset tools: info, gen cylinders|fracture|pairs, export-ply, import-ply",
            run_data);
