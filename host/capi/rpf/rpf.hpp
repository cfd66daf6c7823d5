// rpf.hpp: a header-only C++17 wrapper over rpf.h: RAII handles, exceptions instead of
// statuses (rpf::api::Error carries the status and the library's message), std::vector in and
// out. Same thread-safety rules as rpf.h. Nothing here is compiled into librpf.
#ifndef RPF_RPF_HPP
#define RPF_RPF_HPP

#include <array>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "rpf/rpf.h"

namespace rpf::api {

class Error : public std::runtime_error {
public:
    Error(rpf_status status, const std::string& msg) : std::runtime_error(msg), status_(status) {}
    rpf_status status() const { return status_; }

private:
    rpf_status status_;
};

inline void check(rpf_status s) {
    if (s != RPF_OK) throw Error(s, rpf_last_error());
}

// Throws unless the loaded librpf has this header's ABI.
inline void check_abi() {
    if (rpf_abi_version() != RPF_ABI_VERSION)
        throw Error(RPF_ERR_ABI_MISMATCH, "rpf.hpp is ABI " + std::to_string(RPF_ABI_VERSION) +
                                              ", the loaded librpf is " + rpf_version_string());
}

inline std::vector<rpf_device_info> devices() {
    int32_t n = 0;
    check(rpf_device_count(&n));
    std::vector<rpf_device_info> out(static_cast<size_t>(n));
    for (int32_t i = 0; i < n; ++i) {
        out[size_t(i)].struct_size = sizeof(rpf_device_info);
        check(rpf_device_get_info(i, &out[size_t(i)]));
    }
    return out;
}

// The C parameter struct with its defaults filled in.
struct AssembleParams : rpf_assemble_params {
    AssembleParams() { rpf_assemble_params_init(static_cast<rpf_assemble_params*>(this)); }
};

template <typename T, void (*Free)(T*)>
class Handle {
public:
    Handle() = default;
    explicit Handle(T* p) : p_(p) {}
    Handle(Handle&& o) noexcept : p_(std::exchange(o.p_, nullptr)) {}
    Handle& operator=(Handle&& o) noexcept {
        if (this != &o) {
            Free(p_);
            p_ = std::exchange(o.p_, nullptr);
        }
        return *this;
    }
    Handle(const Handle&) = delete;
    Handle& operator=(const Handle&) = delete;
    ~Handle() { Free(p_); }
    T* get() const { return p_; }
    explicit operator bool() const { return p_ != nullptr; }

protected:
    T* p_ = nullptr;
};

class Context : public Handle<rpf_context, rpf_context_free> {
public:
    explicit Context(int32_t device = -1) {
        check_abi();
        rpf_context_params p;
        rpf_context_params_init(&p);
        p.device = device;
        check(rpf_context_create(&p, &p_));
    }
    std::string device_name() const { return rpf_context_device_name(p_); }
};

// Ranked hypotheses, best first; poses are row-major 4x4 (n_parts x 16 per hypothesis).
class Result : public Handle<rpf_result, rpf_result_free> {
public:
    using Handle::Handle;
    int32_t count() const { return rpf_result_count(p_); }
    int32_t n_parts() const { return rpf_result_n_parts(p_); }
    int32_t num_points() const { return rpf_result_num_points(p_); }
    double score(int32_t k) const { return rpf_result_score(p_, k); }
    double overlap(int32_t k) const { return rpf_result_overlap(p_, k); }
    std::vector<double> poses(int32_t k) const {
        std::vector<double> out(size_t(n_parts()) * 16);
        check(rpf_result_get_poses_f64(p_, k, out.data()));
        return out;
    }
    std::vector<std::string> warnings() const {
        std::vector<std::string> w;
        for (int32_t i = 0; i < rpf_result_warning_count(p_); ++i)
            w.emplace_back(rpf_result_warning(p_, i));
        return w;
    }
};

class Latent : public Handle<rpf_latent, rpf_latent_free> {
public:
    using Handle::Handle;
    int64_t num_points() const { return rpf_latent_num_points(p_); }
    int32_t n_parts() const { return rpf_latent_n_parts(p_); }
};

struct Registration {
    std::array<float, 16> T_target_source{};
    Result all;
};

class Model : public Handle<rpf_model, rpf_model_free> {
public:
    // path nullptr: the shipped default assembly model.
    Model(Context& ctx, const char* path = nullptr) { check(rpf_model_load(ctx.get(), path, &p_)); }
    Model(Context& ctx, const std::string& path) : Model(ctx, path.c_str()) {}
    int32_t num_points() const { return rpf_model_num_points(p_); }
    bool anchor_free() const { return rpf_model_anchor_free(p_) != 0; }
    std::string task() const { return rpf_model_task(p_); }

    Result assemble(const std::vector<float>& points, const std::vector<int64_t>& part_sizes,
                    const rpf_assemble_params& params = AssembleParams(),
                    const std::vector<float>& normals = {}) {
        rpf_result* r = nullptr;
        check(rpf_assemble(p_, points.data(), normals.empty() ? nullptr : normals.data(),
                           part_sizes.data(), int32_t(part_sizes.size()), &params, &r));
        return Result(r);
    }
    Result assemble_parts(const std::vector<rpf_part>& parts,
                          const rpf_assemble_params& params = AssembleParams()) {
        rpf_result* r = nullptr;
        check(rpf_assemble_parts(p_, parts.data(), int32_t(parts.size()), &params, &r));
        return Result(r);
    }
    Registration register_parts(const rpf_part& source, const rpf_part& target,
                                const rpf_assemble_params& params = AssembleParams()) {
        Registration out;
        rpf_result* r = nullptr;
        check(rpf_register_parts(p_, &source, &target, &params, out.T_target_source.data(), &r));
        out.all = Result(r);
        return out;
    }
    Registration register_points(const std::vector<float>& source, const std::vector<float>& target,
                                 const rpf_assemble_params& params = AssembleParams()) {
        const rpf_part s{source.data(), nullptr, int64_t(source.size() / 3), nullptr, 0};
        const rpf_part t{target.data(), nullptr, int64_t(target.size() / 3), nullptr, 0};
        return register_parts(s, t, params);
    }
    Latent encode(const std::vector<float>& points, const std::vector<int64_t>& part_sizes,
                  const rpf_assemble_params& params = AssembleParams(),
                  const std::vector<float>& normals = {}) {
        rpf_latent* l = nullptr;
        check(rpf_encode(p_, points.data(), normals.empty() ? nullptr : normals.data(),
                         part_sizes.data(), int32_t(part_sizes.size()), &params, &l));
        return Latent(l);
    }
    // x_t (batch x N x 3), t (batch) -> v (batch x N x 3)
    std::vector<float> velocity(Latent& lat, const std::vector<float>& x_t,
                                const std::vector<float>& t) {
        std::vector<float> v(x_t.size());
        check(rpf_velocity(p_, lat.get(), x_t.data(), t.data(), int32_t(t.size()), v.data()));
        return v;
    }
};

// Predicted points (N x 3, model frame) -> poses (n_parts x 16) and the score.
inline std::pair<std::vector<float>, double> fit_poses(const Latent& lat,
                                                       const std::vector<float>& x0) {
    std::vector<float> poses(size_t(lat.n_parts()) * 16);
    double score = 0;
    check(rpf_fit_poses(lat.get(), x0.data(), poses.data(), &score));
    return {poses, score};
}

}  // namespace rpf::api

#endif  // RPF_RPF_HPP
