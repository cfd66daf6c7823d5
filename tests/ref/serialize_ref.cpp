// Plain C++ references of the PTv3 serialization (see serialize_ref.hpp). Written for clarity:
// bit arrays and loops mirroring the official Python, no shared code with the device path.
#include "tests/ref/serialize_ref.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <stdexcept>
#include <tuple>

namespace rpf::ref {

int bit_length(uint64_t v) {
    int b = 0;
    for (; v; v >>= 1) ++b;
    return b;
}

RefGrid grid_coords(const std::vector<float>& coord, float grid_size) {
    const size_t n = coord.size() / 3;
    float mn[3] = {coord[0], coord[1], coord[2]};
    for (size_t p = 0; p < n; ++p)
        for (int a = 0; a < 3; ++a) mn[a] = std::min(mn[a], coord[3 * p + a]);
    RefGrid g;
    g.grid.resize(3 * n);
    for (size_t p = 0; p < n; ++p)
        for (int a = 0; a < 3; ++a) {
            volatile float diff = coord[3 * p + a] - mn[a];  // fp32 subtraction
            volatile float q = diff / grid_size;             // fp32 true division
            g.grid[3 * p + a] = static_cast<int32_t>(std::trunc(q));
            g.max_g = std::max(g.max_g, g.grid[3 * p + a]);
        }
    g.depth = bit_length(static_cast<uint64_t>(g.max_g));
    return g;
}

uint64_t morton_code(uint32_t x, uint32_t y, uint32_t z, int depth) {
    uint64_t key = 0;
    for (int i = 0; i < depth; ++i) {
        key |= uint64_t((x >> i) & 1) << (3 * i + 2);
        key |= uint64_t((y >> i) & 1) << (3 * i + 1);
        key |= uint64_t((z >> i) & 1) << (3 * i);
    }
    return key;
}

// hilbert.py's encode for 3 dims and nb bits: gray[dim][bit] with bit 0 the most significant.
uint64_t hilbert_code(uint32_t x, uint32_t y, uint32_t z, int nb) {
    if (nb == 0) return 0;
    std::vector<std::vector<int>> gray(3, std::vector<int>(nb));
    const uint32_t loc[3] = {x, y, z};
    for (int d = 0; d < 3; ++d)
        for (int b = 0; b < nb; ++b) gray[d][b] = (loc[d] >> (nb - 1 - b)) & 1;
    for (int bit = 0; bit < nb; ++bit) {
        for (int dim = 0; dim < 3; ++dim) {
            const int mask = gray[dim][bit];
            for (int j = bit + 1; j < nb; ++j) gray[0][j] ^= mask;
            for (int j = bit + 1; j < nb; ++j) {
                const int to_flip = (!mask) & (gray[0][j] ^ gray[dim][j]);
                gray[dim][j] ^= to_flip;
                gray[0][j] ^= to_flip;
            }
        }
    }
    // flatten: bit-major, dims 0, 1, 2 within a bit (most significant first)
    std::vector<int> flat;
    for (int b = 0; b < nb; ++b)
        for (int d = 0; d < 3; ++d) flat.push_back(gray[d][b]);
    // gray2binary: bit i = xor of the bits at and before i (more significant)
    int acc = 0;
    for (auto& v : flat) acc ^= v, v = acc;
    uint64_t h = 0;
    for (int v : flat) h = h << 1 | uint64_t(v);
    return h;
}

I64 encode(const I32& grid, const I32& object, int depth, int kind) {
    const size_t n = object.size();
    I64 out(n);
    for (size_t p = 0; p < n; ++p) {
        uint32_t x = grid[3 * p], y = grid[3 * p + 1], z = grid[3 * p + 2];
        if (kind == 1 || kind == 3) std::swap(x, y);
        uint64_t c = kind >= 2 ? hilbert_code(x, y, z, depth) : morton_code(x, y, z, depth);
        out[p] = static_cast<int64_t>((uint64_t(object[p]) << (3 * depth)) | c);
    }
    return out;
}

I32 stable_argsort(const I64& keys) {
    I32 idx(keys.size());
    std::iota(idx.begin(), idx.end(), 0);
    std::stable_sort(idx.begin(), idx.end(), [&](int a, int b) { return keys[a] < keys[b]; });
    return idx;
}

I32 inverse_of(const I32& order) {
    I32 inv(order.size());
    for (size_t j = 0; j < order.size(); ++j) inv[order[j]] = static_cast<int32_t>(j);
    return inv;
}

RefPatches padding_and_inverse(const I64& bincount, int K) {
    const size_t b = bincount.size();
    I64 bincount_pad(b), off(b + 1, 0), off_pad(b + 1, 0);
    for (size_t i = 0; i < b; ++i) {
        int64_t padded = (bincount[i] + K - 1) / K * K;
        bincount_pad[i] = bincount[i] > K ? padded : bincount[i];
        off[i + 1] = off[i] + bincount[i];
        off_pad[i + 1] = off_pad[i] + bincount_pad[i];
    }
    RefPatches r;
    r.pad.resize(off_pad[b]);
    r.unpad.resize(off[b]);
    std::iota(r.pad.begin(), r.pad.end(), 0);
    std::iota(r.unpad.begin(), r.unpad.end(), 0);
    for (size_t i = 0; i < b; ++i) {
        for (int64_t j = off[i]; j < off[i + 1]; ++j) r.unpad[j] += off_pad[i] - off[i];
        if (bincount[i] != bincount_pad[i]) {
            const int64_t rem = bincount[i] % K;
            const int64_t dst = off_pad[i + 1] - K + rem, src = off_pad[i + 1] - 2 * K + rem;
            const int64_t len = off_pad[i + 1] - dst;
            I32 tmp(r.pad.begin() + src, r.pad.begin() + src + len);  // slice copy
            std::copy(tmp.begin(), tmp.end(), r.pad.begin() + dst);
        }
        for (int64_t p = off_pad[i]; p < off_pad[i + 1]; ++p) r.pad[p] -= off_pad[i] - off[i];
        for (int64_t p = off_pad[i]; p < off_pad[i + 1]; p += K) r.cu.push_back(int32_t(p));
    }
    r.cu.push_back(int32_t(off_pad[b]));
    return r;
}

I32 neighbour_table(const I32& grid, const I32& object, int depth, int kernel) {
    const size_t n = object.size();
    std::map<std::tuple<int, int, int, int>, int> first;  // (object, x, y, z) -> smallest index
    for (size_t p = 0; p < n; ++p)
        first.emplace(std::make_tuple(object[p], grid[3 * p], grid[3 * p + 1], grid[3 * p + 2]),
                      int(p));
    const int k3 = kernel * kernel * kernel, r = kernel / 2, lim = 1 << depth;
    I32 out(n * k3, -1);
    for (size_t p = 0; p < n; ++p)
        for (int a = 0; a < kernel; ++a)
            for (int b = 0; b < kernel; ++b)
                for (int c = 0; c < kernel; ++c) {
                    const int k = kernel * kernel * a + kernel * b + c;
                    if (a == r && b == r && c == r) {
                        out[p * k3 + k] = int(p);
                        continue;
                    }
                    int x = grid[3 * p] + a - r, y = grid[3 * p + 1] + b - r,
                        z = grid[3 * p + 2] + c - r;
                    if (x < 0 || y < 0 || z < 0 || x >= lim || y >= lim || z >= lim) continue;
                    auto it = first.find(std::make_tuple(object[p], x, y, z));
                    if (it != first.end()) out[p * k3 + k] = it->second;
                }
    return out;
}

RefPool pool(const I64& code, int rows, int64_t n, int shift, const I32& perm) {
    RefPool r;
    // unique(code[0] >> 3s, sorted=True, return_inverse, return_counts)
    std::map<int64_t, int> ids;
    for (int64_t p = 0; p < n; ++p) ids.emplace(code[p] >> (3 * shift), 0);
    int next = 0;
    for (auto& kv : ids) kv.second = next++;
    r.m = next;
    r.cluster.resize(n);
    r.counts.assign(r.m, 0);
    for (int64_t p = 0; p < n; ++p) {
        r.cluster[p] = ids[code[p] >> (3 * shift)];
        r.counts[r.cluster[p]]++;
    }
    // indices = argsort(cluster); idx_ptr = [0, cumsum(counts)]; head = indices[idx_ptr[:-1]]
    I64 cl64(r.cluster.begin(), r.cluster.end());
    I32 indices = stable_argsort(cl64);
    r.idx_ptr.assign(r.m + 1, 0);
    for (int64_t m = 0; m < r.m; ++m) r.idx_ptr[m + 1] = r.idx_ptr[m] + r.counts[m];
    I32 head(r.m);
    for (int64_t m = 0; m < r.m; ++m) head[m] = indices[r.idx_ptr[m]];
    // code = code[:, head] >> 3s; order = argsort(code); inverse; then code = code[perm] ...
    I64 coarse(rows * r.m);
    for (int k = 0; k < rows; ++k)
        for (int64_t m = 0; m < r.m; ++m)
            coarse[k * r.m + m] = code[k * n + head[m]] >> (3 * shift);
    r.code.resize(rows * r.m);
    r.order.resize(rows * r.m);
    r.inverse.resize(rows * r.m);
    for (int k = 0; k < rows; ++k) {
        const int src = perm[k];
        I64 row(coarse.begin() + src * r.m, coarse.begin() + (src + 1) * r.m);
        I32 ord = stable_argsort(row), inv = inverse_of(ord);
        std::copy(row.begin(), row.end(), r.code.begin() + k * r.m);
        std::copy(ord.begin(), ord.end(), r.order.begin() + k * r.m);
        std::copy(inv.begin(), inv.end(), r.inverse.begin() + k * r.m);
    }
    return r;
}

}  // namespace rpf::ref
