// Host wrappers of cl_kernels/embed.cl: timestep (sinusoidal) and NeRF encodings.
// Validation happens before any enqueue; outputs may be strided column blocks.
#include "host/ops/embed.hpp"

#include <cmath>

#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
// (rows, width) view with unit column stride: returns its row stride.
cl_int block_ld(const char* op, const char* arg, const Tensor& t, int64_t rows, int64_t width) {
    check_dtype(op, arg, t, DType::F32);
    check_shape(op, arg, t, {rows, width});
    RPF_CHECK(t.strides()[1] == 1 || width == 1, op, ": ", arg, " needs unit column stride, got ",
              t.describe());
    return as_int(rows == 1 ? width : t.strides()[0]);
}
void check_cfg(const char* op, const TimestepEmbedConfig& cfg) {
    RPF_CHECK(cfg.dim >= 2, op, ": dim must be at least 2, got ", cfg.dim);
    RPF_CHECK(cfg.dim / 2 - cfg.downscale_freq_shift != 0.0f, op,
              ": dim/2 - downscale_freq_shift must not be 0");
    RPF_CHECK(cfg.max_period > 0.0f, op, ": max_period must be positive");
}
}  // namespace

void timestep_embedding_fwd_into(const Tensor& t, const TimestepEmbedConfig& cfg, Tensor& out) {
    const char* op = "timestep_embedding_fwd";
    check_in(op, "t", t);
    RPF_CHECK(t.ndim() == 1, op, ": t must be (B,), got ", t.describe());
    check_cfg(op, cfg);
    int64_t b = t.size(0);
    cl_int ld = block_ld(op, "out", out, b, cfg.dim);
    Device& dev = t.device();
    Tensor tc = t.contiguous();
    cl_kernel k = dev.kernel("embed", "timestep_embed_fwd");
    set_kernel_args(k, tc.buffer(), as_int(tc.offset()), out.buffer(), as_int(out.offset()), ld,
                    as_int(b), static_cast<cl_int>(cfg.dim),
                    static_cast<cl_int>(cfg.flip_sin_to_cos), cfg.downscale_freq_shift,
                    std::log(cfg.max_period), cfg.scale);
    dev.launch1d(k, static_cast<size_t>(b * cfg.dim));
}

Tensor timestep_embedding_fwd(const Tensor& t, const TimestepEmbedConfig& cfg) {
    check_in("timestep_embedding_fwd", "t", t);
    Tensor out = Tensor::empty(t.device(), {t.size(0), cfg.dim});
    timestep_embedding_fwd_into(t, cfg, out);
    return out;
}

void timestep_embedding_bwd_into(const Tensor& t, const Tensor& dy, const TimestepEmbedConfig& cfg,
                                 Tensor& dt) {
    const char* op = "timestep_embedding_bwd";
    check_in(op, "t", t);
    RPF_CHECK(t.ndim() == 1, op, ": t must be (B,), got ", t.describe());
    check_cfg(op, cfg);
    int64_t b = t.size(0);
    cl_int ld = block_ld(op, "dy", dy, b, cfg.dim);
    check_dtype(op, "dt", dt, DType::F32);
    check_shape(op, "dt", dt, {b});
    RPF_CHECK(dt.is_contiguous(), op, ": dt must be contiguous, got ", dt.describe());
    Device& dev = t.device();
    Tensor tc = t.contiguous();
    cl_kernel k = dev.kernel("embed", "timestep_embed_bwd");
    set_kernel_args(k, tc.buffer(), as_int(tc.offset()), dy.buffer(), as_int(dy.offset()), ld,
                    dt.buffer(), as_int(dt.offset()), as_int(b), static_cast<cl_int>(cfg.dim),
                    static_cast<cl_int>(cfg.flip_sin_to_cos), cfg.downscale_freq_shift,
                    std::log(cfg.max_period), cfg.scale);
    dev.launch1d(k, static_cast<size_t>(b));
}

Tensor timestep_embedding_bwd(const Tensor& t, const Tensor& dy, const TimestepEmbedConfig& cfg) {
    check_in("timestep_embedding_bwd", "t", t);
    Tensor dt = Tensor::empty(t.device(), {t.size(0)});
    timestep_embedding_bwd_into(t, dy, cfg, dt);
    return dt;
}

int64_t nerf_width(int64_t d, int n_freq, bool include_input) {
    return d * ((include_input ? 1 : 0) + 2 * n_freq);
}

namespace {
void check_nerf(const char* op, const Tensor& x, int n_freq) {
    check_in(op, "x", x);
    RPF_CHECK(x.ndim() == 2, op, ": x must be (R, d), got ", x.describe());
    RPF_CHECK(n_freq >= 0 && n_freq <= 30, op, ": n_freq must be in [0, 30], got ", n_freq);
}
}  // namespace

void nerf_encoding_fwd_into(const Tensor& x, int n_freq, bool include_input, Tensor& out) {
    const char* op = "nerf_encoding_fwd";
    check_nerf(op, x, n_freq);
    int64_t r = x.size(0), d = x.size(1), w = nerf_width(d, n_freq, include_input);
    RPF_CHECK(w > 0, op, ": empty encoding (no input term and no frequencies)");
    cl_int ld = block_ld(op, "out", out, r, w);
    Device& dev = x.device();
    Tensor xc = x.contiguous();
    cl_kernel k = dev.kernel("embed", "nerf_embed_fwd");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), out.buffer(), as_int(out.offset()), ld,
                    as_int(r), as_int(d), static_cast<cl_int>(n_freq),
                    static_cast<cl_int>(include_input));
    dev.launch1d(k, static_cast<size_t>(r * d));
}

Tensor nerf_encoding_fwd(const Tensor& x, int n_freq, bool include_input) {
    check_nerf("nerf_encoding_fwd", x, n_freq);
    int64_t w = nerf_width(x.size(1), n_freq, include_input);
    Tensor out = Tensor::empty(x.device(), {x.size(0), w});
    nerf_encoding_fwd_into(x, n_freq, include_input, out);
    return out;
}

void nerf_encoding_bwd_into(const Tensor& x, const Tensor& dy, int n_freq, bool include_input,
                            Tensor& dx) {
    const char* op = "nerf_encoding_bwd";
    check_nerf(op, x, n_freq);
    int64_t r = x.size(0), d = x.size(1), w = nerf_width(d, n_freq, include_input);
    cl_int ld = block_ld(op, "dy", dy, r, w);
    check_dtype(op, "dx", dx, DType::F32);
    check_shape(op, "dx", dx, {r, d});
    RPF_CHECK(dx.is_contiguous(), op, ": dx must be contiguous, got ", dx.describe());
    Device& dev = x.device();
    Tensor xc = x.contiguous();
    cl_kernel k = dev.kernel("embed", "nerf_embed_bwd");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), dy.buffer(), as_int(dy.offset()), ld,
                    dx.buffer(), as_int(dx.offset()), as_int(r), as_int(d),
                    static_cast<cl_int>(n_freq), static_cast<cl_int>(include_input));
    dev.launch1d(k, static_cast<size_t>(r * d));
}

Tensor nerf_encoding_bwd(const Tensor& x, const Tensor& dy, int n_freq, bool include_input) {
    check_nerf("nerf_encoding_bwd", x, n_freq);
    Tensor dx = Tensor::empty(x.device(), x.shape());
    nerf_encoding_bwd_into(x, dy, n_freq, include_input, dx);
    return dx;
}

}  // namespace rpf::ops
