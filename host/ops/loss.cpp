// Host wrappers of cl_kernels/loss.cl: deterministic two-pass reductions and the MSE and
// BCE-with-logits losses.
#include "host/ops/loss.hpp"

#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
void check_scalar_out(const char* op, const Tensor& out) {
    check_dtype(op, "out", out, DType::F32);
    RPF_CHECK(out.numel() == 1, op, ": out must hold one element, got ", out.describe());
}
// out = alpha * sum_i term(a_i, b_i) (mode as in loss.cl).
void reduce(const Tensor& a, const Tensor* b, int mode, float alpha, Tensor& out) {
    Device& dev = a.device();
    Tensor ac = a.contiguous();
    Tensor bc = b ? b->contiguous() : ac;
    Tensor partials = Tensor::empty(dev, {kReducePartials});
    cl_kernel k1 = dev.kernel("loss", "loss_reduce_partials");
    set_kernel_args(k1, ac.buffer(), as_int(ac.offset()), bc.buffer(), as_int(bc.offset()),
                    as_int(a.numel()), static_cast<cl_int>(mode), partials.buffer());
    dev.launch1d(k1, kReducePartials);
    cl_kernel k2 = dev.kernel("loss", "loss_reduce_finish");
    set_kernel_args(k2, partials.buffer(), out.buffer(), as_int(out.offset()), alpha);
    dev.launch1d(k2, 1);
}
void check_pair(const char* op, const char* an, const Tensor& a, const char* bn, const Tensor& b) {
    check_in(op, an, a);
    check_in(op, bn, b);
    check_same_device(op, a, b);
    RPF_CHECK(a.shape() == b.shape(), op, ": ", an, " ", a.describe(), " and ", bn, " ",
              b.describe(), " differ in shape");
}
void check_dloss(const char* op, const Tensor& dloss) {
    check_dtype(op, "dloss", dloss, DType::F32);
    RPF_CHECK(dloss.numel() == 1, op, ": dloss must hold one element, got ", dloss.describe());
}
}  // namespace

void sum_all_into(const Tensor& x, float alpha, Tensor& out) {
    check_in("sum_all", "x", x);
    check_scalar_out("sum_all", out);
    reduce(x, nullptr, 0, alpha, out);
}

Tensor sum_all(const Tensor& x) {
    check_in("sum_all", "x", x);
    Tensor out = Tensor::empty(x.device(), {1});
    sum_all_into(x, 1.0f, out);
    return out;
}

Tensor mean_all(const Tensor& x) {
    check_in("mean_all", "x", x);
    Tensor out = Tensor::empty(x.device(), {1});
    sum_all_into(x, 1.0f / static_cast<float>(x.numel()), out);
    return out;
}

void mse_loss_fwd_into(const Tensor& pred, const Tensor& target, Tensor& out) {
    check_pair("mse_loss_fwd", "pred", pred, "target", target);
    check_scalar_out("mse_loss_fwd", out);
    reduce(pred, &target, 1, 1.0f / static_cast<float>(pred.numel()), out);
}

Tensor mse_loss_fwd(const Tensor& pred, const Tensor& target) {
    check_pair("mse_loss_fwd", "pred", pred, "target", target);
    Tensor out = Tensor::empty(pred.device(), {1});
    mse_loss_fwd_into(pred, target, out);
    return out;
}

void mse_loss_bwd_into(const Tensor& pred, const Tensor& target, const Tensor& dloss,
                       Tensor& dpred) {
    const char* op = "mse_loss_bwd";
    check_pair(op, "pred", pred, "target", target);
    check_dloss(op, dloss);
    check_out(op, "dpred", dpred, pred.shape());
    Device& dev = pred.device();
    Tensor pc = pred.contiguous(), tc = target.contiguous();
    cl_kernel k = dev.kernel("loss", "mse_bwd");
    set_kernel_args(k, pc.buffer(), as_int(pc.offset()), tc.buffer(), as_int(tc.offset()),
                    dloss.buffer(), as_int(dloss.offset()), dpred.buffer(), as_int(dpred.offset()),
                    as_int(pred.numel()));
    dev.launch1d(k, static_cast<size_t>(pred.numel()));
}

Tensor mse_loss_bwd(const Tensor& pred, const Tensor& target, const Tensor& dloss) {
    check_pair("mse_loss_bwd", "pred", pred, "target", target);
    Tensor d = Tensor::empty(pred.device(), pred.shape());
    mse_loss_bwd_into(pred, target, dloss, d);
    return d;
}

void bce_with_logits_fwd_into(const Tensor& logits, const Tensor& targets, Tensor& out) {
    check_pair("bce_with_logits_fwd", "logits", logits, "targets", targets);
    check_scalar_out("bce_with_logits_fwd", out);
    reduce(logits, &targets, 2, 1.0f / static_cast<float>(logits.numel()), out);
}

Tensor bce_with_logits_fwd(const Tensor& logits, const Tensor& targets) {
    check_pair("bce_with_logits_fwd", "logits", logits, "targets", targets);
    Tensor out = Tensor::empty(logits.device(), {1});
    bce_with_logits_fwd_into(logits, targets, out);
    return out;
}

void bce_with_logits_bwd_into(const Tensor& logits, const Tensor& targets, const Tensor& dloss,
                              Tensor& dlogits) {
    const char* op = "bce_with_logits_bwd";
    check_pair(op, "logits", logits, "targets", targets);
    check_dloss(op, dloss);
    check_out(op, "dlogits", dlogits, logits.shape());
    Device& dev = logits.device();
    Tensor xc = logits.contiguous(), yc = targets.contiguous();
    cl_kernel k = dev.kernel("loss", "bce_logits_bwd");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), yc.buffer(), as_int(yc.offset()),
                    dloss.buffer(), as_int(dloss.offset()), dlogits.buffer(),
                    as_int(dlogits.offset()), as_int(logits.numel()));
    dev.launch1d(k, static_cast<size_t>(logits.numel()));
}

Tensor bce_with_logits_bwd(const Tensor& logits, const Tensor& targets, const Tensor& dloss) {
    check_pair("bce_with_logits_bwd", "logits", logits, "targets", targets);
    Tensor d = Tensor::empty(logits.device(), logits.shape());
    bce_with_logits_bwd_into(logits, targets, dloss, d);
    return d;
}

}  // namespace rpf::ops
