// Host wrappers of cl_kernels/matmul.cl: argument checks, the CPU/GPU variant choice, B
// packing into a pooled scratch buffer (kept per weight until it is written), K chunking for the
// CPU kernel, and the Tensor-level matmul / linear forward and backward built on gemm().
#include "host/ops/matmul.hpp"

#include "host/derived_cache.hpp"
#include "host/ops/kernel_params.hpp"

#include <algorithm>
#include <map>
#include <string>

#include "host/env.hpp"
#include "host/ops/detail.hpp"  // gemm_args and its operands

namespace rpf::ops {

namespace {

struct CpuConfig {
    int vw, mr, nv;
    int nr() const { return vw * nv; }
};

// Register block from the device's kernel-parameter row (kernel_params.hpp): native float
// width 8 (AVX2) -> 6 x 16, 16 (AVX-512) -> 12 x 32. RPF_GEMM_VW=8|16 overrides the width
// (tests use it to cover both blocks on any CPU).
CpuConfig cpu_config(const Device& dev) {
    const KernelParams& kp = kernel_params(dev);
    CpuConfig c{kp.gemm_vw, kp.gemm_mr, kp.gemm_nv};
    if (env::text(env::Knob::kGemmVw))
        c = env::is(env::Knob::kGemmVw, "16") ? CpuConfig{16, 12, 2} : CpuConfig{8, 6, 2};
    return c;
}

// K per launch of the CPU kernel: one launch up to kc_single, else near-equal chunks of <= kc
// (keeps the A (M x kc) and B (kc x N) slices in L2/L3). RPF_GEMM_KC overrides (tuning).
int64_t cpu_k_chunk(const KernelParams& kp, int64_t k) {
    if (const auto v = env::integer(env::Knob::kGemmKc)) return std::min<int64_t>(*v, k);
    if (k <= kp.gemm_kc_single) return k;
    int64_t n = (k + kp.gemm_kc - 1) / kp.gemm_kc;
    return (k + n - 1) / n;
}

// Panels (of nr columns) per launch: the B slice of a launch, kc x panels*nr floats, kept near
// slice_bytes so that it stays in the cache while every row tile sweeps it. RPF_GEMM_NC
// overrides (columns).
int64_t cpu_panel_chunk(const KernelParams& kp, int64_t kc, int nr, int64_t panels) {
    int64_t p = env::integer_or(env::Knob::kGemmNc, 0) / nr;
    if (p <= 0) p = std::max<int64_t>(16, ((kp.gemm_slice_bytes / 4) / kc / nr) / 16 * 16);
    if (p >= panels) return panels;
    int64_t n = (panels + p - 1) / p;              // launches
    return ((panels + n - 1) / n + 15) / 16 * 16;  // near-equal, multiple of the local size
}

// A size or stride of the call as the kernels' int (checked; rpf::as_int).
cl_int gemm_int(const char* what, int64_t v) { return as_int("gemm", what, v); }

std::string gemm_desc(const GemmArgs& g) {
    return detail::concat_message("batch=", g.batch, " m=", g.m, " n=", g.n, " k=", g.k);
}

void gemm_gpu(Device& dev, const GemmArgs& g) {
    cl_kernel kr = dev.kernel("matmul", "gemm_gpu");
    cl_mem bias = g.bias ? g.bias : g.c;
    set_kernel_args(kr, g.a, (cl_long)g.a_off, gemm_int("a_rs", g.a_rs), gemm_int("a_ks", g.a_ks),
                    (cl_long)g.a_bs, g.b, (cl_long)g.b_off, gemm_int("b_ks", g.b_ks),
                    gemm_int("b_ns", g.b_ns), (cl_long)g.b_bs, g.c, (cl_long)g.c_off,
                    gemm_int("c_rs", g.c_rs), (cl_long)g.c_bs, bias, (cl_long)g.bias_off,
                    (cl_int)(g.bias != nullptr), gemm_int("m", g.m), gemm_int("n", g.n),
                    gemm_int("k", g.k), g.alpha, g.beta);
    size_t global[3] = {static_cast<size_t>((g.n + 63) / 64 * 16),
                        static_cast<size_t>((g.m + 63) / 64 * 16), static_cast<size_t>(g.batch)};
    size_t local[3] = {16, 16, 1};
    dev.launch(kr, 3, global, local);
}

void gemm_cpu(Device& dev, const GemmArgs& g) {
    CpuConfig cfg = cpu_config(dev);
    const int nr = cfg.nr();
    // A is read in place when its rows are contiguous (A_MODE 0); otherwise (transposed or
    // general strides, e.g. dy^T in dW = dy^T x) it is packed into MR-row tiles first
    // (A_MODE 3): in place, every k step of a transposed A would touch a new page.
    // RPF_GEMM_A=direct reads any A in place (modes 1, 2), RPF_GEMM_A=pack packs any A.
    int a_mode = g.a_ks == 1 ? 0 : 3;
    if (env::is(env::Knob::kGemmA, "direct")) a_mode = g.a_ks == 1 ? 0 : g.a_rs == 1 ? 1 : 2;
    else if (env::is(env::Knob::kGemmA, "pack")) a_mode = 3;
    std::string opts = detail::concat_message("-DVW=", cfg.vw, " -DMR=", cfg.mr, " -DNV=", cfg.nv,
                                              " -DA_MODE=", a_mode);
    cl_mem a_mem = g.a;
    int64_t a_off = g.a_off, a_rs = g.a_rs, a_ks = g.a_ks, a_bs = g.a_bs;
    std::shared_ptr<Buffer> packed_a;
    if (a_mode == 3) {
        int64_t tiles = (g.m + cfg.mr - 1) / cfg.mr;
        int64_t ts = g.k * cfg.mr;
        int64_t na = g.a_bs == 0 ? 1 : g.batch;
        packed_a = dev.pool().alloc(static_cast<size_t>(na * tiles * ts) * sizeof(float));
        cl_kernel kpa = dev.kernel("matmul", "gemm_pack_a", opts);
        int64_t ap_bs = g.a_bs == 0 ? 0 : tiles * ts;
        set_kernel_args(kpa, g.a, (cl_long)g.a_off, gemm_int("a_rs", g.a_rs),
                        gemm_int("a_ks", g.a_ks), (cl_long)g.a_bs, gemm_int("m", g.m),
                        gemm_int("k", g.k), packed_a->mem(), gemm_int("tile size", ts),
                        (cl_long)ap_bs);
        size_t pg[3] = {static_cast<size_t>(tiles), static_cast<size_t>((g.k + 15) / 16),
                        static_cast<size_t>(na)};
        size_t pl[3] = {16, 1, 1};
        dev.launch(kpa, 3, pg, pl);
        a_mem = packed_a->mem();
        a_off = 0;
        a_rs = ts;
        a_ks = 1;
        a_bs = ap_bs;
    }
    // Pack B (shared across the batch when b_bs == 0). A weight's packed panels (B marked in
    // host/derived_cache.hpp, as every ParamStore parameter is) are kept until the weight is
    // written: packed once per optimizer step, not on every call.
    int64_t panels = (g.n + nr - 1) / nr;
    int64_t ps = g.k * nr;
    int64_t nb = g.b_bs == 0 ? 1 : g.batch;
    int64_t bp_bs = g.b_bs == 0 ? 0 : panels * ps;
    std::string pack_key;
    std::shared_ptr<Buffer> packed;
    const bool cacheable = g.b_bs == 0 && derived_cache::marked(g.b);
    if (cacheable) {
        pack_key = detail::concat_message("gemm_pack_b ", opts, " off=", g.b_off, " ks=", g.b_ks,
                                          " ns=", g.b_ns, " k=", g.k, " n=", g.n);
        packed = derived_cache::find(g.b, pack_key);
    }
    if (!packed) {
        packed = dev.pool().alloc(static_cast<size_t>(nb * panels * ps) * sizeof(float));
        cl_kernel kp = dev.kernel("matmul", "gemm_pack_b", opts);
        set_kernel_args(kp, g.b, (cl_long)g.b_off, gemm_int("b_ks", g.b_ks),
                        gemm_int("b_ns", g.b_ns), (cl_long)g.b_bs, gemm_int("k", g.k),
                        gemm_int("n", g.n), packed->mem(), gemm_int("panel size", ps),
                        (cl_long)bp_bs);
        size_t pg[3] = {static_cast<size_t>(g.k), static_cast<size_t>(panels),
                        static_cast<size_t>(nb)};
        size_t pl[3] = {64, 1, 1};
        dev.launch(kp, 3, pg, pl);
        if (cacheable) derived_cache::store(g.b, pack_key, packed);
    }

    cl_kernel kr = dev.kernel("matmul", "gemm_cpu", opts);
    cl_mem bias = g.bias ? g.bias : g.c;
    const KernelParams& prm = kernel_params(dev);
    int64_t kc = cpu_k_chunk(prm, g.k);
    int64_t pc = cpu_panel_chunk(prm, kc, nr, panels);
    size_t local[3] = {16, 1, 1};
    for (int64_t p0 = 0; p0 < panels; p0 += pc) {
        size_t global[3] = {static_cast<size_t>(std::min(pc, panels - p0)),
                            static_cast<size_t>((g.m + cfg.mr - 1) / cfg.mr),
                            static_cast<size_t>(g.batch)};
        for (int64_t k0 = 0; k0 < g.k; k0 += kc) {
            int64_t k1 = std::min(g.k, k0 + kc);
            set_kernel_args(kr, a_mem, (cl_long)a_off, gemm_int("a_rs", a_rs),
                            gemm_int("a_ks", a_ks), (cl_long)a_bs, packed->mem(),
                            gemm_int("panel size", ps), (cl_long)bp_bs, g.c, (cl_long)g.c_off,
                            gemm_int("c_rs", g.c_rs), (cl_long)g.c_bs, bias, (cl_long)g.bias_off,
                            (cl_int)(g.bias != nullptr), gemm_int("m", g.m), gemm_int("n", g.n),
                            gemm_int("p0", p0), gemm_int("k0", k0), gemm_int("k1", k1), g.alpha,
                            g.beta, (cl_int)(k0 == 0), (cl_int)(k1 == g.k));
            dev.launch(kr, 3, global, local);
        }
    }
}

}  // namespace

GemmVariant gemm_default_variant(const Device& dev) {
    if (env::is(env::Knob::kGemmVariant, "cpu")) return GemmVariant::kCpu;
    if (env::is(env::Knob::kGemmVariant, "gpu")) return GemmVariant::kGpu;
    return dev.is_cpu() ? GemmVariant::kCpu : GemmVariant::kGpu;
}

void gemm(Device& dev, const GemmArgs& g) {
    RPF_CHECK(g.batch >= 1 && g.m >= 1 && g.n >= 1 && g.k >= 1,
              "gemm: every size must be >= 1, got ", gemm_desc(g));
    RPF_CHECK(g.a && g.b && g.c, "gemm: missing buffer (a, b or c) for ", gemm_desc(g));
    RPF_CHECK(g.c_rs >= g.n, "gemm: C row stride ", g.c_rs, " < n for ", gemm_desc(g));
    RPF_CHECK(g.batch == 1 || g.c_bs >= g.m * g.c_rs, "gemm: C batch stride ", g.c_bs,
              " makes the batch outputs overlap for ", gemm_desc(g));
    RPF_CHECK(g.a_off >= 0 && g.b_off >= 0 && g.c_off >= 0 && g.bias_off >= 0,
              "gemm: negative offset for ", gemm_desc(g));
    for (int64_t v : {g.m, g.n, g.k, g.a_rs, g.a_ks, g.b_ks, g.b_ns, g.c_rs}) gemm_int("size", v);
    GemmVariant v = g.variant == GemmVariant::kAuto ? gemm_default_variant(dev) : g.variant;
    if (v == GemmVariant::kGpu) gemm_gpu(dev, g);
    else gemm_cpu(dev, g);
}

namespace {
// Strides of the last two dims of t after an optional transpose, and its batch stride.
struct MatView {
    int64_t batch, rows, cols, rs, cs, bs;
};
MatView mat_view(const char* op, const char* arg, const Tensor& t, bool trans) {
    check_dtype(op, arg, t, DType::F32);
    check_nonempty(op, arg, t);
    RPF_CHECK(t.ndim() == 2 || t.ndim() == 3, op, ": ", arg, " must be 2-D or 3-D, got ",
              t.describe());
    int d = t.ndim();
    MatView v;
    v.batch = d == 3 ? t.size(0) : 1;
    v.bs = d == 3 ? t.strides()[0] : 0;
    v.rows = t.size(d - 2);
    v.cols = t.size(d - 1);
    v.rs = t.strides()[d - 2];
    v.cs = t.strides()[d - 1];
    if (trans) {
        std::swap(v.rows, v.cols);
        std::swap(v.rs, v.cs);
    }
    return v;
}
}  // namespace

Tensor matmul(const Tensor& a, const Tensor& b, bool trans_a, bool trans_b) {
    MatView va = mat_view("matmul", "a", a, trans_a), vb = mat_view("matmul", "b", b, trans_b);
    check_same_device("matmul", a, b);
    RPF_CHECK(va.cols == vb.rows, "matmul: inner sizes differ: a ", a.describe(),
              trans_a ? " (transposed)" : "", ", b ", b.describe(), trans_b ? " (transposed)" : "");
    RPF_CHECK(b.ndim() == 2 || va.batch == vb.batch, "matmul: batch sizes differ: a ", a.describe(),
              ", b ", b.describe());
    RPF_CHECK(a.ndim() == 3 || b.ndim() == 2, "matmul: 2-D a with 3-D b is not supported: a ",
              a.describe(), ", b ", b.describe());
    Device& dev = a.device();
    Shape os = a.ndim() == 3 ? Shape{va.batch, va.rows, vb.cols} : Shape{va.rows, vb.cols};
    Tensor out = Tensor::empty(dev, os);
    GemmArgs g = gemm_args(va.rows, vb.cols, va.cols, {a.buffer(), a.offset(), va.rs, va.cs, va.bs},
                           {b.buffer(), b.offset(), vb.rs, vb.cs, vb.bs},
                           {out.buffer(), out.offset(), vb.cols, 1, va.rows * vb.cols});
    g.batch = va.batch;
    gemm(dev, g);
    return out;
}

namespace {
// x (..., K) as a contiguous (M, K) tensor.
Tensor rows_of(const char* op, const char* arg, const Tensor& x, int64_t k) {
    check_dtype(op, arg, x, DType::F32);
    check_nonempty(op, arg, x);
    RPF_CHECK(x.ndim() >= 1 && x.size(-1) == k, op, ": ", arg, " must end in ", k, ", got ",
              x.describe());
    Tensor c = x.contiguous();
    return c.view({c.numel() / k, k});
}
Shape with_last(const Shape& s, int64_t last) {
    Shape o = s;
    o.back() = last;
    return o;
}
}  // namespace

Tensor linear_fwd(const Tensor& x, const Tensor& w, const Tensor& bias) {
    check_dtype("linear_fwd", "w", w, DType::F32);
    check_nonempty("linear_fwd", "w", w);
    RPF_CHECK(w.ndim() == 2, "linear_fwd: w must be (N, K), got ", w.describe());
    int64_t n = w.size(0), k = w.size(1);
    Tensor x2 = rows_of("linear_fwd", "x", x, k);
    check_same_device("linear_fwd", x, w);
    Tensor bc;
    if (bias.defined()) {
        check_dtype("linear_fwd", "bias", bias, DType::F32);
        RPF_CHECK(bias.ndim() == 1 && bias.size(0) == n, "linear_fwd: bias must be (", n, "), got ",
                  bias.describe());
        check_same_device("linear_fwd", x, bias);
        bc = bias.contiguous();
    }
    Device& dev = x.device();
    Tensor out = Tensor::empty(dev, {x2.size(0), n});
    // out (M, N) = x (M, K) @ w^T (K, N) + bias
    GemmArgs g = gemm_args(x2.size(0), n, k, gemm_rows(x2.buffer(), x2.offset(), k),
                           transposed(gemm_operand(w)), gemm_rows(out.buffer(), out.offset(), n));
    set_bias(g, bc);
    gemm(dev, g);
    return out.view(with_last(x.shape(), n));
}

void sum_rows_into(const Tensor& x, Tensor& out, float beta) {
    check_dtype("sum_rows", "x", x, DType::F32);
    check_nonempty("sum_rows", "x", x);
    RPF_CHECK(x.ndim() == 2 && x.strides()[1] == 1,
              "sum_rows: x must be 2-D with unit column "
              "stride, got ",
              x.describe());
    RPF_CHECK(out.ndim() == 1 && out.size(0) == x.size(1) && out.is_contiguous(),
              "sum_rows: out must be contiguous (", x.size(1), "), got ", out.describe());
    check_same_device("sum_rows", x, out);
    Device& dev = x.device();
    cl_kernel k = dev.kernel("matmul", "gemm_colsum");
    set_kernel_args(k, x.buffer(), (cl_long)x.offset(), gemm_int("ldx", x.strides()[0]),
                    gemm_int("m", x.size(0)), gemm_int("n", x.size(1)), out.buffer(),
                    (cl_long)out.offset(), beta);
    dev.launch1d(k, vec8_items(x.size(1)));
}

Tensor linear_bwd(const Tensor& x, const Tensor& w, const Tensor& dy, Tensor* dw, Tensor* db,
                  bool want_dx, float grad_beta) {
    check_dtype("linear_bwd", "w", w, DType::F32);
    RPF_CHECK(w.ndim() == 2, "linear_bwd: w must be (N, K), got ", w.describe());
    int64_t n = w.size(0), k = w.size(1);
    Tensor x2 = rows_of("linear_bwd", "x", x, k);
    Tensor dy2 = rows_of("linear_bwd", "dy", dy, n);
    RPF_CHECK(x2.size(0) == dy2.size(0), "linear_bwd: x ", x.describe(), " and dy ", dy.describe(),
              " have different row counts");
    check_same_device("linear_bwd", x, w);
    check_same_device("linear_bwd", x, dy);
    Device& dev = x.device();
    int64_t m = x2.size(0);
    Tensor dx;
    if (want_dx) {
        dx = Tensor::empty(dev, {m, k});
        // dx (M, K) = dy (M, N) @ w (N, K)
        gemm(dev, gemm_args(m, k, n, gemm_rows(dy2.buffer(), dy2.offset(), n), gemm_operand(w),
                            gemm_rows(dx.buffer(), dx.offset(), k)));
        dx = dx.view(with_last(x.shape(), k));
    }
    if (dw) {
        check_dtype("linear_bwd", "dw", *dw, DType::F32);
        RPF_CHECK(dw->ndim() == 2 && dw->size(0) == n && dw->size(1) == k && dw->strides()[1] == 1,
                  "linear_bwd: dw must be (", n, ", ", k, ") with unit column stride, got ",
                  dw->describe());
        // dw (N, K) = grad_beta * dw + dy^T (N, M) @ x (M, K)
        gemm(dev, gemm_args(n, k, m, transposed(gemm_rows(dy2.buffer(), dy2.offset(), n)),
                            gemm_rows(x2.buffer(), x2.offset(), k),
                            gemm_rows(dw->buffer(), dw->offset(), dw->strides()[0]), grad_beta));
    }
    if (db) sum_rows_into(dy2, *db, grad_beta);
    return dx;
}

}  // namespace rpf::ops
