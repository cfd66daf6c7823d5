// Host wrappers of cl_kernels/elementwise.cl.
#include "host/ops/elementwise.hpp"

#include "host/derived_cache.hpp"
#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
cl_int8 pack8(const Shape& s, int64_t fill) {
    cl_int8 v{};
    int nd = static_cast<int>(s.size());
    for (int i = 0; i < 8; ++i) {
        int j = i - (8 - nd);
        v.s[i] = static_cast<cl_int>(j >= 0 ? s[j] : fill);
    }
    return v;
}
// Strides of `t` broadcast to `out` (right-aligned; 0 on broadcast dims).
Shape bcast_strides(const Tensor& t, const Shape& out) {
    Shape st(out.size(), 0);
    int off = static_cast<int>(out.size()) - t.ndim();
    for (int i = 0; i < t.ndim(); ++i)
        st[off + i] = t.shape()[i] == 1 && out[off + i] != 1 ? 0 : t.strides()[i];
    return st;
}
// Build option of the activation kernels: one program per activation (see elementwise.cl).
std::string act_option(Act act) { return "-DACT=" + std::to_string(static_cast<int>(act)); }
}  // namespace

Shape broadcast_shape(const char* op, const Shape& a, const Shape& b) {
    size_t n = std::max(a.size(), b.size());
    Shape out(n);
    for (size_t i = 0; i < n; ++i) {
        int64_t da = i < n - a.size() ? 1 : a[i - (n - a.size())];
        int64_t db = i < n - b.size() ? 1 : b[i - (n - b.size())];
        RPF_CHECK(da == db || da == 1 || db == 1, op, ": shapes ", shape_str(a), " and ",
                  shape_str(b), " do not broadcast");
        out[i] = da == 1 ? db : da;
    }
    RPF_CHECK(n <= 8, op, ": more than 8 dimensions");
    return out;
}

Tensor binary(Binary op, const Tensor& a, const Tensor& b) {
    static const char* names[] = {"add", "sub", "mul"};
    const char* name = names[static_cast<int>(op)];
    check_in(name, "a", a);
    check_in(name, "b", b);
    check_same_device(name, a, b);
    Shape out_shape = broadcast_shape(name, a.shape(), b.shape());
    Device& dev = a.device();
    Tensor out = Tensor::empty(dev, out_shape);
    if (a.is_contiguous() && a.shape() == out_shape) {
        if (b.is_contiguous() && b.numel() == a.numel()) {
            cl_kernel k = dev.kernel("elementwise", "binary_same_fwd");
            cl_int n = as_int(out.numel());
            set_kernel_args(k, a.buffer(), as_int(a.offset()), b.buffer(), as_int(b.offset()),
                            out.buffer(), as_int(out.offset()), n, static_cast<cl_int>(op));
            dev.launch1d(k, vec8_items(n));
            return out;
        }
        int64_t cols = out_shape.empty() ? 1 : out_shape.back();
        if (b.is_contiguous() && b.numel() == cols && b.shape().back() == cols) {
            cl_kernel k = dev.kernel("elementwise", "binary_rowvec_fwd");
            cl_int rows = as_int(out.numel() / cols), c = as_int(cols);
            set_kernel_args(k, a.buffer(), as_int(a.offset()), b.buffer(), as_int(b.offset()),
                            out.buffer(), as_int(out.offset()), rows, c, static_cast<cl_int>(op));
            size_t g[2] = {vec8_items(c), static_cast<size_t>(rows)};
            dev.launch(k, 2, g);
            return out;
        }
    }
    cl_kernel k = dev.kernel("elementwise", "binary_bcast_fwd");
    cl_int n = as_int(out.numel());
    set_kernel_args(k, a.buffer(), as_int(a.offset()), pack8(bcast_strides(a, out_shape), 0),
                    b.buffer(), as_int(b.offset()), pack8(bcast_strides(b, out_shape), 0),
                    out.buffer(), as_int(out.offset()), n, pack8(out_shape, 1),
                    static_cast<cl_int>(op));
    dev.launch1d(k, n);
    return out;
}

void sum_to_shape_into(const Tensor& grad, Tensor& out, float beta) {
    check_in("sum_to_shape", "grad", grad);
    check_dtype("sum_to_shape", "out", out, DType::F32);
    RPF_CHECK(out.is_contiguous(), "sum_to_shape: out must be contiguous, got ", out.describe());
    const Shape& gs = grad.shape();
    Shape target = out.shape();
    RPF_CHECK(target.size() <= gs.size(), "sum_to_shape: cannot reduce ", grad.describe(), " to ",
              shape_str(target));
    Shape aligned(gs.size(), 1);
    for (size_t i = 0; i < target.size(); ++i) aligned[gs.size() - target.size() + i] = target[i];
    Shape ostride(gs.size(), 0), rsize, rstride;
    for (size_t i = 0; i < gs.size(); ++i) {
        if (aligned[i] == gs[i]) {
            ostride[i] = grad.strides()[i];
        } else {
            RPF_CHECK(aligned[i] == 1, "sum_to_shape: cannot reduce ", grad.describe(), " to ",
                      shape_str(target));
            rsize.push_back(gs[i]);
            rstride.push_back(grad.strides()[i]);
        }
    }
    if (rsize.empty()) rsize.push_back(1), rstride.push_back(0);
    Device& dev = grad.device();
    cl_kernel k = dev.kernel("elementwise", "sum_to_shape");
    cl_int n_out = as_int(out.numel()), n_red = as_int(shape_numel(rsize));
    set_kernel_args(k, grad.buffer(), as_int(grad.offset()), out.buffer(), as_int(out.offset()),
                    n_out, pack8(aligned, 1), pack8(ostride, 0), n_red, pack8(rsize, 1),
                    pack8(rstride, 0), beta);
    dev.launch1d(k, n_out);
}

Tensor sum_to_shape(const Tensor& grad, const Shape& shape) {
    Tensor out = Tensor::empty(grad.device(), shape);
    sum_to_shape_into(grad, out, 0.0f);
    return out;
}

void axpy_(Tensor& y, float alpha, const Tensor& x) {
    check_in("axpy_", "y", y);
    check_in("axpy_", "x", x);
    RPF_CHECK(y.numel() == x.numel(), "axpy_: y ", y.describe(), " and x ", x.describe(),
              " differ in size");
    RPF_CHECK(y.is_contiguous(), "axpy_: y must be contiguous, got ", y.describe());
    Tensor xc = x.contiguous();
    Device& dev = y.device();
    cl_kernel k = dev.kernel("elementwise", "axpy");
    cl_int n = as_int(y.numel());
    set_kernel_args(k, y.buffer(), as_int(y.offset()), xc.buffer(), as_int(xc.offset()), n, alpha);
    dev.launch1d(k, vec8_items(n));
    derived_cache::written(y.buffer());  // y may be a weight (EMA average swapped in)
}

Tensor scale(const Tensor& x, float alpha, float beta) {
    check_in("scale", "x", x);
    Tensor xc = x.contiguous();
    Device& dev = x.device();
    Tensor y = Tensor::empty(dev, x.shape());
    cl_kernel k = dev.kernel("elementwise", "scale_fwd");
    cl_int n = as_int(y.numel());
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), y.buffer(), as_int(y.offset()), n, alpha,
                    beta);
    dev.launch1d(k, vec8_items(n));
    return y;
}

Tensor activation_fwd(Act act, const Tensor& x) {
    check_in("activation_fwd", "x", x);
    Tensor xc = x.contiguous();
    Device& dev = x.device();
    Tensor y = Tensor::empty(dev, x.shape());
    cl_kernel k = dev.kernel("elementwise", "activation_fwd", act_option(act));
    cl_int n = as_int(y.numel());
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), y.buffer(), as_int(y.offset()), n);
    dev.launch1d(k, vec8_items(n));
    return y;
}

Tensor activation_bwd(Act act, const Tensor& x, const Tensor& dy) {
    check_in("activation_bwd", "x", x);
    check_shape("activation_bwd", "dy", dy, x.shape());
    Tensor xc = x.contiguous(), dyc = dy.contiguous();
    Device& dev = x.device();
    Tensor dx = Tensor::empty(dev, x.shape());
    cl_kernel k = dev.kernel("elementwise", "activation_bwd", act_option(act));
    cl_int n = as_int(dx.numel());
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), dyc.buffer(), as_int(dyc.offset()),
                    dx.buffer(), as_int(dx.offset()), n);
    dev.launch1d(k, vec8_items(n));
    return dx;
}

Tensor row_scale_add(const Tensor& y, const Tensor& h, const Tensor& m) {
    const char* op = "row_scale_add";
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
    as_int(op, "size", h.numel());
    Tensor hc = h.contiguous(), mc = m.contiguous();
    Tensor yc = y.defined() ? y.contiguous() : hc;
    cl_kernel k = dev.kernel("elementwise", "row_scale_add");
    set_kernel_args(k, yc.buffer(), as_int(yc.offset()), cl_int{y.defined() ? 1 : 0}, hc.buffer(),
                    as_int(hc.offset()), mc.buffer(), as_int(mc.offset()), out.buffer(),
                    as_int(out.offset()), as_int(rows), as_int(cols));
    size_t g[2] = {static_cast<size_t>(cols), static_cast<size_t>(rows)};
    dev.launch(k, 2, g, nullptr);
    return out;
}

Tensor geglu_fwd(const Tensor& x) {
    check_in("geglu_fwd", "x", x);
    int64_t c = x.size(-1);
    RPF_CHECK(c % 2 == 0, "geglu_fwd: last dimension of ", x.describe(), " must be even");
    Tensor xc = x.contiguous();
    Shape ys = x.shape();
    ys.back() = c / 2;
    Device& dev = x.device();
    Tensor y = Tensor::empty(dev, ys);
    cl_kernel k = dev.kernel("elementwise", "geglu_fwd");
    cl_int rows = as_int(x.numel() / c), h = as_int(c / 2);
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), y.buffer(), as_int(y.offset()), rows, h);
    size_t g[2] = {vec8_items(h), static_cast<size_t>(rows)};
    dev.launch(k, 2, g);
    return y;
}

Tensor geglu_bwd(const Tensor& x, const Tensor& dy) {
    check_in("geglu_bwd", "x", x);
    int64_t c = x.size(-1);
    Shape ys = x.shape();
    ys.back() = c / 2;
    check_shape("geglu_bwd", "dy", dy, ys);
    Tensor xc = x.contiguous(), dyc = dy.contiguous();
    Device& dev = x.device();
    Tensor dx = Tensor::empty(dev, x.shape());
    cl_kernel k = dev.kernel("elementwise", "geglu_bwd");
    cl_int rows = as_int(x.numel() / c), h = as_int(c / 2);
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), dyc.buffer(), as_int(dyc.offset()),
                    dx.buffer(), as_int(dx.offset()), rows, h);
    size_t g[2] = {vec8_items(h), static_cast<size_t>(rows)};
    dev.launch(k, 2, g);
    return dx;
}

}  // namespace rpf::ops
