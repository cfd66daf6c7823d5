// The inference pipeline under every interface (`rpf assemble` / `rpf register`, the C API,
// Python): parts as points (optionally normals and triangles) -> ranked pose hypotheses. No file
// I/O besides loading the model: the callers read meshes (datasets/mesh_io) and write results.
//
// Steps (the official eval pipeline, reference-model §9, §11): sample N points over the parts
// (area-proportional surface sampling for meshes, N/P points per part for point sets), centre and
// scale the object into the model frame, centre each part (not rotated: the parts are already
// unposed), encode once, integrate K generations of the flow, fit one rigid pose per part and
// generation (Kabsch), map the poses back to the caller's frame and units (x' = R x + t), and rank
// the generations by the rigidity of their fits (lower is better).
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "datasets/batch.hpp"
#include "model/infer/assemble.hpp"
#include "model/io/bundle.hpp"

namespace rpf {

// Shipped models (model/weights/ in the source tree, share/rpf/ when installed).
constexpr const char* kDefaultAssemblyModel = "cylinders-small.safetensors";
constexpr const char* kDefaultRegistrationModel = "pairs-small.safetensors";

// The first of dirs/<file> that exists; throws rpf::Error naming the file and every place looked.
std::string find_shipped_model(const std::string& file, const std::vector<std::string>& dirs);

// A model ready for inference, with what its file says about its use.
struct InferenceModel {
    std::unique_ptr<ModelBundle> bundle;
    std::string path;
    int num_points = 0;  // points per object it was trained with (train_state), else the preset's
    // __metadata__ "task": "assembly" (multi-part shape assembly) or "registration" (pairs);
    // "" when the file does not say (older files, official checkpoints).
    std::string task;
};
// Throws rpf::Error naming the file: unreadable, not a checkpoint, not a flow model (an
// encoder-only `rpf pretrain` file, a DiT without an encoder), mismatched tensors.
InferenceModel load_inference_model(Device& dev, const std::string& path);

struct AssembleOptions {
    int num_points = 0;  // N sampled over all parts; <= 0: the model's num_points
    int steps = 50;      // ODE steps (official config value)
    Integrator integrator = Integrator::kEuler;
    int hypotheses = 1;          // K generations, ranked best first
    uint64_t seed = 0;           // every random draw (point sampling, noise, PTv3 order shuffle)
    bool deterministic = false;  // PTv3: the serialization orders unshuffled
    int anchor_part = -1;        // -1: the part with the most points (official)
    bool refine = false;  // registration: point-to-plane ICP of every hypothesis on the full parts
    // Optional initial noise x_1 per hypothesis, (N, 3) each in the model frame; empty: from seed.
    std::vector<std::vector<float>> noise;
    // Called after every flow-model call (done, total); it may throw to stop the call.
    std::function<void(int64_t done, int64_t total)> progress;
};

struct AssemblyResult {
    std::vector<AssemblyHypothesis> hypotheses;  // best first
    std::vector<std::string> warnings;           // for the user (the CLI prints them)
    int num_points = 0;                          // N the model saw
};

// Parts from flat arrays: points (sum(part_sizes), 3), normals of the same shape or nullptr,
// faces (sum(face_counts), 3) triangle indices local to each part or nullptr (point sets).
// Validated as every reader validates (2..64 parts, no empty part, finite values, faces in
// range): throws data::DataError naming the part.
data::ObjectData parts_from_arrays(const float* points, const float* normals,
                                   const int64_t* part_sizes, int n_parts,
                                   const int32_t* faces = nullptr,
                                   const int64_t* face_counts = nullptr);

// The parts after the pipeline and the encoder: everything a sampler needs, computed once.
struct EncodedParts {
    data::Sample sample;  // model-frame points and the transforms back to the caller's frame
    data::Batch batch;    // collate({sample})
    DeviceBatch db;
    ag::Var feats;  // (N, C) encoder features
    std::vector<std::string> warnings;
    std::map<int64_t, DeviceBatch> tiled;  // batch size B -> the object repeated B times
    std::map<int64_t, ag::Var> tiled_feats;
};
std::unique_ptr<EncodedParts> encode_parts(InferenceModel& m, const data::ObjectData& parts,
                                           const AssembleOptions& o);
// One flow-model call for B states of the encoded object: x_t (B, N, 3) in the model frame,
// t (B,) in the official convention (t = 1 noise, t = 0 data); returns v (B, N, 3), the
// integration being x <- x - dt v from t = 1 to 0.
std::vector<float> encoded_velocity(InferenceModel& m, EncodedParts& e, const float* x_t,
                                    const float* t, int64_t batch);
// The K generations of the sampler, ranked.
AssemblyResult assemble_encoded(InferenceModel& m, EncodedParts& e, const AssembleOptions& o);
// All of it: parts -> ranked hypotheses.
AssemblyResult assemble_parts(InferenceModel& m, const data::ObjectData& parts,
                              const AssembleOptions& o);

// Pairwise registration: the target is part 0 and the anchor (as pairs are trained), the source
// is posed against it; for anchor-free models the model frame's scale comes from the parts' own
// extents, not from their union (their placement is unknown). Each hypothesis has two poses in the
// target's frame: [0] T_target_source (source -> target), [1] the identity. o.anchor_part is
// ignored. Point sets without normals get PCA normals (16 neighbours, oriented toward the origin of
// their frame: the sensor of a scan), as the registration pairs are trained. Hypotheses are ranked
// by their overlap (the share of source points within 2 % of the target's diagonal of a target
// point, higher first); with o.refine each is refined by ICP first (model/infer/registration.hpp).
AssemblyResult register_pair(InferenceModel& m, const data::PartMesh& source,
                             const data::PartMesh& target, const AssembleOptions& o);

// 4x4 row-major of a pose (x' = R x + t) and back.
std::array<double, 16> pose_matrix(const data::RigidPose& p);

}  // namespace rpf
