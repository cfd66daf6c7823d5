// Host wrappers of cl_kernels/softmax.cl.
// Validation (dtype, shape, non-empty) happens before any enqueue; one work-item per row.
#include "host/ops/softmax.hpp"

#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
}  // namespace

void softmax_fwd_into(const Tensor& x, Tensor& y) {
    const char* op = "softmax_fwd";
    check_in(op, "x", x);
    check_out(op, "y", y, x.shape());
    Device& dev = x.device();
    Tensor xc = x.contiguous();
    int64_t c = x.size(-1), rows = x.numel() / c;
    cl_kernel k = dev.kernel("softmax", "softmax_fwd");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), y.buffer(), as_int(y.offset()),
                    as_int(rows), as_int(c));
    dev.launch1d(k, static_cast<size_t>(rows));
}

Tensor softmax_fwd(const Tensor& x) {
    check_in("softmax_fwd", "x", x);
    Tensor y = Tensor::empty(x.device(), x.shape());
    softmax_fwd_into(x, y);
    return y;
}

void softmax_bwd_into(const Tensor& y, const Tensor& dy, Tensor& dx) {
    const char* op = "softmax_bwd";
    check_in(op, "y", y);
    check_in(op, "dy", dy);
    check_shape(op, "dy", dy, y.shape());
    check_out(op, "dx", dx, y.shape());
    Device& dev = y.device();
    Tensor yc = y.contiguous(), dyc = dy.contiguous();
    int64_t c = y.size(-1), rows = y.numel() / c;
    cl_kernel k = dev.kernel("softmax", "softmax_bwd");
    set_kernel_args(k, yc.buffer(), as_int(yc.offset()), dyc.buffer(), as_int(dyc.offset()),
                    dx.buffer(), as_int(dx.offset()), as_int(rows), as_int(c));
    dev.launch1d(k, static_cast<size_t>(rows));
}

Tensor softmax_bwd(const Tensor& y, const Tensor& dy) {
    check_in("softmax_bwd", "y", y);
    Tensor dx = Tensor::empty(y.device(), y.shape());
    softmax_bwd_into(y, dy, dx);
    return dx;
}

}  // namespace rpf::ops
