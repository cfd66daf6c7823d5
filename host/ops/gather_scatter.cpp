// Host wrappers of cl_kernels/gather_scatter.cl, and the host-side CSR build for scatter-add.
// Validation happens before any enqueue; errors name the op and the shapes.
#include "host/ops/gather_scatter.hpp"

#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
void check_rows(const char* op, const char* arg, const Tensor& t) {
    check_dtype(op, arg, t, DType::F32);
    check_nonempty(op, arg, t);
    RPF_CHECK(t.ndim() >= 1, op, ": ", arg, " must have a row dimension, got ", t.describe());
}
int64_t row_width(const Tensor& t) { return t.size(0) == 0 ? 0 : t.numel() / t.size(0); }
Shape with_rows(const Tensor& t, int64_t rows) {
    Shape s = t.shape();
    s[0] = rows;
    return s;
}
void check_index(const char* op, const char* arg, const Tensor& t) {
    check_dtype(op, arg, t, DType::I32);
    RPF_CHECK(t.ndim() == 1, op, ": ", arg, " must be 1-D, got ", t.describe());
}
}  // namespace

// ---------------------------------------------------------------- gather

namespace {
// src may have no rows (every index is then out of range: zero rows).
void check_gather_src(const char* op, const Tensor& src) {
    check_dtype(op, "src", src, DType::F32);
    RPF_CHECK(src.ndim() >= 1, op, ": src must have a row dimension, got ", src.describe());
}
}  // namespace

void gather_rows_into(const Tensor& src, const Tensor& idx, Tensor& out) {
    const char* op = "gather_rows";
    check_gather_src(op, src);
    check_index(op, "idx", idx);
    check_same_device(op, src, idx);
    check_out(op, "out", out, with_rows(src, idx.size(0)), DType::F32);
    if (out.numel() == 0) return;
    as_int(op, "src size", src.numel());
    as_int(op, "out size", out.numel());
    if (src.numel() == 0) {  // no source rows: every index is out of range
        out.zero_();
        return;
    }
    Device& dev = src.device();
    Tensor sc = src.contiguous(), ic = idx.contiguous();
    const int64_t c = row_width(src), m = idx.size(0);
    const bool vec4 = c % 4 == 0 && sc.offset() % 4 == 0 && out.offset() % 4 == 0;
    cl_kernel k = dev.kernel("gather_scatter", "gather_rows");
    set_kernel_args(k, sc.buffer(), as_int(sc.offset()), ic.buffer(), as_int(ic.offset()),
                    out.buffer(), as_int(out.offset()), as_int(m), as_int(c), as_int(src.size(0)),
                    cl_int{vec4 ? 1 : 0});
    size_t g[2] = {static_cast<size_t>(vec4 ? c / 4 : c), static_cast<size_t>(m)};
    dev.launch(k, 2, g, nullptr);
}

Tensor gather_rows(const Tensor& src, const Tensor& idx) {
    check_gather_src("gather_rows", src);
    check_index("gather_rows", "idx", idx);
    Tensor out = Tensor::empty(src.device(), with_rows(src, idx.size(0)));
    gather_rows_into(src, idx, out);
    return out;
}

// ---------------------------------------------------------------- CSR and scatter-add

IndexCsr index_csr(const Tensor& idx, int64_t n_out) {
    const char* op = "index_csr";
    check_index(op, "idx", idx);
    RPF_CHECK(n_out >= 0 && n_out < (int64_t(1) << 31), op, ": bad destination count ", n_out);
    std::vector<int32_t> h = idx.to_host_i32();
    std::vector<int32_t> off(static_cast<size_t>(n_out) + 1, 0), perm(h.size());
    for (size_t m = 0; m < h.size(); ++m) {
        RPF_CHECK(h[m] >= 0 && h[m] < n_out, op, ": index ", h[m], " at position ", m,
                  " is outside [0, ", n_out, ") for idx ", idx.describe());
        off[h[m] + 1]++;
    }
    for (int64_t d = 0; d < n_out; ++d) off[d + 1] += off[d];
    std::vector<int32_t> fill(off.begin(), off.end() - 1);
    for (size_t m = 0; m < h.size(); ++m) perm[fill[h[m]]++] = static_cast<int32_t>(m);
    Device& dev = idx.device();
    IndexCsr csr;
    csr.perm = Tensor::from_host_i32(dev, {static_cast<int64_t>(perm.size())}, perm);
    csr.offsets = Tensor::from_host_i32(dev, {n_out + 1}, off);
    csr.n_out = n_out;
    return csr;
}

void scatter_add_rows_into(const Tensor& src, const IndexCsr& csr, Tensor& out, float beta) {
    const char* op = "scatter_add_rows";
    check_rows(op, "src", src);
    check_index(op, "csr.perm", csr.perm);
    check_index(op, "csr.offsets", csr.offsets);
    RPF_CHECK(csr.perm.size(0) == src.size(0) && csr.offsets.size(0) == csr.n_out + 1, op,
              ": CSR (perm ", csr.perm.describe(), ", offsets ", csr.offsets.describe(),
              ") does not fit src ", src.describe(), " and ", csr.n_out, " destinations");
    segment_reduce_into(src, csr.offsets, SegReduce::kSum, csr.perm, out, nullptr, beta);
}

Tensor scatter_add_rows(const Tensor& src, const IndexCsr& csr) {
    check_rows("scatter_add_rows", "src", src);
    Tensor out = Tensor::empty(src.device(), with_rows(src, csr.n_out));
    scatter_add_rows_into(src, csr, out, 0.0f);
    return out;
}

Tensor scatter_add_rows(const Tensor& src, const Tensor& idx, int64_t n_out) {
    check_rows("scatter_add_rows", "src", src);
    RPF_CHECK(idx.defined() && idx.numel() == src.size(0), "scatter_add_rows: idx ", idx.describe(),
              " must have one entry per row of src ", src.describe());
    return scatter_add_rows(src, index_csr(idx, n_out));
}

// ---------------------------------------------------------------- segment reductions

namespace {
void check_segments(const char* op, const Tensor& offsets, const Tensor& perm) {
    check_index(op, "offsets", offsets);
    RPF_CHECK(offsets.size(0) >= 1, op, ": offsets must hold at least one entry");
    if (perm.defined()) check_index(op, "perm", perm);
}
}  // namespace

void segment_reduce_into(const Tensor& x, const Tensor& offsets, SegReduce red, const Tensor& perm,
                         Tensor& y, Tensor* argmax, float beta) {
    const char* op = "segment_reduce";
    check_rows(op, "x", x);
    check_segments(op, offsets, perm);
    int64_t nseg = offsets.size(0) - 1, c = row_width(x);
    Shape ys = with_rows(x, nseg);
    check_out(op, "y", y, ys, DType::F32);
    bool is_max = red == SegReduce::kMax;
    RPF_CHECK(!is_max || argmax, op, ": max needs an argmax output");
    RPF_CHECK(!is_max || beta == 0.0f, op, ": max does not accumulate (beta must be 0)");
    if (is_max) check_out(op, "argmax", *argmax, ys, DType::I32);
    if (nseg == 0) return;
    Device& dev = x.device();
    Tensor xc = x.contiguous(), oc = offsets.contiguous();
    bool has_perm = perm.defined() && perm.numel() > 0;
    Tensor pc = has_perm ? perm.contiguous() : oc;
    int64_t n_pos = perm.defined() ? perm.numel() : x.size(0);
    cl_mem am = is_max ? argmax->buffer() : oc.buffer();
    int64_t am_off = is_max ? argmax->offset() : 0;
    cl_kernel k = dev.kernel("gather_scatter", "segment_reduce");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), as_int(x.size(0)), pc.buffer(),
                    as_int(pc.offset()), static_cast<cl_int>(has_perm), as_int(n_pos), oc.buffer(),
                    as_int(oc.offset()), as_int(nseg), as_int(c), static_cast<cl_int>(red),
                    y.buffer(), as_int(y.offset()), am, as_int(am_off), beta);
    dev.launch1d(k, static_cast<size_t>(nseg * c));
}

SegmentOut segment_reduce(const Tensor& x, const Tensor& offsets, SegReduce red,
                          const Tensor& perm) {
    check_rows("segment_reduce", "x", x);
    check_segments("segment_reduce", offsets, perm);
    Device& dev = x.device();
    Shape ys = with_rows(x, offsets.size(0) - 1);
    SegmentOut out;
    out.y = Tensor::empty(dev, ys);
    if (red == SegReduce::kMax) out.argmax = Tensor::empty(dev, ys, DType::I32);
    Tensor* am = red == SegReduce::kMax ? &out.argmax : nullptr;
    segment_reduce_into(x, offsets, red, perm, out.y, am);
    return out;
}

void segment_reduce_bwd_into(const Tensor& dy, const Tensor& offsets, SegReduce red,
                             const Tensor& argmax, const Tensor& perm, Tensor& dx) {
    const char* op = "segment_reduce_bwd";
    check_dtype(op, "dy", dy, DType::F32);
    check_segments(op, offsets, perm);
    int64_t nseg = offsets.size(0) - 1;
    RPF_CHECK(dy.ndim() >= 1 && dy.size(0) == nseg, op, ": dy ", dy.describe(), " must have ", nseg,
              " rows (one per segment)");
    check_dtype(op, "dx", dx, DType::F32);
    RPF_CHECK(dx.is_contiguous() && dx.ndim() == dy.ndim(), op, ": dx ", dx.describe(),
              " must be contiguous with the rank of dy ", dy.describe());
    for (int d = 1; d < dy.ndim(); ++d)
        RPF_CHECK(dx.size(d) == dy.size(d), op, ": dx ", dx.describe(), " and dy ", dy.describe(),
                  " differ in row shape");
    bool is_max = red == SegReduce::kMax;
    if (is_max) {
        check_dtype(op, "argmax", argmax, DType::I32);
        check_shape(op, "argmax", argmax, dy.shape());
    }
    dx.zero_();
    int64_t c = dx.size(0) == 0 ? 0 : dx.numel() / dx.size(0);
    int64_t n_pos = perm.defined() ? perm.numel() : dx.size(0);
    if (nseg == 0 || n_pos == 0 || c == 0) return;
    Device& dev = dy.device();
    Tensor dyc = dy.contiguous(), oc = offsets.contiguous();
    bool has_perm = perm.defined();
    Tensor pc = has_perm ? perm.contiguous() : oc;
    Tensor ac = is_max ? argmax.contiguous() : oc;
    cl_kernel k = dev.kernel("gather_scatter", "segment_reduce_bwd");
    set_kernel_args(k, dyc.buffer(), as_int(dyc.offset()), oc.buffer(), as_int(oc.offset()),
                    as_int(nseg), pc.buffer(), as_int(pc.offset()), static_cast<cl_int>(has_perm),
                    as_int(n_pos), ac.buffer(), as_int(ac.offset()), static_cast<cl_int>(red),
                    dx.buffer(), as_int(dx.offset()), as_int(dx.size(0)), as_int(c));
    dev.launch1d(k, static_cast<size_t>(n_pos * c));
}

Tensor segment_reduce_bwd(const Tensor& dy, const Tensor& offsets, SegReduce red, int64_t n_rows,
                          const Tensor& argmax, const Tensor& perm) {
    check_dtype("segment_reduce_bwd", "dy", dy, DType::F32);
    RPF_CHECK(dy.ndim() >= 1, "segment_reduce_bwd: dy must have a row dimension");
    Tensor dx = Tensor::empty(dy.device(), with_rows(dy, n_rows));
    segment_reduce_bwd_into(dy, offsets, red, argmax, perm, dx);
    return dx;
}

}  // namespace rpf::ops
