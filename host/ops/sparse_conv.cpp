// Host side of the submanifold sparse conv (see sparse_conv.hpp): argument checks, the host
// build of the transpose CSR, weight packing, launches of the direct kernels
// (cl_kernels/sparse_conv.cl), and the GEMM variants' chunk loops (gather operands into a
// pooled buffer, then ops::gemm).
#include "host/ops/sparse_conv.hpp"

#include <algorithm>
#include <vector>

#include "host/env.hpp"
#include "host/ops/detail.hpp"
#include "host/ops/elementwise.hpp"
#include "host/ops/matmul.hpp"
#include "host/ops/serialize.hpp"

namespace rpf::ops {

namespace {

struct ConvDims {
    int64_t n_src, n_dst, koff, cin, cout;
};

// Validates x, nbr, w (and bias when defined) and returns the sizes.
ConvDims check_conv(const char* op, const Tensor& x, const Tensor& nbr, const Tensor& w,
                    const Tensor& bias) {
    check_dtype(op, "x", x, DType::F32);
    check_dtype(op, "nbr", nbr, DType::I32);
    check_dtype(op, "w", w, DType::F32);
    RPF_CHECK(x.ndim() == 2, op, ": x must be (N, Cin), got ", x.describe());
    RPF_CHECK(nbr.ndim() == 2 && nbr.size(1) >= 1, op, ": nbr must be (N, K) with K >= 1, got ",
              nbr.describe());
    RPF_CHECK(w.ndim() >= 3, op, ": w must be (Cout, K, Cin) (or (Cout, kx, ky, kz, Cin)), got ",
              w.describe());
    ConvDims d{x.size(0), nbr.size(0), nbr.size(1), x.size(1), w.size(0)};
    int64_t wk = 1;
    for (int i = 1; i + 1 < w.ndim(); ++i) wk *= w.size(i);
    RPF_CHECK(w.size(-1) == d.cin && wk == d.koff && d.cout >= 1 && d.cin >= 1, op, ": w ",
              w.describe(), " does not fit x ", x.describe(), " and nbr ", nbr.describe(),
              " (want (Cout, ", d.koff, ", ", d.cin, "))");
    RPF_CHECK(d.n_src >= 1 || d.n_dst == 0, op, ": x ", x.describe(), " has no rows but nbr ",
              nbr.describe(), " has");
    check_same_device(op, x, nbr);
    check_same_device(op, x, w);
    if (bias.defined()) {
        check_dtype(op, "bias", bias, DType::F32);
        check_shape(op, "bias", bias, {d.cout});
        check_same_device(op, x, bias);
    }
    as_int(op, "N * K", d.n_dst * d.koff);
    as_int(op, "N_src * K", d.n_src * d.koff + 1);
    as_int(op, "N * Cout", d.n_dst * d.cout);
    as_int(op, "N_src * Cin", d.n_src * d.cin);
    return d;
}

// (Cout, KC) -> (KC, cpad), zero beyond Cout: the forward's weight operand with unit column
// stride (cpad = Cout for the GEMM, Cout rounded up to 16 for the direct kernel).
Tensor weight_kc_cout(const Tensor& wc, int64_t cout, int64_t kc, int64_t cpad) {
    Device& dev = wc.device();
    Tensor wk = Tensor::empty(dev, {kc, cpad});
    cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_pad_w");
    set_kernel_args(k, wc.buffer(), as_int(wc.offset()), as_int(cout), as_int(kc), as_int(cpad),
                    wk.buffer());
    dev.launch1d(k, static_cast<size_t>(kc));
    return wk;
}

// (Cout, K, Cin) -> (K, Cout, Cin): the data gradient's B operand.
Tensor weight_k_cout_cin(const Tensor& wc, int64_t cout, int64_t koff, int64_t cin) {
    Device& dev = wc.device();
    Tensor wt = Tensor::empty(dev, {koff * cout, cin});
    cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_relayout_w");
    set_kernel_args(k, wc.buffer(), as_int(wc.offset()), as_int(cout), as_int(koff), as_int(cin),
                    wt.buffer());
    dev.launch1d(k, static_cast<size_t>(koff * cout));
    return wt;
}

void im2col_chunk(Device& dev, const Tensor& xc, const Tensor& nc, const ConvDims& d, int64_t row0,
                  int64_t rows, cl_mem col) {
    cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_im2col");
    set_kernel_args(k, xc.buffer(), as_int(xc.offset()), as_int(d.n_src), as_int(d.cin),
                    nc.buffer(), as_int(nc.offset()), as_int(d.koff), as_int(row0), as_int(rows),
                    col, cl_int{0});
    dev.launch1d(k, static_cast<size_t>(rows * d.koff));
}

// Rows of the direct forward's and dX's register blocks (FW_MR, DX_MR in sparse_conv.cl).
constexpr int64_t kFwMr = 6;
// Rows x outputs of sparse_conv_fwd_nt's block (NT_MR, NT_NR in sparse_conv.cl).
constexpr int64_t kNtMr = 1, kNtNr = 8;

// Forward variant: the direct kernel, except for Cin < 16 (the stem's Cin = 6 makes its inner
// loop too short; im2col + GEMM measured faster there). RPF_SPCONV_FWD=direct|gemm forces one.
bool fwd_direct(int64_t cin) {
    if (!env::text(env::Knob::kSpconvFwd)) return cin >= 16;
    return env::is(env::Knob::kSpconvFwd, "direct");
}

// Direct forward kernel for cin % 8 == 0: "nt" (sparse_conv_fwd_nt, reads w unpacked; few rows)
// when n_dst <= nt_max_rows(), else the panel kernel (sparse_conv_fwd_direct, packed weight).
// RPF_SPCONV_NT_ROWS overrides the bound (0: always the panel kernel).
// Measured on the official encoder's own neighbour tables (batch 1, 2-core PoCL, load ~4.5,
// best of 5 alternating): nt 2-3x faster at 24 rows x 512 channels and 128 x 256; on par at
// 550 x 128; the panel kernel with mask-ordered rows 1.3-2x faster at 1995 x 64 and 5000 x 32/64
// (its 6-row blocks reuse each weight panel 6 times).
int64_t nt_max_rows() { return env::integer_or(env::Knob::kSpconvNtRows, 512); }

// RPF_SPCONV_DX=gemm computes dX as transpose gathers + GEMM instead of the direct kernel.
bool dx_via_gemm() { return env::is(env::Knob::kSpconvDx, "gemm"); }

// Rows of dW's register block in sparse_conv_dw_partial (DW_MR there).
constexpr int64_t kDwMr = 6;

// dW variant: the direct kernel (present neighbours only) when Cin is a multiple of its
// 16-channel block, else chunked dy^T @ im2col GEMMs (the stem's Cin = 6 would waste most of
// a block). RPF_SPCONV_DW=direct|gemm forces one.
bool dw_via_gemm(int64_t cin) {
    if (!env::text(env::Knob::kSpconvDw)) return cin % 16 != 0;
    return env::is(env::Knob::kSpconvDw, "gemm");
}

// N splits of the direct dW kernel: enough work-items to fill the device (about 4096), but at
// least 128 rows per split. A function of the shapes only, so results are reproducible.
int64_t dw_splits(int64_t work_items, int64_t n) {
    int64_t s = (4096 + work_items - 1) / work_items;
    return std::max<int64_t>(1, std::min(s, (n + 127) / 128));
}

}  // namespace

int64_t sparse_conv_chunk_rows(int64_t width, int64_t rows) {
    const int64_t r =
        env::integer_or(env::Knob::kSpconvChunkRows,
                        std::max<int64_t>(256, (int64_t(8) << 20) / std::max<int64_t>(width, 1)));
    return std::max<int64_t>(1, std::min(r, rows));
}

SparseConvCsr sparse_conv_transpose(const Tensor& nbr, int64_t n_src) {
    const char* op = "sparse_conv_transpose";
    check_dtype(op, "nbr", nbr, DType::I32);
    RPF_CHECK(nbr.ndim() == 2 && nbr.size(1) >= 1, op, ": nbr must be (N, K), got ",
              nbr.describe());
    RPF_CHECK(n_src >= 0, op, ": bad source count ", n_src);
    const int64_t n_dst = nbr.size(0), koff = nbr.size(1);
    const int64_t keys = n_src * koff;
    as_int(op, "N_src * K + 1", keys + 1);
    as_int(op, "N * K", n_dst * koff);
    std::vector<int32_t> h = n_dst > 0 ? nbr.to_host_i32() : std::vector<int32_t>();
    std::vector<int32_t> off(static_cast<size_t>(keys) + 1, 0);
    for (int64_t i = 0; i < n_dst; ++i)
        for (int64_t k = 0; k < koff; ++k) {
            int32_t j = h[i * koff + k];
            RPF_CHECK(j >= -1 && j < n_src, op, ": nbr[", i, ", ", k, "] = ", j,
                      " is outside [-1, ", n_src, ") for nbr ", nbr.describe());
            if (j >= 0) off[j * koff + k + 1]++;
        }
    for (int64_t q = 0; q < keys; ++q) off[q + 1] += off[q];
    const int64_t pairs = off[keys];
    std::vector<int32_t> fill(off.begin(), off.end() - 1), rows(static_cast<size_t>(pairs));
    for (int64_t i = 0; i < n_dst; ++i)  // ascending i: each key's list is sorted
        for (int64_t k = 0; k < koff; ++k) {
            int32_t j = h[i * koff + k];
            if (j >= 0) rows[fill[j * koff + k]++] = static_cast<int32_t>(i);
        }
    Device& dev = nbr.device();
    SparseConvCsr csr;
    csr.offsets = Tensor::from_host_i32(dev, {keys + 1}, off);
    if (pairs > 0) csr.rows = Tensor::from_host_i32(dev, {pairs}, rows);
    csr.n_src = n_src;
    csr.n_dst = n_dst;
    csr.koff = koff;
    csr.pairs = pairs;
    return csr;
}

bool sparse_conv_fwd_uses_row_order(int64_t n_dst, int64_t cin) {
    return fwd_direct(cin) && !(cin % 8 == 0 && n_dst <= nt_max_rows());
}

Tensor sparse_conv_row_order(const Tensor& nbr, int64_t n_src) {
    const char* op = "sparse_conv_row_order";
    check_dtype(op, "nbr", nbr, DType::I32);
    RPF_CHECK(nbr.ndim() == 2 && nbr.size(1) >= 1 && nbr.size(1) <= 62, op,
              ": nbr must be (N, K) with 1 <= K <= 62, got ", nbr.describe());
    const int64_t n = nbr.size(0), koff = nbr.size(1);
    Device& dev = nbr.device();
    Tensor keys = Tensor::empty(dev, {n}, DType::I64);
    if (n > 0) {
        Tensor nc = nbr.contiguous();
        cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_row_mask");
        set_kernel_args(k, nc.buffer(), as_int(op, "offset", nc.offset()), as_int(op, "N", n),
                        as_int(koff), as_int(op, "N_src", n_src), keys.buffer());
        dev.launch1d(k, static_cast<size_t>(n));
    }
    return radix_sort_stable(keys, static_cast<int>(koff)).order;
}

void sparse_conv_fwd_into(const Tensor& x, const Tensor& nbr, const Tensor& w, const Tensor& bias,
                          Tensor& y, const Tensor& row_order) {
    const char* op = "sparse_conv_fwd";
    ConvDims d = check_conv(op, x, nbr, w, bias);
    check_dtype(op, "y", y, DType::F32);
    check_shape(op, "y", y, {d.n_dst, d.cout});
    RPF_CHECK(y.is_contiguous(), op, ": y must be contiguous, got ", y.describe());
    if (row_order.defined()) {
        check_dtype(op, "row_order", row_order, DType::I32);
        check_shape(op, "row_order", row_order, {d.n_dst});
        check_same_device(op, x, row_order);
    }
    if (d.n_dst == 0) return;
    Device& dev = x.device();
    Tensor xc = x.contiguous(), nc = nbr.contiguous(), wc = w.contiguous();
    Tensor bc = bias.defined() ? bias.contiguous() : Tensor();
    const int64_t kc = d.koff * d.cin;
    if (fwd_direct(d.cin) && d.cin % 8 == 0 && d.n_dst <= nt_max_rows()) {
        Tensor zrow = Tensor::zeros(dev, {d.cin});
        Tensor ro = row_order.defined() ? row_order.contiguous() : Tensor();
        cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_fwd_nt");
        set_kernel_args(k, xc.buffer(), as_int(xc.offset()), as_int(d.n_src), as_int(d.cin),
                        nc.buffer(), as_int(nc.offset()), as_int(d.koff), wc.buffer(),
                        as_int(wc.offset()), bc.defined() ? bc.buffer() : wc.buffer(),
                        as_int(bc.defined() ? bc.offset() : 0), as_int(bc.defined()), y.buffer(),
                        as_int(y.offset()), as_int(d.cout), as_int(d.n_dst), zrow.buffer(),
                        ro.defined() ? ro.buffer() : zrow.buffer(),
                        as_int(ro.defined() ? ro.offset() : 0), as_int(ro.defined() ? 1 : 0));
        size_t g[2] = {static_cast<size_t>((d.n_dst + kNtMr - 1) / kNtMr),
                       static_cast<size_t>((d.cout + kNtNr - 1) / kNtNr)};
        dev.launch(k, 2, g, nullptr);
        return;
    }
    if (fwd_direct(d.cin)) {
        const int64_t cpad = (d.cout + 15) / 16 * 16;
        Tensor wp = Tensor::empty(dev, {cpad * kc});  // panels, once per call
        cl_kernel kw = dev.kernel("sparse_conv", "sparse_conv_pack_w");
        set_kernel_args(kw, wc.buffer(), as_int(wc.offset()), as_int(d.cout), as_int(kc),
                        wp.buffer());
        dev.launch1d(kw, static_cast<size_t>(cpad / 16 * kc));
        Tensor zrow = Tensor::zeros(dev, {d.cin});
        Tensor ro = row_order.defined() ? row_order.contiguous() : Tensor();
        cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_fwd_direct");
        set_kernel_args(k, xc.buffer(), as_int(xc.offset()), as_int(d.n_src), as_int(d.cin),
                        nc.buffer(), as_int(nc.offset()), as_int(d.koff), wp.buffer(),
                        bc.defined() ? bc.buffer() : wp.buffer(),
                        as_int(bc.defined() ? bc.offset() : 0), as_int(bc.defined()), y.buffer(),
                        as_int(y.offset()), as_int(d.cout), as_int(d.n_dst), zrow.buffer(),
                        ro.defined() ? ro.buffer() : zrow.buffer(),
                        as_int(ro.defined() ? ro.offset() : 0), as_int(ro.defined() ? 1 : 0));
        size_t g[2] = {static_cast<size_t>(cpad / 16),
                       static_cast<size_t>((d.n_dst + kFwMr - 1) / kFwMr)};
        size_t l[2] = {1, 16};
        dev.launch(k, 2, g, l);
        return;
    }
    Tensor wk = weight_kc_cout(wc, d.cout, kc, d.cout);  // once per call
    const int64_t chunk = sparse_conv_chunk_rows(kc, d.n_dst);
    auto col = dev.pool().alloc(static_cast<size_t>(chunk * kc) * sizeof(float));
    for (int64_t r0 = 0; r0 < d.n_dst; r0 += chunk) {
        const int64_t rows = std::min(chunk, d.n_dst - r0);
        im2col_chunk(dev, xc, nc, d, r0, rows, col->mem());
        // y[r0:r0+rows] = col (rows, KC) @ wk (KC, Cout) + bias
        GemmArgs g = gemm_args(rows, d.cout, kc, gemm_rows(col->mem(), 0, kc), gemm_operand(wk),
                               gemm_operand(y.narrow(0, r0, rows)));
        set_bias(g, bc);
        gemm(dev, g);
    }
}

Tensor sparse_conv_fwd(const Tensor& x, const Tensor& nbr, const Tensor& w, const Tensor& bias,
                       const Tensor& row_order) {
    ConvDims d = check_conv("sparse_conv_fwd", x, nbr, w, bias);
    Tensor y = Tensor::empty(x.device(), {d.n_dst, d.cout});
    sparse_conv_fwd_into(x, nbr, w, bias, y, row_order);
    return y;
}

Tensor sparse_conv_bwd(const Tensor& x, const Tensor& nbr, const SparseConvCsr* csr,
                       const Tensor& w, const Tensor& dy, Tensor* dw, Tensor* db, bool want_dx,
                       float grad_beta) {
    const char* op = "sparse_conv_bwd";
    ConvDims d = check_conv(op, x, nbr, w, Tensor());
    check_dtype(op, "dy", dy, DType::F32);
    check_shape(op, "dy", dy, {d.n_dst, d.cout});
    check_same_device(op, x, dy);
    if (dw) {
        check_dtype(op, "dw", *dw, DType::F32);
        check_shape(op, "dw", *dw, w.shape());
        RPF_CHECK(dw->is_contiguous(), op, ": dw must be contiguous, got ", dw->describe());
    }
    if (db) {
        check_dtype(op, "db", *db, DType::F32);
        check_shape(op, "db", *db, {d.cout});
        RPF_CHECK(db->is_contiguous(), op, ": db must be contiguous, got ", db->describe());
    }
    if (want_dx) {
        RPF_CHECK(csr, op, ": the data gradient needs the transpose CSR of nbr");
        RPF_CHECK(csr->n_src == d.n_src && csr->n_dst == d.n_dst && csr->koff == d.koff &&
                      csr->offsets.defined() && csr->offsets.numel() == d.n_src * d.koff + 1,
                  op, ": transpose CSR (", csr->n_dst, " x ", csr->koff, " -> ", csr->n_src,
                  " sources) does not match nbr ", nbr.describe(), " and x ", x.describe());
    }
    Device& dev = x.device();
    const int64_t kc = d.koff * d.cin;
    Tensor dyc = d.n_dst > 0 ? dy.contiguous() : dy;
    Tensor dx;
    if (want_dx) dx = Tensor::empty(dev, {d.n_src, d.cin});

    if (d.n_dst == 0) {  // no rows: dx = 0, parameter grads only scaled by grad_beta
        if (want_dx && d.n_src > 0) dx.zero_();
        for (Tensor* t : {dw, db}) {
            if (!t || grad_beta == 1.0f) continue;
            if (grad_beta == 0.0f) t->zero_();
            else t->copy_from(scale(*t, grad_beta));
        }
        return dx;
    }
    Tensor xc = x.contiguous(), nc = nbr.contiguous(), wc = w.contiguous();

    if (dw && dw_via_gemm(
                  d.cin)) {  // dw (Cout, KC) = grad_beta * dw + sum over chunks of dy^T @ im2col(x)
        const int64_t chunk = sparse_conv_chunk_rows(kc, d.n_dst);
        auto col = dev.pool().alloc(static_cast<size_t>(chunk * kc) * sizeof(float));
        for (int64_t r0 = 0; r0 < d.n_dst; r0 += chunk) {
            const int64_t rows = std::min(chunk, d.n_dst - r0);
            im2col_chunk(dev, xc, nc, d, r0, rows, col->mem());
            // dw (Cout, KC) (+)= dy[r0:r0+rows]^T (Cout, rows) @ col (rows, KC)
            gemm(dev,
                 gemm_args(d.cout, kc, rows, transposed(gemm_operand(dyc.narrow(0, r0, rows))),
                           gemm_rows(col->mem(), 0, kc), gemm_rows(dw->buffer(), dw->offset(), kc),
                           r0 == 0 ? grad_beta : 1.0f));
        }
    } else if (dw) {  // direct: present neighbours only, split-N partials, fixed-order reduce
        const int64_t tiles = (d.cout + kDwMr - 1) / kDwMr * ((d.cin + 15) / 16);
        const int64_t splits = dw_splits(tiles * d.koff, d.n_dst);
        const int64_t rps = (d.n_dst + splits - 1) / splits;
        const int64_t numel = d.cout * kc;
        auto partial = dev.pool().alloc(static_cast<size_t>(splits * numel) * sizeof(float));
        cl_kernel kp = dev.kernel("sparse_conv", "sparse_conv_dw_partial");
        set_kernel_args(kp, xc.buffer(), as_int(xc.offset()), as_int(d.n_src), as_int(d.cin),
                        nc.buffer(), as_int(nc.offset()), as_int(d.koff), dyc.buffer(),
                        as_int(dyc.offset()), as_int(d.cout), as_int(d.n_dst), as_int(rps),
                        partial->mem());
        size_t g[3] = {static_cast<size_t>(tiles), static_cast<size_t>(d.koff),
                       static_cast<size_t>(splits)};
        size_t l[3] = {16, 1, 1};
        dev.launch(kp, 3, g, l);
        cl_kernel kr = dev.kernel("sparse_conv", "sparse_conv_dw_reduce");
        set_kernel_args(kr, partial->mem(), as_int(splits), as_int(numel), dw->buffer(),
                        as_int(dw->offset()), grad_beta);
        dev.launch1d(kr, static_cast<size_t>(numel));
    }
    if (db) sum_rows_into(dyc, *db, grad_beta);

    // With no pairs at all the CSR has no rows tensor; every list is empty, so any buffer
    // serves as the (unread) index argument.
    const Tensor& ridx = want_dx && csr->pairs > 0 ? csr->rows : csr ? csr->offsets : dyc;
    if (want_dx && d.n_src > 0 && !dx_via_gemm()) {  // direct, present pairs only
        const int64_t cpad = (d.cin + 15) / 16 * 16;
        Tensor wq = Tensor::empty(dev, {cpad * d.koff * d.cout});
        cl_kernel kw = dev.kernel("sparse_conv", "sparse_conv_pack_wt");
        set_kernel_args(kw, wc.buffer(), as_int(wc.offset()), as_int(d.cout), as_int(d.koff),
                        as_int(d.cin), wq.buffer());
        dev.launch1d(kw, static_cast<size_t>(cpad / 16 * d.koff * d.cout));
        Tensor zrow = Tensor::zeros(dev, {d.cout});
        cl_kernel k = dev.kernel("sparse_conv", "sparse_conv_dx_direct");
        set_kernel_args(k, dyc.buffer(), as_int(dyc.offset()), as_int(d.cout),
                        csr->offsets.buffer(), as_int(csr->offsets.offset()), ridx.buffer(),
                        as_int(ridx.offset()), as_int(d.koff), wq.buffer(), dx.buffer(),
                        as_int(dx.offset()), as_int(d.cin), as_int(d.n_src), zrow.buffer());
        size_t g[2] = {static_cast<size_t>(cpad / 16),
                       static_cast<size_t>((d.n_src + kFwMr - 1) / kFwMr)};
        size_t l[2] = {1, 16};
        dev.launch(k, 2, g, l);
    } else if (want_dx && d.n_src > 0) {  // dx[j] = sum_k W_k^T (sum_{i: nbr[i,k]=j} dy[i])
        Tensor wt = weight_k_cout_cin(wc, d.cout, d.koff, d.cin);
        const int64_t width = d.koff * d.cout;
        const int64_t chunk = sparse_conv_chunk_rows(width, d.n_src);
        auto s = dev.pool().alloc(static_cast<size_t>(chunk * width) * sizeof(float));
        cl_kernel kg = dev.kernel("sparse_conv", "sparse_conv_gather_t");
        for (int64_t r0 = 0; r0 < d.n_src; r0 += chunk) {
            const int64_t rows = std::min(chunk, d.n_src - r0);
            set_kernel_args(kg, dyc.buffer(), as_int(dyc.offset()), as_int(d.cout),
                            csr->offsets.buffer(), as_int(csr->offsets.offset()), ridx.buffer(),
                            as_int(ridx.offset()), as_int(d.koff), as_int(r0), as_int(rows),
                            s->mem(), cl_int{0});
            dev.launch1d(kg, static_cast<size_t>(rows * d.koff));
            // dx[r0:r0+rows] = S (rows, K*Cout) @ wt (K*Cout, Cin)
            gemm(dev, gemm_args(rows, d.cin, width, gemm_rows(s->mem(), 0, width), gemm_operand(wt),
                                gemm_operand(dx.narrow(0, r0, rows))));
        }
    }
    return dx;
}

}  // namespace rpf::ops
