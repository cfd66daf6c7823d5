// Host wrappers of cl_kernels/attention.cl: segment validation, shape/stride checks, variant
// choice (CPU SIMD-lane kernels vs GPU local-memory kernels) and the launches of the forward
// and of the backward passes (rowsum(dO*O), then dQ over key blocks and dK/dV over query
// blocks, or the fused dQ/dK/dV pass over key groups and the sum of its dQ partials).
#include "host/ops/attention.hpp"

#include "host/ops/kernel_params.hpp"

#include <algorithm>
#include <initializer_list>
#include <map>
#include <mutex>
#include <string>

#include "host/env.hpp"
#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {

// The fused backward splits a segment's keys into at most this many groups (each group writes
// a (T, H*D) dQ partial).
constexpr int64_t kMaxKeyGroups = 8;
// Largest head dim: the CPU kernels hold 2 x NQB x D vectors per work-item in private memory.
constexpr int64_t kMaxHeadDim = 1024;

// Kernel parameters of one head dim (all passed to attention.cl as -D options, so host and
// kernels agree by construction). CPU: vw lanes per vector, nqb query blocks per work-item
// (fwd, dq), nkb key blocks (dk/dv), nkf key blocks per fused backward pass; GPU: wg rows per
// work-group, tk rows per local-memory tile.
struct AttnParams {
    int64_t vw = 16, qv = 1, nqb = 8, nkb = 4, nkf = 2, wg = 64, tk = 32;
};

// Per head dim: the private state of a CPU work-item (nqb * D vectors of q and of the output
// accumulator) is kept near 512 vectors (32 KiB of float16), as at the tuned D = 64 / nqb = 8,
// and the GPU tiles (2 x tk rows of D floats) within 16 KiB of local memory. qv (lane blocks per
// broadcast) comes from the device's kernel-parameter row (2 where a float16 is one register
// of 32: AVX-512; with 16 registers of 8 floats its 19 float16 values would spill), nqb / nkb
// from a tuned file where it has them. RPF_ATTN_QV=1|2 forces qv.
AttnParams attn_params(const Device& dev, int64_t D) {
    const KernelParams& kp = kernel_params(dev);
    AttnParams p;
    p.qv = kp.attn_qv;
    if (env::text(env::Knob::kAttnQv)) p.qv = env::is(env::Knob::kAttnQv, "2") ? 2 : 1;
    p.nqb = std::clamp<int64_t>(512 / D, 1, 8);
    p.nkb = std::clamp<int64_t>(256 / D, 1, 4);
    if (auto it = kp.attn_nqb.find(static_cast<int>(D)); it != kp.attn_nqb.end())
        p.nqb = it->second;
    if (auto it = kp.attn_nkb.find(static_cast<int>(D)); it != kp.attn_nkb.end())
        p.nkb = it->second;
    // fused backward: every pass over the queries read-modify-writes a (D, len) dQ partial, so
    // more key blocks per pass (8 at D <= 64: 128 keys) cut that traffic; private state
    // 4 * nkf * D vectors (128 KiB of float16 at D 64, as before at D >= 512)
    p.nkf = std::clamp<int64_t>(512 / D, 1, 8);
    const int64_t row_bytes = (D + 3) / 4 * 16;
    p.tk = 32;
    while (p.tk > 4 && 2 * p.tk * row_bytes > 16384) p.tk /= 2;
    return p;
}

// A (T, H*D) operand with unit column stride: (buffer, element offset, row stride).
struct Rows {
    cl_mem buf;
    cl_int off, rs;
};

Rows rows_of(const char* op, const char* arg, const Tensor& t, int64_t T, int64_t width) {
    check_dtype(op, arg, t, DType::F32);
    check_shape(op, arg, t, {T, width});
    RPF_CHECK(t.strides()[1] == 1, op, ": ", arg, " needs unit column stride, got ", t.describe());
    const int64_t rs = T == 1 ? width : t.strides()[0];
    RPF_CHECK(rs >= width, op, ": ", arg, " rows overlap (row stride ", rs, " < ", width, ")");
    // the largest element index the kernels form
    as_int(op, (std::string(arg) + " extent").c_str(), t.offset() + (T - 1) * rs + width);
    return {t.buffer(), as_int(op, arg, t.offset()), as_int(rs)};
}

struct Geometry {
    int64_t T, H, D;
};

Geometry geometry(const char* op, const Tensor& q, const AttnSegments& seg, int heads) {
    check_dtype(op, "q", q, DType::F32);
    check_nonempty(op, "q", q);
    RPF_CHECK(q.ndim() == 2, op, ": q must be 2-D (T, H*D), got ", q.describe());
    RPF_CHECK(heads >= 1 && q.size(1) % heads == 0, op, ": q width ", q.size(1),
              " is not a multiple of heads = ", heads);
    Geometry g{q.size(0), heads, q.size(1) / heads};
    RPF_CHECK(g.D <= kMaxHeadDim, op, ": head dim ", g.D, " (q ", q.describe(), ", ", heads,
              " heads) is larger than the kernels' limit of ", kMaxHeadDim);
    RPF_CHECK(seg.cu.defined() && seg.count >= 1, op, ": segments are undefined");
    RPF_CHECK(seg.tokens == g.T, op, ": segments cover ", seg.tokens, " tokens but q has ", g.T,
              " rows");
    check_same_device(op, q, seg.cu);
    RPF_CHECK(seg.cu.offset() == 0 && seg.cu.dtype() == DType::I32, op,
              ": segments must come from attention_segments()");
    return g;
}

// -w: PoCL warns that float16 arguments change the ABI without AVX-512 (harmless, inlined).
std::string options(const Geometry& g, const AttnParams& p) {
    return detail::concat_message("-w -DHEAD_DIM=", g.D, " -DVW=", p.vw, " -DQV=", p.qv,
                                  " -DNQB=", p.nqb, " -DNKB=", p.nkb, " -DNKF=", p.nkf,
                                  " -DWG=", p.wg, " -DTK=", p.tk);
}

AttnVariant pick(const Device& dev, AttnVariant v) {
    return v == AttnVariant::kAuto ? attention_default_variant(dev) : v;
}

// Key groups per segment for the fused backward: the fewest (<= kMaxKeyGroups, <= the key
// blocks of the longest segment) that cut the largest work-item, max_len^2 / G, to at most
// 1/16 of the total work sum(len^2) * H, so that the cores stay busy to the end.
int64_t key_groups(const AttnSegments& seg, const Geometry& g, const AttnParams& p) {
    const double total = seg.sum_len2 * double(g.H), big = double(seg.max_len) * seg.max_len;
    const int64_t blocks = (seg.max_len + p.nkf * p.vw - 1) / (p.nkf * p.vw);
    int64_t G = 1;
    while (G < kMaxKeyGroups && G < blocks && big / double(G) > total / 16.0) ++G;
    return G;
}

// The GPU kernels need work-groups of p.wg work-items; a device (or kernel build) that cannot
// run that many gets the CPU kernels instead, which run anywhere with work-groups of one.
bool gpu_fits(const Device& dev, cl_kernel k, const AttnParams& p) {
    size_t wg = 0;
    RPF_CL_CHECK(clGetKernelWorkGroupInfo(k, dev.info().device_id, CL_KERNEL_WORK_GROUP_SIZE,
                                          sizeof wg, &wg, nullptr));
    return wg >= static_cast<size_t>(p.wg);
}

// Global/local sizes for `per` rows per work-item (CPU) or per work-group (GPU).
void grid(const AttnSegments& seg, const Geometry& g, AttnVariant v, int64_t per_cpu, int64_t wg,
          size_t global[3], size_t local[3]) {
    if (v == AttnVariant::kCpu) {
        global[0] = static_cast<size_t>((seg.max_len + per_cpu - 1) / per_cpu);
        local[0] = 1;
    } else {
        global[0] = static_cast<size_t>((seg.max_len + wg - 1) / wg * wg);
        local[0] = static_cast<size_t>(wg);
    }
    global[1] = static_cast<size_t>(seg.count);
    global[2] = static_cast<size_t>(g.H);
    local[1] = local[2] = 1;
}

AttnSegments validate_segments(Device& dev, const std::vector<int32_t>& cu, const char* src) {
    const char* op = "attention_segments";
    RPF_CHECK(cu.size() >= 2, op, ": cu_seqlens", src, " needs at least 2 entries (S+1), got ",
              cu.size());
    RPF_CHECK(cu[0] == 0, op, ": cu_seqlens", src, "[0] must be 0, got ", cu[0]);
    int64_t max_len = 0;
    double sum_len2 = 0;
    for (size_t i = 1; i < cu.size(); ++i) {
        RPF_CHECK(cu[i] >= cu[i - 1], op, ": cu_seqlens", src, " must be non-decreasing, but [",
                  i - 1, "] = ", cu[i - 1], " > [", i, "] = ", cu[i]);
        const int64_t len = cu[i] - cu[i - 1];
        max_len = std::max(max_len, len);
        sum_len2 += double(len) * double(len);
    }
    RPF_CHECK(cu.back() > 0, op, ": cu_seqlens", src, " covers no tokens");
    AttnSegments s;
    s.tokens = cu.back();
    s.count = static_cast<int64_t>(cu.size()) - 1;
    s.max_len = max_len;
    s.sum_len2 = sum_len2;
    s.cu = Tensor::from_host_i32(dev, {static_cast<int64_t>(cu.size())}, cu);
    return s;
}

}  // namespace

std::string attention_params_desc(const Device& dev, int64_t head_dim) {
    const AttnParams p = attn_params(dev, head_dim);
    return detail::concat_message("vw=", p.vw, " qv=", p.qv, " nqb=", p.nqb, " nkb=", p.nkb,
                                  " nkf=", p.nkf, " (", kernel_params(dev).row, ")");
}

AttnVariant attention_default_variant(const Device& dev) {
    if (env::is(env::Knob::kAttnVariant, "cpu")) return AttnVariant::kCpu;
    if (env::is(env::Knob::kAttnVariant, "cpu-fused")) return AttnVariant::kCpuFused;
    if (env::is(env::Knob::kAttnVariant, "gpu")) return AttnVariant::kGpu;
    return dev.is_cpu() ? AttnVariant::kCpuFused : AttnVariant::kGpu;
}

AttnSegments attention_segments(Device& dev, const std::vector<int32_t>& cu_seqlens) {
    return validate_segments(dev, cu_seqlens, "");
}

AttnSegments attention_segments(const Tensor& cu_seqlens) {
    check_dtype("attention_segments", "cu_seqlens", cu_seqlens, DType::I32);
    RPF_CHECK(cu_seqlens.ndim() == 1, "attention_segments: cu_seqlens must be 1-D, got ",
              cu_seqlens.describe());
    return validate_segments(cu_seqlens.device(), cu_seqlens.to_host_i32(), " (device)");
}

void attention_fwd_into(const Tensor& q, const Tensor& k, const Tensor& v, const AttnSegments& seg,
                        int heads, float scale, Tensor& o, Tensor& lse, AttnVariant variant) {
    const char* op = "attention_fwd";
    const Geometry g = geometry(op, q, seg, heads);
    const int64_t W = g.H * g.D;
    const Rows rq = rows_of(op, "q", q, g.T, W), rk = rows_of(op, "k", k, g.T, W),
               rv = rows_of(op, "v", v, g.T, W), ro = rows_of(op, "o", o, g.T, W);
    check_dtype(op, "lse", lse, DType::F32);
    check_shape(op, "lse", lse, {g.T, g.H});
    RPF_CHECK(lse.is_contiguous(), op, ": lse must be contiguous, got ", lse.describe());
    for (const Tensor* t : std::initializer_list<const Tensor*>{&k, &v, &o, &lse})
        check_same_device(op, q, *t);
    Device& dev = q.device();
    const AttnParams prm = attn_params(dev, g.D);
    const std::string opt = options(g, prm);
    AttnVariant var = pick(dev, variant);
    if (var == AttnVariant::kCpuFused) var = AttnVariant::kCpu;  // same forward
    cl_kernel kr = nullptr;
    if (var == AttnVariant::kGpu) {
        kr = dev.kernel("attention", "attention_fwd_gpu", opt);
        if (!gpu_fits(dev, kr, prm)) var = AttnVariant::kCpu;
    }
    if (var == AttnVariant::kCpu) kr = dev.kernel("attention", "attention_fwd_cpu", opt);
    set_kernel_args(kr, rq.buf, rq.off, rq.rs, rk.buf, rk.off, rk.rs, rv.buf, rv.off, rv.rs,
                    seg.cu.buffer(), ro.buf, ro.off, ro.rs, lse.buffer(),
                    as_int(op, "lse offset", lse.offset()), as_int(g.H), scale);
    size_t global[3], local[3];
    grid(seg, g, var, prm.vw * prm.nqb, prm.wg, global, local);
    dev.launch(kr, 3, global, local);
}

AttentionOut attention_fwd(const Tensor& q, const Tensor& k, const Tensor& v,
                           const AttnSegments& seg, int heads, float scale) {
    const Geometry g = geometry("attention_fwd", q, seg, heads);
    Device& dev = q.device();
    AttentionOut out{Tensor::empty(dev, {g.T, g.H * g.D}), Tensor::empty(dev, {g.T, g.H})};
    attention_fwd_into(q, k, v, seg, heads, scale, out.o, out.lse);
    return out;
}

void attention_bwd_into(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& o,
                        const Tensor& lse, const Tensor& dout, const AttnSegments& seg, int heads,
                        float scale, Tensor& dq, Tensor& dk, Tensor& dv, float beta_acc,
                        AttnVariant variant) {
    const char* op = "attention_bwd";
    const Geometry g = geometry(op, q, seg, heads);
    const int64_t W = g.H * g.D;
    const Rows rq = rows_of(op, "q", q, g.T, W), rk = rows_of(op, "k", k, g.T, W),
               rv = rows_of(op, "v", v, g.T, W), ro = rows_of(op, "o", o, g.T, W),
               rdo = rows_of(op, "dout", dout, g.T, W), rdq = rows_of(op, "dq", dq, g.T, W),
               rdk = rows_of(op, "dk", dk, g.T, W), rdv = rows_of(op, "dv", dv, g.T, W);
    check_dtype(op, "lse", lse, DType::F32);
    check_shape(op, "lse", lse, {g.T, g.H});
    RPF_CHECK(lse.is_contiguous(), op, ": lse must be contiguous, got ", lse.describe());
    for (const Tensor* t :
         std::initializer_list<const Tensor*>{&k, &v, &o, &lse, &dout, &dq, &dk, &dv})
        check_same_device(op, q, *t);
    Device& dev = q.device();
    AttnVariant var = pick(dev, variant);
    if (variant == AttnVariant::kAuto && var == AttnVariant::kCpuFused && g.D < 64)
        var = AttnVariant::kCpu;
    const AttnParams prm = attn_params(dev, g.D);
    const std::string opt = options(g, prm);
    if (var == AttnVariant::kGpu &&
        !(gpu_fits(dev, dev.kernel("attention", "attention_bwd_dq_gpu", opt), prm) &&
          gpu_fits(dev, dev.kernel("attention", "attention_bwd_dkv_gpu", opt), prm)))
        var = AttnVariant::kCpu;
    const cl_int H = as_int(g.H);
    const cl_int lse_off = as_int(op, "lse offset", lse.offset());

    // D_i = rowsum(dO * O), (T, H)
    Tensor dd = Tensor::empty(dev, {g.T, g.H});
    cl_kernel kd = dev.kernel("attention", "attention_bwd_dot", opt);
    set_kernel_args(kd, rdo.buf, rdo.off, rdo.rs, ro.buf, ro.off, ro.rs, as_int(g.T), H,
                    dd.buffer());
    const size_t gd[2] = {static_cast<size_t>(g.T), static_cast<size_t>(g.H)};
    dev.launch(kd, 2, gd, nullptr);

    if (var == AttnVariant::kCpuFused) {
        // dK, dV straight into their outputs; dQ partials (G, H*D, T), then summed into dq
        const int64_t G = key_groups(seg, g, prm);
        Tensor dqp = Tensor::empty(dev, {G * W, g.T});
        as_int(op, "dQ partial size", G * W * g.T);
        cl_kernel kf = dev.kernel("attention", "attention_bwd_fused_cpu", opt);
        set_kernel_args(kf, rq.buf, rq.off, rq.rs, rk.buf, rk.off, rk.rs, rv.buf, rv.off, rv.rs,
                        rdo.buf, rdo.off, rdo.rs, lse.buffer(), lse_off, dd.buffer(),
                        seg.cu.buffer(), rdk.buf, rdk.off, rdk.rs, rdv.buf, rdv.off, rdv.rs,
                        dqp.buffer(), as_int(g.T), H, as_int(G), scale, beta_acc);
        const size_t gf[3] = {static_cast<size_t>(G), static_cast<size_t>(seg.count),
                              static_cast<size_t>(g.H)};
        const size_t lf[3] = {1, 1, 1};
        dev.launch(kf, 3, gf, lf);
        cl_kernel ks = dev.kernel("attention", "attention_bwd_dq_sum", opt);
        set_kernel_args(ks, dqp.buffer(), as_int(g.T), as_int(W), as_int(G), rdq.buf, rdq.off,
                        rdq.rs, scale, beta_acc);
        const size_t gs[2] = {static_cast<size_t>(g.T), static_cast<size_t>(W)};
        dev.launch(ks, 2, gs, nullptr);
        return;
    }

    const bool cpu = var == AttnVariant::kCpu;
    size_t global[3], local[3];
    cl_kernel kq =
        dev.kernel("attention", cpu ? "attention_bwd_dq_cpu" : "attention_bwd_dq_gpu", opt);
    set_kernel_args(kq, rq.buf, rq.off, rq.rs, rk.buf, rk.off, rk.rs, rv.buf, rv.off, rv.rs,
                    rdo.buf, rdo.off, rdo.rs, lse.buffer(), lse_off, dd.buffer(), seg.cu.buffer(),
                    rdq.buf, rdq.off, rdq.rs, H, scale, beta_acc);
    grid(seg, g, var, prm.vw * prm.nqb, prm.wg, global, local);
    dev.launch(kq, 3, global, local);

    cl_kernel kkv =
        dev.kernel("attention", cpu ? "attention_bwd_dkv_cpu" : "attention_bwd_dkv_gpu", opt);
    set_kernel_args(kkv, rq.buf, rq.off, rq.rs, rk.buf, rk.off, rk.rs, rv.buf, rv.off, rv.rs,
                    rdo.buf, rdo.off, rdo.rs, lse.buffer(), lse_off, dd.buffer(), seg.cu.buffer(),
                    rdk.buf, rdk.off, rdk.rs, rdv.buf, rdv.off, rdv.rs, H, scale, beta_acc);
    grid(seg, g, var, prm.vw * prm.nkb, prm.wg, global, local);
    dev.launch(kkv, 3, global, local);
}

AttentionGrads attention_bwd(const Tensor& q, const Tensor& k, const Tensor& v, const Tensor& o,
                             const Tensor& lse, const Tensor& dout, const AttnSegments& seg,
                             int heads, float scale) {
    const Geometry g = geometry("attention_bwd", q, seg, heads);
    Device& dev = q.device();
    const Shape s{g.T, g.H * g.D};
    AttentionGrads r{Tensor::empty(dev, s), Tensor::empty(dev, s), Tensor::empty(dev, s)};
    attention_bwd_into(q, k, v, o, lse, dout, seg, heads, scale, r.dq, r.dk, r.dv);
    return r;
}

namespace {
int64_t packed_width(const char* op, const Tensor& qkv, int heads) {
    check_dtype(op, "qkv", qkv, DType::F32);
    check_nonempty(op, "qkv", qkv);
    RPF_CHECK(qkv.ndim() == 2 && qkv.size(1) % 3 == 0, op, ": qkv must be (T, 3*H*D), got ",
              qkv.describe());
    (void)heads;
    return qkv.size(1) / 3;
}
}  // namespace

AttentionOut attention_qkv_fwd(const Tensor& qkv, const AttnSegments& seg, int heads, float scale) {
    const int64_t W = packed_width("attention_qkv_fwd", qkv, heads);
    return attention_fwd(qkv.narrow(1, 0, W), qkv.narrow(1, W, W), qkv.narrow(1, 2 * W, W), seg,
                         heads, scale);
}

Tensor attention_qkv_bwd(const Tensor& qkv, const Tensor& o, const Tensor& lse, const Tensor& dout,
                         const AttnSegments& seg, int heads, float scale) {
    const int64_t W = packed_width("attention_qkv_bwd", qkv, heads);
    Tensor dqkv = Tensor::empty(qkv.device(), {qkv.size(0), 3 * W});
    Tensor dq = dqkv.narrow(1, 0, W), dk = dqkv.narrow(1, W, W), dv = dqkv.narrow(1, 2 * W, W);
    attention_bwd_into(qkv.narrow(1, 0, W), qkv.narrow(1, W, W), qkv.narrow(1, 2 * W, W), o, lse,
                       dout, seg, heads, scale, dq, dk, dv);
    return dqkv;
}

}  // namespace rpf::ops
