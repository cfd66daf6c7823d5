// Plain-loop references for tests/ref/gather_scatter.hpp.
// Sums run in ascending source order; ties in max keep the first row in segment order.
#include "tests/ref/gather_scatter.hpp"

namespace rpf::ref {

Vec gather_rows(const Vec& src, int n, int c, const Idx& idx) {
    Vec out(idx.size() * size_t(c), 0.0);
    for (size_t r = 0; r < idx.size(); ++r)
        if (idx[r] >= 0 && idx[r] < n)
            for (int j = 0; j < c; ++j) out[r * c + j] = src[size_t(idx[r]) * c + j];
    return out;
}

Vec scatter_add_rows(const Vec& src, int c, const Idx& idx, int n_out) {
    Vec out(size_t(n_out) * c, 0.0);
    for (size_t m = 0; m < idx.size(); ++m)
        for (int j = 0; j < c; ++j) out[size_t(idx[m]) * c + j] += src[m * c + j];
    return out;
}

Vec segment_reduce(const Vec& x, int n, int c, const Idx& offsets, const Idx& perm, int mode,
                   Idx* argmax) {
    int nseg = int(offsets.size()) - 1;
    Vec out(size_t(nseg) * c, 0.0);
    if (argmax) argmax->assign(size_t(nseg) * c, -1);
    for (int s = 0; s < nseg; ++s)
        for (int j = 0; j < c; ++j) {
            double acc = 0;
            int arg = -1, len = offsets[s + 1] - offsets[s];
            for (int p = offsets[s]; p < offsets[s + 1]; ++p) {
                int row = perm.empty() ? p : perm[p];
                double v = x[size_t(row) * c + j];
                if (mode == 2) {
                    if (arg < 0 || v > acc) acc = v, arg = row;
                } else {
                    acc += v;
                }
            }
            (void)n;
            if (mode == 1 && len > 0) acc /= len;
            out[size_t(s) * c + j] = acc;
            if (argmax) (*argmax)[size_t(s) * c + j] = arg;
        }
    return out;
}

Vec segment_reduce_bwd(const Vec& dy, int c, const Idx& offsets, const Idx& perm, int mode,
                       const Idx& argmax, int n_rows) {
    Vec dx(size_t(n_rows) * c, 0.0);
    int nseg = int(offsets.size()) - 1;
    for (int s = 0; s < nseg; ++s) {
        int len = offsets[s + 1] - offsets[s];
        for (int p = offsets[s]; p < offsets[s + 1]; ++p) {
            int row = perm.empty() ? p : perm[p];
            for (int j = 0; j < c; ++j) {
                double g = dy[size_t(s) * c + j];
                double v = mode == 0   ? g
                           : mode == 1 ? g / len
                                       : (argmax[size_t(s) * c + j] == row ? g : 0.0);
                dx[size_t(row) * c + j] += v;
            }
        }
    }
    return dx;
}

}  // namespace rpf::ref
