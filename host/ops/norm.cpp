// Host wrappers of cl_kernels/norm.cl: LayerNorm, AdaLN modulation, QK-norm, BatchNorm1d.
// Column reductions run as norm_grad_partials/batch_norm_stat_partials (fixed 64-row chunks)
// followed by norm_partials_finish, so results do not depend on the device or its work-group size.
#include "host/ops/norm.hpp"

#include <cmath>

#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {
constexpr int64_t kChunk = 64;  // RPF_NORM_CHUNK in norm.cl

int64_t nchunks(int64_t rows) { return (rows + kChunk - 1) / kChunk; }
// A 2-D operand with unit column stride: (buffer, offset, row stride).
struct RowBlock {
    cl_mem buf;
    cl_int off, ld;
};
RowBlock row_block(const char* op, const char* arg, const Tensor& t) {
    RPF_CHECK(t.ndim() == 2, op, ": ", arg, " must be 2-D, got ", t.describe());
    RPF_CHECK(t.strides()[1] == 1 || t.size(1) == 1, op, ": ", arg,
              " needs unit column stride, got ", t.describe());
    return {t.buffer(), as_int(t.offset()), as_int(t.size(0) == 1 ? t.size(1) : t.strides()[0])};
}

// Partial sums (groups, nchunk, c) of dy * xhat (and dy) as grad_partials computes them.
struct Partials {
    Tensor xdy, dy;
    int64_t nchunk;
};
Partials grad_partials(Device& dev, RowBlock x, RowBlock dy, cl_mem a, cl_int a_off, cl_mem b,
                       cl_int b_off, int mode, int head_dim, int heads, int64_t groups,
                       int64_t group_rows, int64_t c, bool want_dy) {
    Partials p;
    p.nchunk = nchunks(group_rows);
    p.xdy = Tensor::empty(dev, {groups, p.nchunk, c});
    if (want_dy) p.dy = Tensor::empty(dev, {groups, p.nchunk, c});
    cl_kernel k = dev.kernel("norm", "norm_grad_partials");
    cl_mem pdy = want_dy ? p.dy.buffer() : p.xdy.buffer();
    set_kernel_args(k, x.buf, x.off, x.ld, dy.buf, dy.off, dy.ld, a, a_off, b, b_off,
                    static_cast<cl_int>(mode), static_cast<cl_int>(head_dim),
                    static_cast<cl_int>(heads), p.xdy.buffer(), pdy, static_cast<cl_int>(want_dy),
                    as_int(groups), as_int(group_rows), as_int(c), as_int(p.nchunk));
    dev.launch1d(k, static_cast<size_t>(groups * p.nchunk * c));
    return p;
}
// out[g * out_ld + col] = beta * out + alpha * sum_k partial[g, k, col].
void finish(Device& dev, const Tensor& partial, int64_t nchunk, int64_t c, int64_t groups,
            cl_mem out, int64_t out_off, int64_t out_ld, float alpha, float beta) {
    cl_kernel k = dev.kernel("norm", "norm_partials_finish");
    set_kernel_args(k, partial.buffer(), as_int(nchunk), as_int(c), as_int(groups), out,
                    as_int(out_off), as_int(out_ld), alpha, beta);
    dev.launch1d(k, static_cast<size_t>(groups * c));
}
void check_param_grad(const char* op, const char* arg, const Tensor* g, const Shape& shape) {
    if (!g) return;
    check_dtype(op, arg, *g, DType::F32);
    check_shape(op, arg, *g, shape);
    RPF_CHECK(g->is_contiguous(), op, ": ", arg, " must be contiguous, got ", g->describe());
}
void accumulate(Device& dev, const Tensor& in, Tensor& out, float beta) {
    cl_kernel k = dev.kernel("norm", "norm_accumulate");
    set_kernel_args(k, in.buffer(), out.buffer(), as_int(out.offset()), as_int(in.numel()), beta);
    dev.launch1d(k, static_cast<size_t>(in.numel()));
}
}  // namespace

// ---------------------------------------------------------------- LayerNorm

void layer_norm_fwd_into(const Tensor& x, const Tensor& gamma, const Tensor& beta, float eps,
                         LayerNormOut& out) {
    const char* op = "layer_norm_fwd";
    check_in(op, "x", x);
    int64_t c = x.size(-1), rows = x.numel() / c;
    RPF_CHECK(gamma.defined() == beta.defined(), op,
              ": gamma and beta must both be given or both be omitted");
    bool affine = gamma.defined();
    if (affine) {
        check_dtype(op, "gamma", gamma, DType::F32);
        check_dtype(op, "beta", beta, DType::F32);
        check_shape(op, "gamma", gamma, {c});
        check_shape(op, "beta", beta, {c});
    }
    check_out(op, "y", out.y, x.shape());
    check_out(op, "mean", out.mean, {rows});
    check_out(op, "rstd", out.rstd, {rows});
    Device& dev = x.device();
    Tensor xc = x.contiguous();
    Tensor gc = affine ? gamma.contiguous() : xc, bc = affine ? beta.contiguous() : xc;
    cl_kernel k = dev.kernel("norm", "layer_norm_fwd");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), out.y.buffer(), as_int(out.y.offset()),
                    gc.buffer(), as_int(gc.offset()), bc.buffer(), as_int(bc.offset()),
                    out.mean.buffer(), as_int(out.mean.offset()), out.rstd.buffer(),
                    as_int(out.rstd.offset()), as_int(rows), as_int(c), eps,
                    static_cast<cl_int>(affine));
    dev.launch1d(k, static_cast<size_t>(rows));
}

LayerNormOut layer_norm_fwd(const Tensor& x, const Tensor& gamma, const Tensor& beta, float eps) {
    check_in("layer_norm_fwd", "x", x);
    Device& dev = x.device();
    int64_t rows = x.numel() / x.size(-1);
    LayerNormOut out{Tensor::empty(dev, x.shape()), Tensor::empty(dev, {rows}),
                     Tensor::empty(dev, {rows})};
    layer_norm_fwd_into(x, gamma, beta, eps, out);
    return out;
}

void layer_norm_bwd_into(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                         const Tensor& gamma, Tensor& dx, Tensor* dgamma, Tensor* dbeta,
                         float beta_acc) {
    const char* op = "layer_norm_bwd";
    check_in(op, "x", x);
    check_shape(op, "dy", dy, x.shape());
    check_dtype(op, "dy", dy, DType::F32);
    int64_t c = x.size(-1), rows = x.numel() / c;
    check_shape(op, "mean", mean, {rows});
    check_shape(op, "rstd", rstd, {rows});
    bool affine = gamma.defined();
    if (affine) check_shape(op, "gamma", gamma, {c});
    RPF_CHECK(affine || (!dgamma && !dbeta), op, ": dgamma/dbeta requested without gamma");
    check_param_grad(op, "dgamma", dgamma, {c});
    check_param_grad(op, "dbeta", dbeta, {c});
    check_out(op, "dx", dx, x.shape());
    Device& dev = x.device();
    Tensor xc = x.contiguous(), dyc = dy.contiguous(), mc = mean.contiguous(),
           rc = rstd.contiguous();
    Tensor gc = affine ? gamma.contiguous() : xc;
    cl_kernel k = dev.kernel("norm", "layer_norm_bwd_dx");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), dyc.buffer(), as_int(dyc.offset()),
                    mc.buffer(), as_int(mc.offset()), rc.buffer(), as_int(rc.offset()), gc.buffer(),
                    as_int(gc.offset()), dx.buffer(), as_int(dx.offset()), as_int(rows), as_int(c),
                    static_cast<cl_int>(affine));
    dev.launch1d(k, static_cast<size_t>(rows));
    if (dgamma || dbeta) {
        Partials p = grad_partials(dev, {xc.buffer(), as_int(xc.offset()), as_int(c)},
                                   {dyc.buffer(), as_int(dyc.offset()), as_int(c)}, mc.buffer(),
                                   as_int(mc.offset()), rc.buffer(), as_int(rc.offset()), 1, 1, 1,
                                   1, rows, c, dbeta != nullptr);
        if (dgamma)
            finish(dev, p.xdy, p.nchunk, c, 1, dgamma->buffer(), dgamma->offset(), c, 1.0f,
                   beta_acc);
        if (dbeta)
            finish(dev, p.dy, p.nchunk, c, 1, dbeta->buffer(), dbeta->offset(), c, 1.0f, beta_acc);
    }
}

Tensor layer_norm_bwd(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                      const Tensor& gamma, Tensor* dgamma, Tensor* dbeta, float beta_acc) {
    check_in("layer_norm_bwd", "x", x);
    Tensor dx = Tensor::empty(x.device(), x.shape());
    layer_norm_bwd_into(x, dy, mean, rstd, gamma, dx, dgamma, dbeta, beta_acc);
    return dx;
}

// ---------------------------------------------------------------- AdaLN

namespace {
void check_adaln(const char* op, const Tensor& xhat, const Tensor& t, const char* arg) {
    check_in(op, arg, t);
    int64_t b = xhat.size(0), c = xhat.size(2);
    check_shape(op, arg, t, {b, c});
    (void)row_block(op, arg, t);
}
}  // namespace

void adaln_modulate_fwd_into(const Tensor& xhat, const Tensor& scale, const Tensor& shift,
                             Tensor& y) {
    const char* op = "adaln_modulate_fwd";
    check_in(op, "xhat", xhat);
    RPF_CHECK(xhat.ndim() == 3, op, ": xhat must be (B, N, C), got ", xhat.describe());
    check_adaln(op, xhat, scale, "scale");
    check_adaln(op, xhat, shift, "shift");
    check_out(op, "y", y, xhat.shape());
    Device& dev = xhat.device();
    Tensor xc = xhat.contiguous();
    RowBlock s = row_block(op, "scale", scale), t = row_block(op, "shift", shift);
    cl_kernel k = dev.kernel("norm", "adaln_modulate_fwd");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), s.buf, s.off, s.ld, t.buf, t.off, t.ld,
                    y.buffer(), as_int(y.offset()), as_int(xhat.size(1)), as_int(xhat.size(2)),
                    as_int(xhat.size(0) * xhat.size(1)));
    size_t g[2] = {vec8_items(xhat.size(2)), static_cast<size_t>(xhat.size(0) * xhat.size(1))};
    dev.launch(k, 2, g);
}

Tensor adaln_modulate_fwd(const Tensor& xhat, const Tensor& scale, const Tensor& shift) {
    check_in("adaln_modulate_fwd", "xhat", xhat);
    Tensor y = Tensor::empty(xhat.device(), xhat.shape());
    adaln_modulate_fwd_into(xhat, scale, shift, y);
    return y;
}

void adaln_modulate_bwd_into(const Tensor& xhat, const Tensor& scale, const Tensor& dy,
                             Tensor& dxhat, Tensor& dscale, Tensor& dshift, float beta_acc) {
    const char* op = "adaln_modulate_bwd";
    check_in(op, "xhat", xhat);
    RPF_CHECK(xhat.ndim() == 3, op, ": xhat must be (B, N, C), got ", xhat.describe());
    check_adaln(op, xhat, scale, "scale");
    check_shape(op, "dy", dy, xhat.shape());
    check_dtype(op, "dy", dy, DType::F32);
    check_out(op, "dxhat", dxhat, xhat.shape());
    check_adaln(op, xhat, dscale, "dscale");
    check_adaln(op, xhat, dshift, "dshift");
    Device& dev = xhat.device();
    int64_t b = xhat.size(0), n = xhat.size(1), c = xhat.size(2);
    Tensor xc = xhat.contiguous(), dyc = dy.contiguous();
    RowBlock s = row_block(op, "scale", scale);
    cl_kernel k = dev.kernel("norm", "adaln_modulate_bwd_dx");
    set_kernel_args(k, dyc.buffer(), as_int(dyc.offset()), s.buf, s.off, s.ld, dxhat.buffer(),
                    as_int(dxhat.offset()), as_int(n), as_int(c), as_int(b * n));
    size_t g[2] = {vec8_items(c), static_cast<size_t>(b * n)};
    dev.launch(k, 2, g);
    Partials p = grad_partials(dev, {xc.buffer(), as_int(xc.offset()), as_int(c)},
                               {dyc.buffer(), as_int(dyc.offset()), as_int(c)}, xc.buffer(), 0,
                               xc.buffer(), 0, 0, 1, 1, b, n, c, true);
    RowBlock ds = row_block(op, "dscale", dscale), dt = row_block(op, "dshift", dshift);
    finish(dev, p.xdy, p.nchunk, c, b, ds.buf, ds.off, ds.ld, 1.0f, beta_acc);
    finish(dev, p.dy, p.nchunk, c, b, dt.buf, dt.off, dt.ld, 1.0f, beta_acc);
}

AdaLnGrads adaln_modulate_bwd(const Tensor& xhat, const Tensor& scale, const Tensor& dy) {
    RPF_CHECK(xhat.defined() && xhat.ndim() == 3,
              "adaln_modulate_bwd: xhat must be (B, N, C), got ", xhat.describe());
    Device& dev = xhat.device();
    int64_t b = xhat.size(0), c = xhat.size(2);
    AdaLnGrads g{Tensor::empty(dev, xhat.shape()), Tensor::empty(dev, {b, c}),
                 Tensor::empty(dev, {b, c})};
    adaln_modulate_bwd_into(xhat, scale, dy, g.dxhat, g.dscale, g.dshift, 0.0f);
    return g;
}

// ---------------------------------------------------------------- QK-norm

namespace {
void check_qk(const char* op, const Tensor& x, const Tensor& gamma) {
    check_in(op, "x", x);
    check_in(op, "gamma", gamma);
    RPF_CHECK(gamma.ndim() == 2, op, ": gamma must be (H, D), got ", gamma.describe());
    RPF_CHECK(x.ndim() == 2 && x.size(1) == gamma.size(0) * gamma.size(1), op, ": x ", x.describe(),
              " must be (T, H*D) for gamma ", gamma.describe());
    (void)row_block(op, "x", x);
}
}  // namespace

void qk_norm_fwd_into(const Tensor& x, const Tensor& gamma, Tensor& out, float eps) {
    const char* op = "qk_norm_fwd";
    check_qk(op, x, gamma);
    check_shape(op, "out", out, x.shape());
    check_dtype(op, "out", out, DType::F32);
    Device& dev = x.device();
    RowBlock xb = row_block(op, "x", x), ob = row_block(op, "out", out);
    Tensor gc = gamma.contiguous();
    int64_t t = x.size(0), h = gamma.size(0), d = gamma.size(1);
    cl_kernel k = dev.kernel("norm", "qk_norm_fwd");
    set_kernel_args(k, xb.buf, xb.off, xb.ld, gc.buffer(), as_int(gc.offset()), ob.buf, ob.off,
                    ob.ld, as_int(t), as_int(h), as_int(d), eps);
    dev.launch1d(k, static_cast<size_t>(t * h));
}

Tensor qk_norm_fwd(const Tensor& x, const Tensor& gamma, float eps) {
    check_qk("qk_norm_fwd", x, gamma);
    Tensor out = Tensor::empty(x.device(), x.shape());
    qk_norm_fwd_into(x, gamma, out, eps);
    return out;
}

void qk_norm_bwd_into(const Tensor& x, const Tensor& gamma, const Tensor& dy, Tensor& dx,
                      Tensor* dgamma, float beta_acc, float eps) {
    const char* op = "qk_norm_bwd";
    check_qk(op, x, gamma);
    check_shape(op, "dy", dy, x.shape());
    check_dtype(op, "dy", dy, DType::F32);
    check_shape(op, "dx", dx, x.shape());
    check_dtype(op, "dx", dx, DType::F32);
    check_param_grad(op, "dgamma", dgamma, gamma.shape());
    Device& dev = x.device();
    RowBlock xb = row_block(op, "x", x), db = row_block(op, "dy", dy), ob = row_block(op, "dx", dx);
    Tensor gc = gamma.contiguous();
    int64_t t = x.size(0), h = gamma.size(0), d = gamma.size(1);
    Tensor rinv = Tensor::empty(dev, {t, h});
    cl_kernel k = dev.kernel("norm", "qk_norm_bwd_dx");
    set_kernel_args(k, xb.buf, xb.off, xb.ld, gc.buffer(), as_int(gc.offset()), db.buf, db.off,
                    db.ld, ob.buf, ob.off, ob.ld, rinv.buffer(), as_int(t), as_int(h), as_int(d),
                    eps);
    dev.launch1d(k, static_cast<size_t>(t * h));
    if (dgamma) {
        Partials p = grad_partials(dev, xb, db, rinv.buffer(), 0, rinv.buffer(), 0, 3,
                                   static_cast<int>(d), static_cast<int>(h), 1, t, h * d, false);
        finish(dev, p.xdy, p.nchunk, h * d, 1, dgamma->buffer(), dgamma->offset(), h * d, 1.0f,
               beta_acc);
    }
}

Tensor qk_norm_bwd(const Tensor& x, const Tensor& gamma, const Tensor& dy, Tensor* dgamma,
                   float beta_acc, float eps) {
    check_qk("qk_norm_bwd", x, gamma);
    Tensor dx = Tensor::empty(x.device(), x.shape());
    qk_norm_bwd_into(x, gamma, dy, dx, dgamma, beta_acc, eps);
    return dx;
}

// ---------------------------------------------------------------- BatchNorm1d

void batch_norm_fwd_into(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                         Tensor& running_mean, Tensor& running_var, bool training, float momentum,
                         float eps, BatchNormOut& out) {
    const char* op = "batch_norm_fwd";
    check_in(op, "x", x);
    RPF_CHECK(x.ndim() == 2, op, ": x must be (N, C), got ", x.describe());
    int64_t n = x.size(0), c = x.size(1);
    for (auto [arg, t] : {std::pair<const char*, const Tensor*>{"gamma", &gamma},
                          {"beta", &beta},
                          {"running_mean", &running_mean},
                          {"running_var", &running_var}}) {
        check_dtype(op, arg, *t, DType::F32);
        check_shape(op, arg, *t, {c});
    }
    RPF_CHECK(running_mean.is_contiguous() && running_var.is_contiguous(), op,
              ": running statistics must be contiguous");
    RPF_CHECK(!training || n >= 2, op, ": training needs more than 1 value per channel, got ",
              x.describe());
    check_out(op, "y", out.y, x.shape());
    check_out(op, "mean", out.mean, {c});
    check_out(op, "rstd", out.rstd, {c});
    Device& dev = x.device();
    Tensor xc = x.contiguous(), gc = gamma.contiguous(), bc = beta.contiguous();
    cl_int m_off = as_int(out.mean.offset()), r_off = as_int(out.rstd.offset());
    if (training) {
        int64_t nch = nchunks(n);
        Tensor partial = Tensor::empty(dev, {nch, c});
        Tensor var = Tensor::empty(dev, {c});
        cl_kernel kp = dev.kernel("norm", "batch_norm_stat_partials");
        for (int mode = 0; mode < 2; ++mode) {
            set_kernel_args(kp, xc.buffer(), as_int(xc.offset()), out.mean.buffer(), m_off,
                            static_cast<cl_int>(mode), partial.buffer(), as_int(n), as_int(c),
                            as_int(nch));
            dev.launch1d(kp, static_cast<size_t>(nch * c));
            if (mode == 0)
                finish(dev, partial, nch, c, 1, out.mean.buffer(), m_off, c,
                       1.0f / static_cast<float>(n), 0.0f);
            else
                finish(dev, partial, nch, c, 1, var.buffer(), 0, c, 1.0f / static_cast<float>(n),
                       0.0f);
        }
        cl_kernel kf = dev.kernel("norm", "batch_norm_finalize_train");
        set_kernel_args(kf, var.buffer(), out.rstd.buffer(), r_off, out.mean.buffer(), m_off,
                        running_mean.buffer(), as_int(running_mean.offset()), running_var.buffer(),
                        as_int(running_var.offset()), as_int(c), as_int(n), eps, momentum);
        dev.launch1d(kf, static_cast<size_t>(c));
    } else {
        cl_kernel kf = dev.kernel("norm", "batch_norm_finalize_eval");
        set_kernel_args(kf, running_mean.buffer(), as_int(running_mean.offset()),
                        running_var.buffer(), as_int(running_var.offset()), out.mean.buffer(),
                        m_off, out.rstd.buffer(), r_off, as_int(c), eps);
        dev.launch1d(kf, static_cast<size_t>(c));
    }
    cl_kernel ka = dev.kernel("norm", "batch_norm_apply");
    set_kernel_args(ka, xc.buffer(), as_int(xc.offset()), out.mean.buffer(), m_off,
                    out.rstd.buffer(), r_off, gc.buffer(), as_int(gc.offset()), bc.buffer(),
                    as_int(bc.offset()), out.y.buffer(), as_int(out.y.offset()), as_int(c),
                    as_int(n));
    size_t g[2] = {vec8_items(c), static_cast<size_t>(n)};
    dev.launch(ka, 2, g);
}

BatchNormOut batch_norm_fwd(const Tensor& x, const Tensor& gamma, const Tensor& beta,
                            Tensor& running_mean, Tensor& running_var, bool training,
                            float momentum, float eps) {
    check_in("batch_norm_fwd", "x", x);
    RPF_CHECK(x.ndim() == 2, "batch_norm_fwd: x must be (N, C), got ", x.describe());
    Device& dev = x.device();
    int64_t c = x.size(1);
    BatchNormOut out{Tensor::empty(dev, x.shape()), Tensor::empty(dev, {c}),
                     Tensor::empty(dev, {c})};
    batch_norm_fwd_into(x, gamma, beta, running_mean, running_var, training, momentum, eps, out);
    return out;
}

void batch_norm_bwd_into(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                         const Tensor& gamma, bool training, Tensor& dx, Tensor* dgamma,
                         Tensor* dbeta, float beta_acc) {
    const char* op = "batch_norm_bwd";
    check_in(op, "x", x);
    RPF_CHECK(x.ndim() == 2, op, ": x must be (N, C), got ", x.describe());
    int64_t n = x.size(0), c = x.size(1);
    check_shape(op, "dy", dy, x.shape());
    check_dtype(op, "dy", dy, DType::F32);
    check_shape(op, "mean", mean, {c});
    check_shape(op, "rstd", rstd, {c});
    check_shape(op, "gamma", gamma, {c});
    check_param_grad(op, "dgamma", dgamma, {c});
    check_param_grad(op, "dbeta", dbeta, {c});
    check_out(op, "dx", dx, x.shape());
    Device& dev = x.device();
    Tensor xc = x.contiguous(), dyc = dy.contiguous(), gc = gamma.contiguous();
    Tensor mc = mean.contiguous(), rc = rstd.contiguous();
    cl_int m_off = as_int(mc.offset()), r_off = as_int(rc.offset());
    Tensor sum_dy = Tensor::empty(dev, {c}), sum_dyxh = Tensor::empty(dev, {c});
    if (training || dgamma || dbeta) {
        Partials p = grad_partials(dev, {xc.buffer(), as_int(xc.offset()), as_int(c)},
                                   {dyc.buffer(), as_int(dyc.offset()), as_int(c)}, mc.buffer(),
                                   m_off, rc.buffer(), r_off, 2, 1, 1, 1, n, c, true);
        finish(dev, p.xdy, p.nchunk, c, 1, sum_dyxh.buffer(), 0, c, 1.0f, 0.0f);
        finish(dev, p.dy, p.nchunk, c, 1, sum_dy.buffer(), 0, c, 1.0f, 0.0f);
        if (dgamma) accumulate(dev, sum_dyxh, *dgamma, beta_acc);
        if (dbeta) accumulate(dev, sum_dy, *dbeta, beta_acc);
    }
    cl_kernel k = dev.kernel("norm", "batch_norm_bwd_dx");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), dyc.buffer(), as_int(dyc.offset()),
                    mc.buffer(), m_off, rc.buffer(), r_off, gc.buffer(), as_int(gc.offset()),
                    sum_dy.buffer(), sum_dyxh.buffer(), dx.buffer(), as_int(dx.offset()), as_int(c),
                    as_int(n), static_cast<cl_int>(training));
    size_t g[2] = {vec8_items(c), static_cast<size_t>(n)};
    dev.launch(k, 2, g);
}

Tensor batch_norm_bwd(const Tensor& x, const Tensor& dy, const Tensor& mean, const Tensor& rstd,
                      const Tensor& gamma, bool training, Tensor* dgamma, Tensor* dbeta,
                      float beta_acc) {
    check_in("batch_norm_bwd", "x", x);
    Tensor dx = Tensor::empty(x.device(), x.shape());
    batch_norm_bwd_into(x, dy, mean, rstd, gamma, training, dx, dgamma, dbeta, beta_acc);
    return dx;
}

}  // namespace rpf::ops
