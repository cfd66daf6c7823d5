// The inference pipeline (see pipeline.hpp).
#include "model/infer/pipeline.hpp"

#include <sys/stat.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "datasets/normals.hpp"
#include "host/error.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/infer/registration.hpp"

namespace rpf {

namespace {

// max over two unposed scans of each one's own extent / the assembled pair's extent: median
// over 100 generated pairs (the "reg" helper's measurement; 5-95 %: 0.93-1.25).
constexpr double kPairExtentRatio = 1.06;

bool file_exists(const std::string& p) {
    struct stat s;
    return stat(p.c_str(), &s) == 0 && S_ISREG(s.st_mode);
}

// Why a safetensors file that load_model rejected is not a flow model, or "" if it looks like one.
std::string not_a_flow_model(const SafeTensors& st) {
    bool dit = false, encoder = false, overlap = false;
    for (const auto& [name, t] : st.tensors) {
        if (name.find("transformer_layers.") != std::string::npos) dit = true;
        if (name.rfind("encoder.", 0) == 0 || name.rfind("feature_extractor.", 0) == 0)
            encoder = true;
        if (name.find("overlap") != std::string::npos) overlap = true;
    }
    if (dit) return "";
    if (encoder || overlap || st.metadata.count("encoder"))
        return "it holds an encoder but no flow model (no transformer_layers.* tensors): an "
               "overlap-pretraining checkpoint from `rpf pretrain`? Use it with `rpf train "
               "--encoder-ckpt`, and give a checkpoint of `rpf train` here";
    return "it has no flow-model tensors (transformer_layers.*): not an rpf-cl model";
}

}  // namespace

std::string find_shipped_model(const std::string& file, const std::vector<std::string>& dirs) {
    std::string looked;
    for (const auto& d : dirs) {
        if (d.empty()) continue;
        if (file_exists(d + "/" + file)) return d + "/" + file;
        looked += (looked.empty() ? "" : ", ") + d;
    }
    throw Error("the shipped model " + file + " was not found (looked in " + looked +
                "); give a model file explicitly");
}

InferenceModel load_inference_model(Device& dev, const std::string& path) {
    RPF_CHECK(file_exists(path), path, ": no such model file");
    InferenceModel m;
    m.path = path;
    SafeTensors st;
    try {
        m.bundle = load_model(dev, path, &st);
    } catch (const Error& e) {
        // a readable safetensors file of the wrong kind: say what it is; anything else (corrupt,
        // an official .ckpt that failed) keeps load_model's message
        std::string why;
        try {
            why = not_a_flow_model(read_safetensors(path));
        } catch (const std::exception&) {
        }
        if (!why.empty()) throw Error(path + ": not a flow model: " + why);
        throw;
    }
    m.num_points = m.bundle->cfg.num_points;
    auto meta = [&](const char* key) -> nlohmann::json {
        auto it = st.metadata.find(key);
        if (it == st.metadata.end()) return nullptr;
        try {
            return nlohmann::json::parse(it->second);
        } catch (const std::exception&) {
            return it->second;  // a plain string
        }
    };
    nlohmann::json ts = meta("train_state");
    if (ts.is_object()) m.num_points = ts.value("num_points", m.num_points);
    nlohmann::json task = meta("task");
    if (task.is_string()) m.task = task.get<std::string>();
    RPF_CHECK(m.num_points > 0, path, ": the model's points per object (", m.num_points,
              ") is not positive");
    return m;
}

data::ObjectData parts_from_arrays(const float* points, const float* normals,
                                   const int64_t* part_sizes, int n_parts, const int32_t* faces,
                                   const int64_t* face_counts) {
    data::ObjectData obj;
    obj.dataset = obj.key = "input";
    obj.source = "parts";
    RPF_CHECK(n_parts >= 0, "parts: n_parts is negative (", n_parts, ")");
    int64_t voff = 0, foff = 0;
    for (int p = 0; p < n_parts; ++p) {
        const int64_t n = part_sizes[p];
        if (n < 0)
            throw data::DataError(
                "parts", "",
                "part " + std::to_string(p) + " has a negative size (" + std::to_string(n) + ")");
        data::PartMesh part;
        part.name = std::to_string(p);
        part.vertices.assign(points + 3 * voff, points + 3 * (voff + n));
        if (normals) part.normals.assign(normals + 3 * voff, normals + 3 * (voff + n));
        if (faces && face_counts) {
            const int64_t f = face_counts[p];
            if (f < 0)
                throw data::DataError("parts", "",
                                      "part " + std::to_string(p) + " has a negative face count");
            part.faces.assign(faces + 3 * foff, faces + 3 * (foff + f));
            foff += f;
        }
        voff += n;
        obj.parts.push_back(std::move(part));
    }
    data::validate_object(obj);
    return obj;
}

namespace {

std::vector<std::string> task_warnings(const InferenceModel& m, int n_parts, bool registration) {
    std::vector<std::string> w;
    // (issue 15) the anchor of an anchor-fixed model stays where it is given; in a registration
    // that is the target, which is what the caller wants
    if (!registration && !m.bundle->objective.anchor_free)
        w.push_back(m.path +
                    " is an anchor-fixed model: the anchor (the largest part) is kept where "
                    "it is and the other parts are placed relative to it; give the anchor in its "
                    "assembled place, or use an anchor-free model");
    if (m.task.empty()) return w;
    if (registration && m.task != "registration")
        w.push_back(m.path + " was trained for '" + m.task +
                    "', not pairwise registration: the poses may be poor (a registration model: "
                    "model/weights/" +
                    kDefaultRegistrationModel + ")");
    if (!registration && m.task == "registration" && n_parts > 2)
        w.push_back(m.path + " was trained for pairwise registration; assembling " +
                    std::to_string(n_parts) + " parts with it may give poor poses");
    if (m.task != "assembly" && m.task != "registration")
        w.push_back(m.path + ": unknown task '" + m.task + "' in the model's metadata");
    return w;
}

void check_options(const AssembleOptions& o) {
    RPF_CHECK(o.steps >= 1, "assemble: steps must be >= 1, got ", o.steps);
    RPF_CHECK(o.hypotheses >= 1, "assemble: hypotheses must be >= 1, got ", o.hypotheses);
}

SamplerConfig sampler_config(const AssembleOptions& o) {
    SamplerConfig sc;
    sc.integrator = o.integrator;
    sc.steps = o.steps;
    sc.generations = o.hypotheses;
    sc.seed = o.seed;
    sc.noise = o.noise;
    sc.on_velocity = o.progress;
    return sc;
}

data::PipelineOptions pipeline_options(const InferenceModel& m, const AssembleOptions& o) {
    data::PipelineOptions po =
        data::PipelineOptions::for_assembly(o.num_points > 0 ? o.num_points : m.num_points);
    po.anchor_free = m.bundle->objective.anchor_free;
    po.anchor_part = o.anchor_part;
    return po;
}

std::unique_ptr<EncodedParts> encode_with(InferenceModel& m, const data::ObjectData& parts,
                                          const AssembleOptions& o, const data::PipelineOptions& po,
                                          bool registration) {
    check_options(o);
    data::validate_object(parts);
    ModelBundle& b = *m.bundle;
    // PTv3: the order shuffle per `deterministic`, seeded from the call's seed
    PointEncoder& enc = b.rf->mutable_encoder();
    enc.set_deterministic(o.deterministic);
    enc.set_seed(o.seed ^ 0x70747633ull);  // "ptv3": a stream apart from the noise
    auto e = std::make_unique<EncodedParts>();
    e->sample = data::sample_object(parts, po, data::UpAxis::Y, o.seed);
    e->batch = data::collate({e->sample}, true);
    e->db = upload_batch(b.rf->device(), e->batch);
    e->feats = b.rf->encode_eval(e->db);
    e->warnings = task_warnings(m, int(parts.parts.size()), registration);
    return e;
}

std::unique_ptr<EncodedParts> encode_impl(InferenceModel& m, const data::ObjectData& parts,
                                          const AssembleOptions& o, bool registration) {
    return encode_with(m, parts, o, pipeline_options(m, o), registration);
}

AssemblyResult sample_and_rank(InferenceModel& m, EncodedParts& e, const AssembleOptions& o) {
    check_options(o);
    ModelBundle& b = *m.bundle;
    auto gens = b.rf->sample(e.db, b.objective, sampler_config(o), e.feats);
    AssemblyResult r;
    r.hypotheses = rank_assembly_hypotheses(e.sample, e.batch, gens);
    r.warnings = e.warnings;
    r.num_points = e.sample.num_points;
    return r;
}

}  // namespace

std::unique_ptr<EncodedParts> encode_parts(InferenceModel& m, const data::ObjectData& parts,
                                           const AssembleOptions& o) {
    return encode_impl(m, parts, o, false);
}

std::vector<float> encoded_velocity(InferenceModel& m, EncodedParts& e, const float* x_t,
                                    const float* t, int64_t batch) {
    RPF_CHECK(batch >= 1, "velocity: batch must be >= 1, got ", batch);
    const int64_t N = e.sample.num_points;
    RPF_CHECK(batch <= (int64_t(1) << 31) / (N * 3), "velocity: batch ", batch, " is too large");
    for (int64_t i = 0; i < batch; ++i)
        RPF_CHECK(std::isfinite(t[i]) && t[i] >= 0.f && t[i] <= 1.f, "velocity: t[", i,
                  "] = ", t[i], " is outside [0, 1]");
    for (int64_t i = 0; i < batch * N * 3; ++i)
        RPF_CHECK(std::isfinite(x_t[i]), "velocity: x_t has a non-finite value at point ", i / 3);
    RectifiedFlow& rf = *m.bundle->rf;
    if (!e.tiled.count(batch)) {
        // the object repeated B times; its features are tiled, never re-encoded
        std::vector<data::Sample> copies(size_t(batch), e.sample);
        e.tiled[batch] = upload_batch(rf.device(), data::collate(std::move(copies), false));
        std::vector<float> f = e.feats->value.to_host(), tiled;
        tiled.reserve(f.size() * size_t(batch));
        for (int64_t i = 0; i < batch; ++i) tiled.insert(tiled.end(), f.begin(), f.end());
        const int64_t C = e.feats->value.shape().back();
        e.tiled_feats[batch] = ag::constant(Tensor::from_host(rf.device(), {batch * N, C}, tiled));
    }
    std::vector<float> x(x_t, x_t + batch * N * 3), tt(t, t + batch);
    return rf.velocity_host(e.tiled[batch], e.tiled_feats[batch], x, tt);
}

AssemblyResult assemble_encoded(InferenceModel& m, EncodedParts& e, const AssembleOptions& o) {
    return sample_and_rank(m, e, o);
}

AssemblyResult assemble_parts(InferenceModel& m, const data::ObjectData& parts,
                              const AssembleOptions& o) {
    auto e = encode_impl(m, parts, o, false);
    return sample_and_rank(m, *e, o);
}

std::array<double, 16> pose_matrix(const data::RigidPose& p) {
    std::array<double, 16> T{};
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) T[4 * i + j] = p.R[3 * i + j];
        T[4 * i + 3] = p.t[i];
    }
    T[15] = 1;
    return T;
}

namespace {
// L-inf extent of a part about its own centroid (as the pipeline's max|coord|).
double part_extent(const data::PartMesh& m) {
    const size_t n = m.num_vertices();
    double c[3] = {0, 0, 0}, e = 0;
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k) c[k] += m.vertices[3 * i + k];
    for (int k = 0; k < 3; ++k) c[k] /= double(n);
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k) e = std::max(e, std::fabs(m.vertices[3 * i + k] - c[k]));
    return e;
}
}  // namespace

AssemblyResult register_pair(InferenceModel& m, const data::PartMesh& source,
                             const data::PartMesh& target, const AssembleOptions& o) {
    // (issue 15) a model trained for multi-part assembly is refused; one that does not say its
    // task (older files, the official checkpoints, trained on both kinds of data) is used as is
    RPF_CHECK(m.task != "assembly", m.path,
              " was trained for multi-part assembly (__metadata__ task 'assembly'), not pairwise "
              "registration: give a registration model (the default, model/weights/",
              kDefaultRegistrationModel, ", or one trained with rpf train --task registration)");
    data::ObjectData obj;
    obj.dataset = obj.key = "register";
    obj.source = "pair";
    // as the pairs are trained: the target is part 0 and the anchor
    obj.parts = {target, source};
    obj.parts[0].name = "target";
    obj.parts[1].name = "source";
    data::validate_object(obj);
    const double origin[3] = {0, 0, 0};
    for (auto& part : obj.parts)
        if (part.normals.empty() && !part.has_faces() && part.num_vertices() >= 3)
            part.normals = data::estimate_normals(part.vertices, 16, origin);
    data::PipelineOptions po = pipeline_options(m, o);
    po.anchor_part = 0;
    // Anchor-free models (every part centred): the scale from the parts' own extents, not from
    // their placement (unknown to the model): the union of two unposed scans is ~1.33x the
    // assembled object's extent (median over 100 generated pairs), the larger of the two parts'
    // own extents ~1.06x. Anchor-fixed models keep the anchor where it lies in the object frame,
    // so they keep the union's centre and scale, as `rpf assemble` does.
    if (m.bundle->objective.anchor_free)
        po.extent =
            std::max(part_extent(obj.parts[0]), part_extent(obj.parts[1])) / kPairExtentRatio;
    auto e = encode_with(m, obj, o, po, true);
    AssemblyResult r = sample_and_rank(m, *e, o);
    // into the target's frame: T_target_source = T_target^-1 T_source (both into the common frame)
    for (auto& h : r.hypotheses) {
        const data::RigidPose &t = h.poses[0], &s = h.poses[1];
        data::RigidPose rel;
        for (int i = 0; i < 3; ++i) {
            for (int j = 0; j < 3; ++j) {
                double acc = 0;
                for (int k = 0; k < 3; ++k) acc += t.R[3 * k + i] * s.R[3 * k + j];  // Rt^T Rs
                rel.R[3 * i + j] = acc;
            }
            double acc = 0;
            for (int k = 0; k < 3; ++k)
                acc += t.R[3 * k + i] * (s.t[k] - t.t[k]);  // Rt^T (ts - tt)
            rel.t[i] = acc;
        }
        h.poses = {rel, data::RigidPose()};
        const std::vector<float>& src = obj.parts[1].vertices;
        const std::vector<float>& tgt = obj.parts[0].vertices;
        if (o.refine) {
            RefineResult icp = refine_icp(src, tgt, obj.parts[0].normals, rel);
            h.poses[0] = icp.pose;
        }
        h.overlap = overlap_score(src, tgt, h.poses[0], default_overlap_tau(tgt));
    }
    std::stable_sort(r.hypotheses.begin(), r.hypotheses.end(),
                     [](const AssemblyHypothesis& a, const AssemblyHypothesis& b) {
                         return a.overlap > b.overlap;
                     });
    return r;
}

}  // namespace rpf
