// Host side of the PTv3 fused element-wise ops (see ptv3_fused.hpp): checks and launches.
#include "host/ops/ptv3_fused.hpp"

#include <climits>

namespace rpf::ops {

namespace {
cl_int checked_int(const char* op, int64_t v) {
    RPF_CHECK(v >= 0 && v <= INT_MAX, op, ": size ", v, " does not fit the kernels' 32-bit index");
    return static_cast<cl_int>(v);
}
}  // namespace

Tensor ptv3_gelu_fwd(const Tensor& x) {
    const char* op = "ptv3_gelu_fwd";
    check_dtype(op, "x", x, DType::F32);
    Device& dev = x.device();
    Tensor y = Tensor::empty(dev, x.shape());
    if (x.numel() == 0) return y;
    Tensor xc = x.contiguous();
    cl_int n = checked_int(op, x.numel());
    cl_kernel k = dev.kernel("ptv3_fused", "ptv3_gelu_fwd");
    set_kernel_args(k, xc.buffer(), checked_int(op, xc.offset()), y.buffer(),
                    checked_int(op, y.offset()), n);
    dev.launch1d(k, static_cast<size_t>((n + 7) / 8));
    return y;
}

Tensor ptv3_gelu_bwd(const Tensor& x, const Tensor& dy) {
    const char* op = "ptv3_gelu_bwd";
    check_dtype(op, "x", x, DType::F32);
    check_dtype(op, "dy", dy, DType::F32);
    check_shape(op, "dy", dy, x.shape());
    check_same_device(op, x, dy);
    Device& dev = x.device();
    Tensor dx = Tensor::empty(dev, x.shape());
    if (x.numel() == 0) return dx;
    Tensor xc = x.contiguous(), dyc = dy.contiguous();
    cl_int n = checked_int(op, x.numel());
    cl_kernel k = dev.kernel("ptv3_fused", "ptv3_gelu_bwd");
    set_kernel_args(k, xc.buffer(), checked_int(op, xc.offset()), dyc.buffer(),
                    checked_int(op, dyc.offset()), dx.buffer(), checked_int(op, dx.offset()), n);
    dev.launch1d(k, static_cast<size_t>((n + 7) / 8));
    return dx;
}

Tensor ptv3_row_scale_add(const Tensor& y, const Tensor& h, const Tensor& m) {
    const char* op = "ptv3_row_scale_add";
    check_dtype(op, "h", h, DType::F32);
    check_dtype(op, "m", m, DType::F32);
    RPF_CHECK(h.ndim() >= 1, op, ": h must have a row dimension, got ", h.describe());
    const int64_t rows = h.size(0);
    RPF_CHECK(m.numel() == rows && (m.ndim() == 1 || (m.ndim() == 2 && m.size(1) == 1)), op,
              ": m must be (N) or (N, 1) with N = ", rows, " rows of h, got ", m.describe());
    check_same_device(op, h, m);
    if (y.defined()) {
        check_dtype(op, "y", y, DType::F32);
        check_shape(op, "y", y, h.shape());
        check_same_device(op, h, y);
    }
    Device& dev = h.device();
    Tensor out = Tensor::empty(dev, h.shape());
    if (h.numel() == 0) return out;
    const int64_t cols = h.numel() / rows;
    checked_int(op, h.numel());
    Tensor hc = h.contiguous(), mc = m.contiguous();
    Tensor yc = y.defined() ? y.contiguous() : hc;
    cl_kernel k = dev.kernel("ptv3_fused", "ptv3_row_scale_add");
    set_kernel_args(k, yc.buffer(), checked_int(op, yc.offset()),
                    static_cast<cl_int>(y.defined() ? 1 : 0), hc.buffer(),
                    checked_int(op, hc.offset()), mc.buffer(), checked_int(op, mc.offset()),
                    out.buffer(), checked_int(op, out.offset()), static_cast<cl_int>(rows),
                    static_cast<cl_int>(cols));
    size_t g[2] = {static_cast<size_t>(cols), static_cast<size_t>(rows)};
    dev.launch(k, 2, g, nullptr);
    return out;
}

Tensor ptv3_gather_rows(const Tensor& src, const Tensor& idx) {
    const char* op = "ptv3_gather_rows";
    check_dtype(op, "src", src, DType::F32);
    check_dtype(op, "idx", idx, DType::I32);
    RPF_CHECK(src.ndim() >= 1 && idx.ndim() == 1, op, ": src must be (N, ...) and idx (M), got ",
              src.describe(), " and ", idx.describe());
    check_same_device(op, src, idx);
    Shape os = src.shape();
    os[0] = idx.size(0);
    Device& dev = src.device();
    Tensor out = Tensor::empty(dev, os);
    if (out.numel() == 0) return out;
    const int64_t m = idx.size(0), c = src.size(0) > 0 ? src.numel() / src.size(0) : 0;
    checked_int(op, out.numel());
    checked_int(op, src.numel());
    if (src.numel() == 0) {  // no source rows: every index is out of range
        out.zero_();
        return out;
    }
    Tensor sc = src.contiguous(), ic = idx.contiguous();
    const bool vec4 = c % 4 == 0 && sc.offset() % 4 == 0 && out.offset() % 4 == 0;
    cl_kernel k = dev.kernel("ptv3_fused", "ptv3_gather_rows");
    set_kernel_args(k, sc.buffer(), checked_int(op, sc.offset()), ic.buffer(),
                    checked_int(op, ic.offset()), out.buffer(), checked_int(op, out.offset()),
                    static_cast<cl_int>(m), static_cast<cl_int>(c),
                    static_cast<cl_int>(src.size(0)), static_cast<cl_int>(vec4 ? 1 : 0));
    size_t g[2] = {static_cast<size_t>(vec4 ? c / 4 : c), static_cast<size_t>(m)};
    dev.launch(k, 2, g, nullptr);
    return out;
}

}  // namespace rpf::ops
