// Shortest-augmenting-path assignment with dual potentials: one Dijkstra-like search per row over
// reduced costs, then a dual update and an augmentation along the found path.
#include "model/eval/hungarian.hpp"

#include <limits>
#include <utility>

#include "host/error.hpp"

namespace rpf {

namespace {

// rows <= cols. Fills col4row (rows,) and returns nothing; every row gets a column.
void solve_wide(const Eigen::MatrixXd& c, std::vector<int>& col4row) {
    const int nr = int(c.rows()), nc = int(c.cols());
    const double inf = std::numeric_limits<double>::infinity();
    std::vector<double> u(nr, 0.0), v(nc, 0.0), dist(nc);
    std::vector<int> row4col(nc, -1), path(nc, -1), remaining(nc);
    std::vector<char> in_rows(nr), in_cols(nc);
    col4row.assign(nr, -1);

    for (int cur = 0; cur < nr; ++cur) {
        std::fill(dist.begin(), dist.end(), inf);
        std::fill(in_rows.begin(), in_rows.end(), 0);
        std::fill(in_cols.begin(), in_cols.end(), 0);
        // Columns still to scan, in reverse order (as scipy keeps them), removed by swap-with-last.
        for (int k = 0; k < nc; ++k) remaining[k] = nc - 1 - k;
        int n_remaining = nc;
        double min_val = 0;
        int i = cur, sink = -1;
        while (sink < 0) {
            in_rows[i] = 1;
            int best = -1;
            double lowest = inf;
            for (int k = 0; k < n_remaining; ++k) {
                const int j = remaining[k];
                const double r = min_val + c(i, j) - u[i] - v[j];
                if (r < dist[j]) {
                    path[j] = i;
                    dist[j] = r;
                }
                // Among equally close columns prefer a free one: it ends the path at once.
                if (dist[j] < lowest || (dist[j] == lowest && row4col[j] < 0)) {
                    lowest = dist[j];
                    best = k;
                }
            }
            min_val = lowest;
            RPF_CHECK(min_val < inf && best >= 0, "linear_sum_assignment: infeasible cost matrix");
            const int j = remaining[best];
            if (row4col[j] < 0) sink = j;
            else i = row4col[j];
            in_cols[j] = 1;
            remaining[best] = remaining[--n_remaining];
        }
        // Dual update keeps reduced costs >= 0 and zero along the matching.
        u[cur] += min_val;
        for (int r = 0; r < nr; ++r)
            if (in_rows[r] && r != cur) u[r] += min_val - dist[col4row[r]];
        for (int j = 0; j < nc; ++j)
            if (in_cols[j]) v[j] -= min_val - dist[j];
        // Augment: flip the matching along the path from the sink back to `cur`.
        for (int j = sink;;) {
            const int r = path[j];
            row4col[j] = r;
            std::swap(col4row[r], j);
            if (r == cur) break;
        }
    }
}

}  // namespace

Assignment linear_sum_assignment(const Eigen::MatrixXd& cost) {
    RPF_CHECK(cost.allFinite(), "linear_sum_assignment: the cost matrix has a non-finite entry");
    Assignment out;
    const int nr = int(cost.rows()), nc = int(cost.cols());
    out.col_for_row.assign(nr, -1);
    if (nr == 0 || nc == 0) return out;
    if (nr <= nc) {
        solve_wide(cost, out.col_for_row);
    } else {
        std::vector<int> row4col;
        solve_wide(cost.transpose(), row4col);
        for (int j = 0; j < nc; ++j) out.col_for_row[row4col[j]] = j;
    }
    for (int i = 0; i < nr; ++i)
        if (out.col_for_row[i] >= 0) out.cost += cost(i, out.col_for_row[i]);
    return out;
}

}  // namespace rpf
