// PTv3 autograd wrappers (see autograd_sparse.hpp): forward through host/ops, backward closures
// that accumulate into the inputs' grads (parameter grads in place with grad_beta 1).
#include "host/autograd_sparse.hpp"

#include "host/autograd_ops.hpp"
#include "host/env.hpp"
#include "host/ops/elementwise.hpp"
#include "host/ops/gather_scatter.hpp"
#include "host/ops/random.hpp"

namespace rpf::ag {

namespace {
// The grad of a parameter-like Var as an accumulation target (zeros on first use), or null
// when v is null or needs no gradient.
Tensor* grad_target(const Var& v) {
    if (!v || !v->requires_grad) return nullptr;
    if (!v->grad.defined()) v->grad = Tensor::zeros(v->value.device(), v->value.shape());
    return &v->grad;
}
}  // namespace

const ops::SparseConvCsr& NbrTable::transpose(int64_t n_src) const {
    RPF_CHECK(nbr.defined(), "NbrTable: no neighbour table set");
    RPF_CHECK(cache_, "NbrTable: cache missing (moved-from table?)");
    if (!cache_->csr || cache_->csr->n_src != n_src)
        cache_->csr =
            std::make_shared<const ops::SparseConvCsr>(ops::sparse_conv_transpose(nbr, n_src));
    return *cache_->csr;
}

const Tensor& NbrTable::row_order(int64_t n_src) const {
    RPF_CHECK(nbr.defined(), "NbrTable: no neighbour table set");
    RPF_CHECK(cache_, "NbrTable: cache missing (moved-from table?)");
    const bool off = env::is(env::Knob::kSpconvRows, "none");
    if (off || nbr.ndim() != 2 || nbr.size(1) > 62) return cache_->row_order;  // undefined
    if (!cache_->row_order.defined() || cache_->row_order_src != n_src) {
        cache_->row_order = ops::sparse_conv_row_order(nbr, n_src);
        cache_->row_order_src = n_src;
    }
    return cache_->row_order;
}

Var sparse_conv(Tape& tape, const Var& x, const NbrTable& nbr, const Var& w, const Var& b) {
    RPF_CHECK(x && w, "sparse_conv: x and w are required");
    const bool ordered = nbr.nbr.defined() && nbr.nbr.ndim() == 2 && x->value.ndim() == 2 &&
                         ops::sparse_conv_fwd_uses_row_order(nbr.nbr.size(0), x->value.size(1));
    Var out = constant(ops::sparse_conv_fwd(x->value, nbr.nbr, w->value, b ? b->value : Tensor(),
                                            ordered ? nbr.row_order(x->value.size(0)) : Tensor()));
    if (tape.needs({&x, &w, &b}))
        tape.record(out, [x, nbr, w, b](const Tensor& g) {
            Tensor* dw = grad_target(w);
            Tensor* db = grad_target(b);
            const ops::SparseConvCsr* csr =
                x->requires_grad ? &nbr.transpose(x->value.size(0)) : nullptr;
            Tensor dx = ops::sparse_conv_bwd(x->value, nbr.nbr, csr, w->value, g, dw, db,
                                             x->requires_grad, 1.0f);
            if (x->requires_grad) accumulate(*x, dx);
        });
    return out;
}

Var batch_norm(Tape& tape, const Var& x, const Var& gamma, const Var& beta, Tensor& running_mean,
               Tensor& running_var, bool training, float momentum, float eps) {
    RPF_CHECK(x && gamma && beta, "batch_norm: x, gamma and beta are required");
    auto r = ops::batch_norm_fwd(x->value, gamma->value, beta->value, running_mean, running_var,
                                 training, momentum, eps);
    Var out = constant(r.y);
    if (tape.needs({&x, &gamma, &beta}))
        tape.record(out, [x, gamma, beta, r, training](const Tensor& g) {
            Tensor* dg = grad_target(gamma);
            Tensor* db = grad_target(beta);
            Tensor dx = ops::batch_norm_bwd(x->value, g, r.mean, r.rstd, gamma->value, training, dg,
                                            db, 1.0f);
            if (x->requires_grad) accumulate(*x, dx);
        });
    return out;
}

Var gather_rows(Tape& tape, const Var& src, const Tensor& idx) {
    Var out = constant(ops::gather_rows(src->value, idx));
    if (tape.needs({&src}))
        tape.record(out, [src, idx](const Tensor& g) {
            accumulate(*src, ops::scatter_add_rows(g, ops::index_csr(idx, src->value.size(0))));
        });
    return out;
}

Var gather_rows(Tape& tape, const Var& src, const Tensor& idx, const ops::IndexCsr& csr) {
    RPF_CHECK(
        csr.n_out == src->value.size(0) && csr.perm.defined() && csr.perm.numel() == idx.numel(),
        "gather_rows: CSR (", csr.n_out, " destinations, perm ", csr.perm.describe(),
        ") does not fit src ", src->value.describe(), " and idx ", idx.describe());
    Var out = constant(ops::gather_rows(src->value, idx));
    if (tape.needs({&src}))
        tape.record(
            out, [src, csr](const Tensor& g) { accumulate(*src, ops::scatter_add_rows(g, csr)); });
    return out;
}

Var segment_max(Tape& tape, const Var& x, const Tensor& offsets, const Tensor& perm) {
    auto r = ops::segment_reduce(x->value, offsets, ops::SegReduce::kMax, perm);
    Var out = constant(r.y);
    if (tape.needs({&x}))
        tape.record(out, [x, offsets, perm, r](const Tensor& g) {
            accumulate(*x, ops::segment_reduce_bwd(g, offsets, ops::SegReduce::kMax,
                                                   x->value.size(0), r.argmax, perm));
        });
    return out;
}

Tensor drop_path_mask(Device& dev, int64_t n, float p, uint64_t seed, uint64_t stream) {
    RPF_CHECK(p >= 0.0f && p <= 1.0f, "drop_path: p must be in [0, 1], got ", p);
    RPF_CHECK(stream < (uint64_t(1) << 32), "drop_path: stream ", stream, " must be < 2^32");
    RPF_CHECK(n >= 0 && n < (int64_t(1) << 31), "drop_path: bad row count ", n);
    Tensor drop = Tensor::empty(dev, {n, 1});
    ops::rand_bernoulli_(drop, p, seed, stream << 32);  // 1 where U < p
    if (n == 0) return drop;
    const float s = p < 1.0f ? 1.0f / (1.0f - p) : 0.0f;
    return ops::scale(drop, -s, s);  // s * (1 - drop)
}

Var drop_path(Tape& tape, const Var& x, float p, bool training, uint64_t seed, uint64_t stream) {
    RPF_CHECK(p >= 0.0f && p <= 1.0f, "drop_path: p must be in [0, 1], got ", p);
    if (p == 0.0f || !training) return x;
    const Tensor& xv = x->value;
    RPF_CHECK(xv.ndim() >= 1, "drop_path: x must have a row dimension, got ", xv.describe());
    Tensor mask = drop_path_mask(xv.device(), xv.size(0), p, seed, stream);
    if (xv.numel() == 0) return constant(xv);
    Shape ms(static_cast<size_t>(xv.ndim()), 1);
    ms[0] = xv.size(0);
    mask = mask.view(ms);
    Var out = constant(ops::mul(xv, mask));
    if (tape.needs({&x}))
        tape.record(out, [x, mask](const Tensor& g) { accumulate(*x, ops::mul(g, mask)); });
    return out;
}

Var drop_path_add(Tape& tape, const Var& y, const Var& h, float p, bool training, uint64_t seed,
                  uint64_t stream) {
    RPF_CHECK(p >= 0.0f && p <= 1.0f, "drop_path: p must be in [0, 1], got ", p);
    RPF_CHECK(y && h, "drop_path_add: y and h are required");
    if (p == 0.0f || !training) return add(tape, y, h);
    const Tensor& hv = h->value;
    RPF_CHECK(hv.ndim() >= 1, "drop_path: h must have a row dimension, got ", hv.describe());
    check_shape("drop_path_add", "y", y->value, hv.shape());
    Tensor mask = drop_path_mask(hv.device(), hv.size(0), p, seed, stream);
    Var out = constant(ops::row_scale_add(y->value, hv, mask));
    if (tape.needs({&y, &h}))
        tape.record(out, [y, h, mask](const Tensor& g) {
            if (h->requires_grad) accumulate(*h, ops::row_scale_add(Tensor(), g, mask));
            if (y->requires_grad) accumulate(*y, g);
        });
    return out;
}

}  // namespace rpf::ag
