// Overlap prediction on part files (see overlap_files.hpp).
#include "model/infer/overlap_files.hpp"

#include <sys/stat.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <sstream>

#include <nlohmann/json.hpp>

#include "datasets/mesh_io.hpp"
#include "datasets/pipeline.hpp"
#include "model/io/encoder_checkpoint.hpp"

namespace rpf {

void overlap_colour(float p, uint8_t rgb[3]) {
    const float q = std::min(1.0f, std::max(0.0f, std::isfinite(p) ? p : 0.0f));
    rgb[0] = static_cast<uint8_t>(std::lround(255.0f * q));
    rgb[1] = 0;
    rgb[2] = static_cast<uint8_t>(255 - rgb[0]);
}

std::string encode_overlap_ply(const float* xyz, const float* normals, const float* prob,
                               size_t n) {
    std::ostringstream h;
    h << "ply\nformat binary_little_endian 1.0\n"
      << "comment rpf overlap: predicted overlap probability, colour blue (0) to red (1)\n"
      << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n";
    if (normals) h << "property float nx\nproperty float ny\nproperty float nz\n";
    h << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
      << "property float overlap_probability\nend_header\n";
    std::string out = h.str();
    const size_t stride = (normals ? 6 : 3) * 4 + 3 + 4;
    const size_t base = out.size();
    out.resize(base + n * stride);
    char* w = &out[base];
    for (size_t i = 0; i < n; ++i) {
        std::memcpy(w, xyz + 3 * i, 12), w += 12;
        if (normals) std::memcpy(w, normals + 3 * i, 12), w += 12;
        uint8_t rgb[3];
        overlap_colour(prob[i], rgb);
        std::memcpy(w, rgb, 3), w += 3;
        std::memcpy(w, prob + i, 4), w += 4;
    }
    return out;
}

std::vector<PartOverlap> predict_overlap_files(Device& dev, const std::string& ckpt,
                                               const std::vector<std::string>& parts_in,
                                               const std::string& out_dir,
                                               const OverlapFilesOptions& opt) {
    namespace fs = std::filesystem;
    std::vector<std::string> files = parts_in;
    if (files.size() == 1 && fs::is_directory(files[0])) files = data::list_part_files(files[0]);
    RPF_CHECK(files.size() >= 2, "overlap: at least 2 part files are needed, got ", files.size());
    RPF_CHECK(files.size() <= static_cast<size_t>(data::kMaxParts), "overlap: at most ",
              data::kMaxParts, " parts are supported, got ", files.size());
    SafeTensors st;
    auto m = load_overlap_model(dev, ckpt, &st);
    int n = opt.num_points;
    if (n <= 0) {
        n = data::kNumPoints;
        if (auto it = st.metadata.find("train_state"); it != st.metadata.end())
            n = nlohmann::json::parse(it->second).value("num_points", n);
    }
    RPF_CHECK(n >= int(files.size()) * 3, "overlap: --num-points ", n, " is too small for ",
              files.size(), " parts");
    data::ObjectData obj = data::load_part_files(files);
    for (size_t p = 0; p < obj.parts.size(); ++p)
        RPF_CHECK(obj.parts[p].num_vertices() >= 3, files[p],
                  ": a part needs at least 3 points, this one has ", obj.parts[p].num_vertices());
    data::Sample s =
        data::make_sample(obj, data::PipelineOptions::for_assembly(n), data::UpAxis::Y, opt.seed);
    data::Batch b = data::collate({s}, true);
    DeviceBatch db = upload_batch(dev, b);
    m->set_training(false);
    m->set_seed(opt.seed);
    m->set_deterministic(opt.deterministic);
    std::vector<float> logits = overlap_logits(*m, db);

    mkdir(out_dir.c_str(), 0755);
    RPF_CHECK(fs::is_directory(out_dir), "overlap: cannot create output folder ", out_dir);
    std::vector<PartOverlap> res;
    nlohmann::json j;
    j["checkpoint"] = ckpt;
    j["num_points"] = n;
    j["seed"] = opt.seed;
    j["colour"] = "blue (probability 0) to red (1); PLY property overlap_probability";
    j["parts"] = nlohmann::json::array();
    size_t off = 0;
    for (size_t p = 0; p < files.size(); ++p) {
        const size_t np = static_cast<size_t>(s.points_per_part[p]);
        std::vector<float> xyz(3 * np), nrm, prob(np);
        data::input_to_file(s, int(p), &s.pointclouds[3 * off], np, xyz.data());
        if (s.has_normals) {
            // Directions through the same affine map: f(x + n) - f(x), renormalised.
            std::vector<float> tip(3 * np), tip_file(3 * np);
            for (size_t i = 0; i < 3 * np; ++i)
                tip[i] = s.pointclouds[3 * off + i] + s.normals[3 * off + i];
            data::input_to_file(s, int(p), tip.data(), np, tip_file.data());
            nrm.resize(3 * np);
            for (size_t i = 0; i < np; ++i) {
                double d[3], len = 0;
                for (int k = 0; k < 3; ++k)
                    d[k] = tip_file[3 * i + k] - xyz[3 * i + k], len += d[k] * d[k];
                len = std::sqrt(len);
                for (int k = 0; k < 3; ++k) nrm[3 * i + k] = len > 0 ? float(d[k] / len) : 0.0f;
            }
        }
        PartOverlap po;
        po.file = files[p];
        po.points = static_cast<int64_t>(np);
        double sum = 0;
        int64_t above = 0;
        for (size_t i = 0; i < np; ++i) {
            prob[i] = overlap_probability(logits[off + i]);
            sum += prob[i];
            above += prob[i] > 0.5f;
        }
        po.mean_probability = np ? sum / double(np) : 0.0;
        po.fraction_above_half = np ? double(above) / double(np) : 0.0;
        po.ply =
            out_dir + "/" + std::to_string(p) + "_" + fs::path(files[p]).stem().string() + ".ply";
        data::atomic_write_file(
            po.ply,
            encode_overlap_ply(xyz.data(), nrm.empty() ? nullptr : nrm.data(), prob.data(), np));
        j["parts"].push_back({{"file", po.file},
                              {"ply", po.ply},
                              {"points", po.points},
                              {"mean_probability", po.mean_probability},
                              {"fraction_above_0.5", po.fraction_above_half}});
        res.push_back(po);
        off += np;
    }
    data::atomic_write_file(out_dir + "/overlap.json", j.dump(2) + "\n");
    return res;
}

}  // namespace rpf
