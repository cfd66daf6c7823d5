// Plain-loop double reference of the neighbour-table sparse conv (see sparse_conv_ref.hpp).
#include "tests/ref/sparse_conv_ref.hpp"

namespace rpf::ref {

std::vector<double> sparse_conv_fwd(const std::vector<double>& x, const std::vector<int32_t>& nbr,
                                    const std::vector<double>& w, const std::vector<double>& bias,
                                    const SpConvDims& d) {
    std::vector<double> y(static_cast<size_t>(d.n_dst) * d.cout, 0.0);
    for (int i = 0; i < d.n_dst; ++i)
        for (int o = 0; o < d.cout; ++o) {
            double acc = bias.empty() ? 0.0 : bias[o];
            for (int k = 0; k < d.koff; ++k) {
                int j = nbr[static_cast<size_t>(i) * d.koff + k];
                if (j < 0) continue;
                const double* xr = &x[static_cast<size_t>(j) * d.cin];
                const double* wr = &w[(static_cast<size_t>(o) * d.koff + k) * d.cin];
                for (int c = 0; c < d.cin; ++c) acc += wr[c] * xr[c];
            }
            y[static_cast<size_t>(i) * d.cout + o] = acc;
        }
    return y;
}

void sparse_conv_bwd(const std::vector<double>& x, const std::vector<int32_t>& nbr,
                     const std::vector<double>& w, const std::vector<double>& dy,
                     const SpConvDims& d, std::vector<double>* dx, std::vector<double>* dw,
                     std::vector<double>* db) {
    if (dx) dx->assign(static_cast<size_t>(d.n_src) * d.cin, 0.0);
    if (dw) dw->assign(static_cast<size_t>(d.cout) * d.koff * d.cin, 0.0);
    if (db) db->assign(d.cout, 0.0);
    for (int i = 0; i < d.n_dst; ++i)
        for (int o = 0; o < d.cout; ++o) {
            double g = dy[static_cast<size_t>(i) * d.cout + o];
            if (db) (*db)[o] += g;
            for (int k = 0; k < d.koff; ++k) {
                int j = nbr[static_cast<size_t>(i) * d.koff + k];
                if (j < 0) continue;
                size_t wo = (static_cast<size_t>(o) * d.koff + k) * d.cin;
                size_t xo = static_cast<size_t>(j) * d.cin;
                for (int c = 0; c < d.cin; ++c) {
                    if (dx) (*dx)[xo + c] += w[wo + c] * g;
                    if (dw) (*dw)[wo + c] += g * x[xo + c];
                }
            }
        }
}

}  // namespace rpf::ref
