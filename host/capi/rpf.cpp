// The C API of librpf (rpf/rpf.h) over the inference pipeline (model/infer/pipeline.hpp). Every
// entry point runs its body inside guard(), which turns every exception into a status and this
// thread's last-error message; nothing else leaves the library.
#define RPF_BUILDING_LIBRARY 1
#include "rpf/rpf.h"

#include <dlfcn.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <new>
#include <string>
#include <utility>
#include <vector>

#include "datasets/common.hpp"
#include "host/device.hpp"
#include "host/env.hpp"
#include "host/error.hpp"
#include "model/infer/pipeline.hpp"

#ifndef RPF_PROJECT_VERSION
#define RPF_PROJECT_VERSION "unknown"
#endif
#ifndef RPF_LIB_TO_DATA
#define RPF_LIB_TO_DATA "../share/rpf"  // <libdir> -> <datadir>/rpf, set by CMake
#endif

namespace {

thread_local std::string t_last_error;

// A failure with its status, thrown inside guard().
struct Failure {
    rpf_status status;
    std::string msg;
};
struct Aborted {};

[[noreturn]] void fail(rpf_status s, const std::string& msg) { throw Failure{s, msg}; }

rpf_status set_error(rpf_status s, const char* fn, const std::string& msg) {
    try {
        t_last_error = std::string(fn) + ": " + msg;
    } catch (...) {
        // out of memory for the message itself: keep the old one
    }
    return s;
}

// Runs f; `other` is the status of an rpf::Error that is not more specific (it depends on the
// phase: a bad model while loading, bad input while sampling).
template <typename F>
rpf_status guard(const char* fn, rpf_status other, F&& f) {
    try {
        f();
        return RPF_OK;
    } catch (const Failure& e) {
        return set_error(e.status, fn, e.msg);
    } catch (const Aborted&) {
        return set_error(RPF_ERR_ABORTED, fn, "stopped by the progress callback");
    } catch (const rpf::data::DataError& e) {
        return set_error(RPF_ERR_BAD_INPUT, fn, e.what());
    } catch (const rpf::OutOfMemory& e) {
        return set_error(RPF_ERR_OUT_OF_MEMORY, fn, e.what());
    } catch (const rpf::ClBuildError& e) {
        return set_error(RPF_ERR_DEVICE, fn, e.what());
    } catch (const rpf::ClError& e) {
        return set_error(RPF_ERR_DEVICE, fn, e.what());
    } catch (const rpf::Error& e) {
        return set_error(other, fn, e.what());
    } catch (const std::bad_alloc&) {
        return set_error(RPF_ERR_OUT_OF_MEMORY, fn, "out of host memory");
    } catch (const std::exception& e) {
        return set_error(RPF_ERR_INTERNAL, fn, e.what());
    } catch (...) {
        return set_error(RPF_ERR_INTERNAL, fn, "unknown exception");
    }
}

struct ContextImpl {
    std::mutex mu;  // calls on one context take turns
    std::unique_ptr<rpf::Device> dev;
    std::string device_name;
};

std::string library_dir() {
    Dl_info info;
    if (dladdr(reinterpret_cast<void*>(&rpf_abi_version), &info) && info.dli_fname) {
        std::string p = info.dli_fname;
        auto slash = p.find_last_of('/');
        return slash == std::string::npos ? "." : p.substr(0, slash);
    }
    return ".";
}

std::string default_model(int32_t task) {
    if (task != RPF_TASK_ASSEMBLY && task != RPF_TASK_REGISTRATION)
        fail(RPF_ERR_INVALID_ARGUMENT,
             "task " + std::to_string(task) +
                 " is not RPF_TASK_ASSEMBLY (0) or RPF_TASK_REGISTRATION (1)");
    const char* file =
        task == RPF_TASK_ASSEMBLY ? rpf::kDefaultAssemblyModel : rpf::kDefaultRegistrationModel;
    std::vector<std::string> dirs;
    if (const auto d = rpf::env::text(rpf::env::Knob::kWeightsDir)) dirs.push_back(*d);
    dirs.push_back(library_dir() + "/" RPF_LIB_TO_DATA);  // installed
    if (std::string(RPF_LIB_TO_DATA) != "../share/rpf")
        dirs.push_back(library_dir() + "/../share/rpf");  // build tree
    try {
        return rpf::find_shipped_model(file, dirs);
    } catch (const rpf::Error& e) {
        fail(RPF_ERR_NOT_FOUND, e.what());
    }
}

// The caller's struct over the library's defaults: a smaller struct_size (an older header) keeps
// the defaults of the fields it lacks, a larger one (a newer header) is refused.
template <typename T>
T read_params(const T* p, const T& defaults, const char* name) {
    if (!p) return defaults;
    if (p->struct_size == 0)
        fail(RPF_ERR_INVALID_ARGUMENT, std::string(name) +
                                           ".struct_size is 0: fill the struct with " + name +
                                           "_init() first");
    if (p->struct_size > sizeof(T))
        fail(RPF_ERR_ABI_MISMATCH,
             std::string(name) + ".struct_size " + std::to_string(p->struct_size) +
                 " is larger than this library's " + std::to_string(sizeof(T)) +
                 ": the caller was built against a newer rpf.h (library ABI " +
                 std::to_string(RPF_ABI_VERSION) + ")");
    if (p->struct_size < sizeof(uint32_t) * 2)
        fail(RPF_ERR_INVALID_ARGUMENT, std::string(name) + ".struct_size " +
                                           std::to_string(p->struct_size) + " is too small");
    T out = defaults;
    std::memcpy(static_cast<void*>(&out), p, p->struct_size);
    out.struct_size = sizeof(T);
    return out;
}

rpf_assemble_params default_assemble_params() {
    rpf_assemble_params p;
    rpf_assemble_params_init(&p);
    return p;
}

template <typename T>
void need(const T* ptr, const char* what) {
    if (!ptr) fail(RPF_ERR_INVALID_ARGUMENT, std::string(what) + " is NULL");
}

}  // namespace

struct rpf_context {
    std::shared_ptr<ContextImpl> impl;
};
struct rpf_model {
    std::shared_ptr<ContextImpl> ctx;  // models keep their context alive
    rpf::InferenceModel m;
};
struct rpf_result {
    rpf::AssemblyResult r;
    int32_t n_parts = 0;
};
struct rpf_latent {
    std::shared_ptr<ContextImpl> ctx;
    const rpf_model* model = nullptr;
    std::unique_ptr<rpf::EncodedParts> e;
};

namespace {

// Options of the pipeline from the C parameters, checked.
rpf::AssembleOptions assemble_options(const rpf_model* model, const rpf_assemble_params* params) {
    const rpf_assemble_params p =
        read_params(params, default_assemble_params(), "rpf_assemble_params");
    if (p.n_hypotheses < 1)
        fail(RPF_ERR_INVALID_ARGUMENT,
             "n_hypotheses must be >= 1, got " + std::to_string(p.n_hypotheses));
    if (p.n_steps < 1)
        fail(RPF_ERR_INVALID_ARGUMENT, "n_steps must be >= 1, got " + std::to_string(p.n_steps));
    if (p.num_points < 0)
        fail(RPF_ERR_INVALID_ARGUMENT,
             "num_points must be >= 0 (0: the model's), got " + std::to_string(p.num_points));
    rpf::AssembleOptions o;
    switch (p.integrator) {
        case RPF_INTEGRATOR_EULER: o.integrator = rpf::Integrator::kEuler; break;
        case RPF_INTEGRATOR_RK2: o.integrator = rpf::Integrator::kRk2; break;
        case RPF_INTEGRATOR_RK4: o.integrator = rpf::Integrator::kRk4; break;
        default:
            fail(RPF_ERR_INVALID_ARGUMENT, "integrator " + std::to_string(p.integrator) +
                                               " is not RPF_INTEGRATOR_EULER, _RK2 or _RK4");
    }
    o.num_points = p.num_points;
    o.steps = p.n_steps;
    o.hypotheses = p.n_hypotheses;
    o.seed = p.seed;
    o.deterministic = p.deterministic != 0;
    o.refine = p.refine != 0;
    if (p.progress) {
        rpf_progress_fn fn = p.progress;
        void* ud = p.user_data;
        o.progress = [fn, ud](int64_t done, int64_t total) {
            if (fn(done, total, ud) != 0) throw Aborted{};
        };
    }
    if (p.noise) {
        const int64_t N = p.num_points > 0 ? p.num_points : model->m.num_points;  // always N
        for (int k = 0; k < p.n_hypotheses; ++k)
            o.noise.emplace_back(p.noise + size_t(k) * N * 3, p.noise + size_t(k + 1) * N * 3);
    }
    return o;
}

void check_parts_count(const rpf_model* model, int32_t n_parts) {
    if (n_parts < 2)
        fail(RPF_ERR_BAD_INPUT, "at least 2 parts are needed, got " + std::to_string(n_parts));
    if (n_parts > rpf::data::kMaxParts)
        fail(RPF_ERR_BAD_INPUT, std::to_string(n_parts) + " parts are more than the model takes (" +
                                    std::to_string(rpf::data::kMaxParts) + ")");
    (void)model;
}

void check_finite(const float* v, int64_t n, const std::string& what) {
    for (int64_t i = 0; i < 3 * n; ++i)
        if (!std::isfinite(v[i]))
            fail(RPF_ERR_BAD_INPUT,
                 what + " has a NaN or infinite coordinate (point " + std::to_string(i / 3) + ")");
}

rpf::data::PartMesh part_from_c(const rpf_part& p, const std::string& name) {
    if (p.n_points <= 0)
        fail(RPF_ERR_BAD_INPUT, name + " is empty (n_points " + std::to_string(p.n_points) + ")");
    need(p.points, (name + ".points").c_str());
    if (p.n_faces < 0) fail(RPF_ERR_BAD_INPUT, name + " has a negative n_faces");
    if (p.n_faces > 0) need(p.faces, (name + ".faces").c_str());
    check_finite(p.points, p.n_points, name);
    if (p.normals) check_finite(p.normals, p.n_points, name + "'s normals");
    rpf::data::PartMesh m;
    m.name = name;
    m.vertices.assign(p.points, p.points + 3 * p.n_points);
    if (p.normals) m.normals.assign(p.normals, p.normals + 3 * p.n_points);
    if (p.n_faces > 0) m.faces.assign(p.faces, p.faces + 3 * p.n_faces);
    return m;
}

rpf::data::ObjectData object_from_points(const float* points, const float* normals,
                                         const int64_t* part_sizes, int32_t n_parts) {
    need(points, "points");
    need(part_sizes, "part_sizes");
    rpf::data::ObjectData obj;
    obj.dataset = obj.key = "input";
    int64_t off = 0;
    for (int32_t p = 0; p < n_parts; ++p) {
        rpf_part c{points + 3 * off, normals ? normals + 3 * off : nullptr, part_sizes[p], nullptr,
                   0};
        if (part_sizes[p] <= 0)
            fail(RPF_ERR_BAD_INPUT, "part " + std::to_string(p) + " is empty (part_sizes[" +
                                        std::to_string(p) + "] = " + std::to_string(part_sizes[p]) +
                                        ")");
        obj.parts.push_back(part_from_c(c, "part " + std::to_string(p)));
        off += part_sizes[p];
    }
    return obj;
}

// The shared start of the calls that take points: arguments checked, *out cleared.
template <typename Out>
std::pair<rpf::data::ObjectData, rpf::AssembleOptions> points_call(
    const rpf_model* model, Out** out, const float* points, const float* normals,
    const int64_t* part_sizes, int32_t n_parts, const rpf_assemble_params* params) {
    need(model, "model");
    need(out, "out");
    *out = nullptr;
    check_parts_count(model, n_parts);
    return {object_from_points(points, normals, part_sizes, n_parts),
            assemble_options(model, params)};
}

rpf_status finish_result(rpf::AssemblyResult&& r, int32_t n_parts, rpf_result** out) {
    auto res = std::make_unique<rpf_result>();
    res->r = std::move(r);
    res->n_parts = n_parts;
    *out = res.release();
    return RPF_OK;
}

void write_pose(const rpf::data::RigidPose& p, float* out) {
    auto T = rpf::pose_matrix(p);
    for (int i = 0; i < 16; ++i) out[i] = float(T[size_t(i)]);
}

}  // namespace

extern "C" {

const char* rpf_status_name(rpf_status s) {
    switch (s) {
        case RPF_OK: return "RPF_OK";
        case RPF_ERR_INVALID_ARGUMENT: return "RPF_ERR_INVALID_ARGUMENT";
        case RPF_ERR_BAD_INPUT: return "RPF_ERR_BAD_INPUT";
        case RPF_ERR_NOT_FOUND: return "RPF_ERR_NOT_FOUND";
        case RPF_ERR_BAD_MODEL: return "RPF_ERR_BAD_MODEL";
        case RPF_ERR_DEVICE: return "RPF_ERR_DEVICE";
        case RPF_ERR_OUT_OF_MEMORY: return "RPF_ERR_OUT_OF_MEMORY";
        case RPF_ERR_ABI_MISMATCH: return "RPF_ERR_ABI_MISMATCH";
        case RPF_ERR_ABORTED: return "RPF_ERR_ABORTED";
        case RPF_ERR_INTERNAL: return "RPF_ERR_INTERNAL";
        default: return "RPF_ERR_UNKNOWN";
    }
}

uint32_t rpf_abi_version(void) { return RPF_ABI_VERSION; }

const char* rpf_version_string(void) {
    static const std::string v = std::string("rpf-cl ") + RPF_PROJECT_VERSION + " (ABI " +
                                 std::to_string(RPF_ABI_VERSION) + ")";
    return v.c_str();
}

const char* rpf_last_error(void) { return t_last_error.c_str(); }

rpf_status rpf_device_count(int32_t* count) {
    return guard("rpf_device_count", RPF_ERR_DEVICE, [&] {
        need(count, "count");
        *count = int32_t(rpf::list_devices().size());
    });
}

rpf_status rpf_device_get_info(int32_t index, rpf_device_info* info) {
    return guard("rpf_device_get_info", RPF_ERR_DEVICE, [&] {
        need(info, "info");
        if (info->struct_size < offsetof(rpf_device_info, name))
            fail(RPF_ERR_INVALID_ARGUMENT, "info->struct_size " +
                                               std::to_string(info->struct_size) +
                                               " is too small: set it to sizeof(rpf_device_info)");
        if (info->struct_size > sizeof(rpf_device_info))
            fail(RPF_ERR_ABI_MISMATCH, "info->struct_size " + std::to_string(info->struct_size) +
                                           " is larger than this library's rpf_device_info");
        auto devs = rpf::list_devices();
        if (index < 0 || size_t(index) >= devs.size())
            fail(RPF_ERR_INVALID_ARGUMENT, "device " + std::to_string(index) + " does not exist (" +
                                               std::to_string(devs.size()) + " devices)");
        const auto& d = devs[size_t(index)];
        rpf_device_info o;
        std::memset(&o, 0, sizeof o);
        o.struct_size = info->struct_size;
        o.index = d.index;
        o.is_gpu = d.is_gpu;
        o.is_cpu = d.is_cpu;
        o.is_default = d.index == rpf::default_device_index();
        o.compute_units = d.compute_units;
        o.global_mem_bytes = d.global_mem_bytes;
        std::strncpy(o.name, d.name.c_str(), sizeof o.name - 1);
        std::strncpy(o.platform, d.platform.c_str(), sizeof o.platform - 1);
        std::memcpy(static_cast<void*>(info), &o, info->struct_size);
    });
}

void rpf_context_params_init_v(rpf_context_params* p, uint32_t struct_size, uint32_t abi) {
    if (!p || struct_size < sizeof(uint32_t)) return;
    rpf_context_params d;
    d.struct_size = uint32_t(std::min<size_t>(struct_size, sizeof d));
    d.abi_version = abi;
    d.device = -1;
    std::memcpy(static_cast<void*>(p), &d, d.struct_size);
}

rpf_status rpf_context_create(const rpf_context_params* params, rpf_context** out) {
    return guard("rpf_context_create", RPF_ERR_DEVICE, [&] {
        need(out, "out");
        *out = nullptr;
        rpf_context_params d;
        rpf_context_params_init(&d);
        const rpf_context_params p = read_params(params, d, "rpf_context_params");
        if (p.abi_version != RPF_ABI_VERSION)
            fail(RPF_ERR_ABI_MISMATCH,
                 "the caller was built against rpf.h ABI " + std::to_string(p.abi_version) +
                     ", this library is ABI " + std::to_string(RPF_ABI_VERSION) + " (" +
                     rpf_version_string() + ")");
        if (p.device < -1)
            fail(RPF_ERR_INVALID_ARGUMENT,
                 "device " + std::to_string(p.device) + " is not -1 or an index");
        auto impl = std::make_shared<ContextImpl>();
        impl->dev = std::make_unique<rpf::Device>(p.device);
        impl->device_name = impl->dev->description();
        *out = new rpf_context{std::move(impl)};
    });
}

void rpf_context_free(rpf_context* ctx) { delete ctx; }

const char* rpf_context_device_name(const rpf_context* ctx) {
    return ctx ? ctx->impl->device_name.c_str() : "";
}

rpf_status rpf_default_model_path(int32_t task, char* buf, size_t size) {
    return guard("rpf_default_model_path", RPF_ERR_NOT_FOUND, [&] {
        need(buf, "buf");
        std::string p = default_model(task);
        if (p.size() + 1 > size)
            fail(RPF_ERR_INVALID_ARGUMENT, "buf holds " + std::to_string(size) +
                                               " bytes, the path needs " +
                                               std::to_string(p.size() + 1));
        std::memcpy(buf, p.c_str(), p.size() + 1);
    });
}

rpf_status rpf_model_load(rpf_context* ctx, const char* path, rpf_model** out) {
    return guard("rpf_model_load", RPF_ERR_BAD_MODEL, [&] {
        need(ctx, "ctx");
        need(out, "out");
        *out = nullptr;
        std::string file = path ? std::string(path) : default_model(RPF_TASK_ASSEMBLY);
        std::FILE* h = std::fopen(file.c_str(), "rb");
        if (!h)
            fail(RPF_ERR_NOT_FOUND,
                 file + ": cannot open the model file (" + std::strerror(errno) + ")");
        std::fclose(h);
        std::lock_guard<std::mutex> lock(ctx->impl->mu);
        auto m = std::make_unique<rpf_model>();
        m->ctx = ctx->impl;
        m->m = rpf::load_inference_model(*ctx->impl->dev, file);
        *out = m.release();
    });
}

void rpf_model_free(rpf_model* model) {
    if (!model) return;
    std::shared_ptr<ContextImpl> ctx = model->ctx;
    std::lock_guard<std::mutex> lock(ctx->mu);  // device buffers go back to the pool
    delete model;
}

int32_t rpf_model_num_points(const rpf_model* m) { return m ? m->m.num_points : 0; }
int32_t rpf_model_max_parts(const rpf_model* m) { return m ? rpf::data::kMaxParts : 0; }
int32_t rpf_model_anchor_free(const rpf_model* m) {
    return m ? (m->m.bundle->objective.anchor_free ? 1 : 0) : 0;
}
const char* rpf_model_task(const rpf_model* m) { return m ? m->m.task.c_str() : ""; }

void rpf_assemble_params_init_v(rpf_assemble_params* p, uint32_t struct_size) {
    if (!p || struct_size < sizeof(uint32_t)) return;
    rpf_assemble_params d;
    std::memset(&d, 0, sizeof d);
    d.struct_size = uint32_t(std::min<size_t>(struct_size, sizeof d));
    d.n_hypotheses = 1;
    d.n_steps = 50;
    d.integrator = RPF_INTEGRATOR_EULER;
    d.num_points = 0;
    d.deterministic = 0;
    d.seed = 0;
    d.progress = nullptr;
    d.user_data = nullptr;
    d.noise = nullptr;
    d.refine = 0;
    std::memcpy(static_cast<void*>(p), &d, d.struct_size);
}

rpf_status rpf_assemble(rpf_model* model, const float* points, const float* normals,
                        const int64_t* part_sizes, int32_t n_parts,
                        const rpf_assemble_params* params, rpf_result** out) {
    return guard("rpf_assemble", RPF_ERR_BAD_INPUT, [&] {
        auto [obj, o] = points_call(model, out, points, normals, part_sizes, n_parts, params);
        std::lock_guard<std::mutex> lock(model->ctx->mu);
        finish_result(rpf::assemble_parts(model->m, obj, o), n_parts, out);
    });
}

rpf_status rpf_assemble_parts(rpf_model* model, const rpf_part* parts, int32_t n_parts,
                              const rpf_assemble_params* params, rpf_result** out) {
    return guard("rpf_assemble_parts", RPF_ERR_BAD_INPUT, [&] {
        need(model, "model");
        need(out, "out");
        *out = nullptr;
        need(parts, "parts");
        check_parts_count(model, n_parts);
        rpf::data::ObjectData obj;
        obj.dataset = obj.key = "input";
        for (int32_t p = 0; p < n_parts; ++p)
            obj.parts.push_back(part_from_c(parts[p], "part " + std::to_string(p)));
        rpf::AssembleOptions o = assemble_options(model, params);
        std::lock_guard<std::mutex> lock(model->ctx->mu);
        finish_result(rpf::assemble_parts(model->m, obj, o), n_parts, out);
    });
}

rpf_status rpf_register_parts(rpf_model* model, const rpf_part* source, const rpf_part* target,
                              const rpf_assemble_params* params, float T[16], rpf_result** all) {
    return guard("rpf_register", RPF_ERR_BAD_INPUT, [&] {
        need(model, "model");
        need(source, "source");
        need(target, "target");
        need(T, "T_target_source");
        if (all) *all = nullptr;
        rpf::data::PartMesh s = part_from_c(*source, "the source"),
                            t = part_from_c(*target, "the target");
        rpf::AssembleOptions o = assemble_options(model, params);
        std::lock_guard<std::mutex> lock(model->ctx->mu);
        rpf::AssemblyResult r = rpf::register_pair(model->m, s, t, o);
        write_pose(r.hypotheses.at(0).poses.at(0), T);
        if (all) finish_result(std::move(r), 2, all);
    });
}

rpf_status rpf_register(rpf_model* model, const float* src, int64_t n_src, const float* tgt,
                        int64_t n_tgt, const rpf_assemble_params* params, float T[16],
                        rpf_result** all) {
    const rpf_part s{src, nullptr, n_src, nullptr, 0}, t{tgt, nullptr, n_tgt, nullptr, 0};
    return rpf_register_parts(model, &s, &t, params, T, all);
}

int32_t rpf_result_count(const rpf_result* r) { return r ? int32_t(r->r.hypotheses.size()) : 0; }
int32_t rpf_result_n_parts(const rpf_result* r) { return r ? r->n_parts : 0; }
int32_t rpf_result_num_points(const rpf_result* r) { return r ? r->r.num_points : 0; }

double rpf_result_score(const rpf_result* r, int32_t k) {
    if (!r || k < 0 || size_t(k) >= r->r.hypotheses.size()) return std::nan("");
    return r->r.hypotheses[size_t(k)].score;
}

double rpf_result_overlap(const rpf_result* r, int32_t k) {
    if (!r || k < 0 || size_t(k) >= r->r.hypotheses.size()) return std::nan("");
    const double v = r->r.hypotheses[size_t(k)].overlap;
    return v < 0 ? std::nan("") : v;
}

rpf_status rpf_result_get_poses_f64(const rpf_result* r, int32_t k, double* out) {
    return guard("rpf_result_get_poses", RPF_ERR_INVALID_ARGUMENT, [&] {
        need(r, "result");
        need(out, "out");
        if (k < 0 || size_t(k) >= r->r.hypotheses.size())
            fail(RPF_ERR_INVALID_ARGUMENT, "hypothesis " + std::to_string(k) + " does not exist (" +
                                               std::to_string(r->r.hypotheses.size()) +
                                               " hypotheses)");
        const auto& poses = r->r.hypotheses[size_t(k)].poses;
        for (size_t p = 0; p < poses.size(); ++p) {
            auto T = rpf::pose_matrix(poses[p]);
            std::copy(T.begin(), T.end(), out + 16 * p);
        }
    });
}

rpf_status rpf_result_get_poses(const rpf_result* r, int32_t k, float* out) {
    if (!out) return rpf_result_get_poses_f64(r, k, nullptr);
    std::vector<double> tmp;
    try {
        tmp.resize(size_t(std::max(0, rpf_result_n_parts(r))) * 16);
    } catch (...) {
        return set_error(RPF_ERR_OUT_OF_MEMORY, "rpf_result_get_poses", "out of host memory");
    }
    rpf_status s = rpf_result_get_poses_f64(r, k, tmp.data());
    if (s == RPF_OK)
        for (size_t i = 0; i < tmp.size(); ++i) out[i] = float(tmp[i]);
    return s;
}

int32_t rpf_result_warning_count(const rpf_result* r) {
    return r ? int32_t(r->r.warnings.size()) : 0;
}
const char* rpf_result_warning(const rpf_result* r, int32_t i) {
    if (!r || i < 0 || size_t(i) >= r->r.warnings.size()) return nullptr;
    return r->r.warnings[size_t(i)].c_str();
}
void rpf_result_free(rpf_result* r) { delete r; }

rpf_status rpf_encode(rpf_model* model, const float* points, const float* normals,
                      const int64_t* part_sizes, int32_t n_parts, const rpf_assemble_params* params,
                      rpf_latent** out) {
    return guard("rpf_encode", RPF_ERR_BAD_INPUT, [&] {
        auto [obj, o] = points_call(model, out, points, normals, part_sizes, n_parts, params);
        o.noise.clear();
        std::lock_guard<std::mutex> lock(model->ctx->mu);
        auto lat = std::make_unique<rpf_latent>();
        lat->ctx = model->ctx;
        lat->model = model;
        lat->e = rpf::encode_parts(model->m, obj, o);
        *out = lat.release();
    });
}

int64_t rpf_latent_num_points(const rpf_latent* l) { return l ? l->e->sample.num_points : 0; }
int32_t rpf_latent_n_parts(const rpf_latent* l) { return l ? l->e->sample.num_parts : 0; }

rpf_status rpf_latent_get_points(const rpf_latent* l, float* cond, int32_t* part, uint8_t* anchor) {
    return guard("rpf_latent_get_points", RPF_ERR_INVALID_ARGUMENT, [&] {
        need(l, "latent");
        const auto& s = l->e->sample;
        if (cond) std::copy(s.pointclouds.begin(), s.pointclouds.end(), cond);
        if (part) {
            size_t i = 0;
            for (int p = 0; p < s.num_parts; ++p)
                for (int j = 0; j < s.points_per_part[size_t(p)]; ++j) part[i++] = p;
        }
        if (anchor) std::copy(s.anchor_indices.begin(), s.anchor_indices.end(), anchor);
    });
}

rpf_status rpf_velocity(rpf_model* model, rpf_latent* l, const float* x_t, const float* t,
                        int32_t batch, float* v) {
    return guard("rpf_velocity", RPF_ERR_INVALID_ARGUMENT, [&] {
        need(model, "model");
        need(l, "latent");
        need(x_t, "x_t");
        need(t, "t");
        need(v, "v");
        if (l->model != model)
            fail(RPF_ERR_INVALID_ARGUMENT, "the latent was encoded by another model");
        if (batch < 1)
            fail(RPF_ERR_INVALID_ARGUMENT, "batch must be >= 1, got " + std::to_string(batch));
        std::lock_guard<std::mutex> lock(model->ctx->mu);
        std::vector<float> out = rpf::encoded_velocity(model->m, *l->e, x_t, t, batch);
        std::copy(out.begin(), out.end(), v);
    });
}

rpf_status rpf_fit_poses(const rpf_latent* l, const float* x0, float* poses, double* score) {
    return guard("rpf_fit_poses", RPF_ERR_BAD_INPUT, [&] {
        need(l, "latent");
        need(x0, "x0");
        need(poses, "poses");
        const int64_t N = l->e->sample.num_points;
        check_finite(x0, N, "x0");
        std::vector<std::vector<float>> gen{std::vector<float>(x0, x0 + 3 * N)};
        auto h = rpf::rank_assembly_hypotheses(l->e->sample, l->e->batch, gen);
        for (size_t p = 0; p < h[0].poses.size(); ++p) write_pose(h[0].poses[p], poses + 16 * p);
        if (score) *score = h[0].score;
    });
}

void rpf_latent_free(rpf_latent* l) {
    if (!l) return;
    std::shared_ptr<ContextImpl> ctx = l->ctx;
    std::lock_guard<std::mutex> lock(ctx->mu);
    delete l;
}

}  // extern "C"
