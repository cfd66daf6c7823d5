// Host side of the PTv3 serialization ops (cl_kernels/serialize.cl): argument validation,
// chunking of the radix sort and scans (per device kind), small read-backs where the host
// needs a count (depth, cluster count, object counts), and the host prefix sums of §3.1.
#include "host/ops/serialize.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "host/ops/detail.hpp"

namespace rpf::ops {

namespace {

constexpr const char* kFamily = "serialize";
// Correctly rounded fp32 division, so grid coordinates match PyTorch's true division.
constexpr const char* kOptions = "-cl-fp32-correctly-rounded-divide-sqrt";

cl_kernel kern(Device& dev, const char* name) { return dev.kernel(kFamily, name, kOptions); }

int bit_length(uint64_t v) {
    int b = 0;
    while (v) ++b, v >>= 1;
    return b;
}

// Chunks of one row for the one-work-item-per-chunk kernels: a few per core on CPUs (each
// work-group is one work-item), many small ones on GPUs.
struct Chunks {
    int64_t count = 1, size = 1;
    size_t local = 1;
};
Chunks chunks_for(const Device& dev, int64_t n) {
    Chunks c;
    int64_t cu = std::max<uint32_t>(1, dev.info().compute_units);
    int64_t min_chunk = dev.info().is_gpu ? 256 : 2048;
    int64_t max_count = dev.info().is_gpu ? 1024 : 4 * cu;
    c.count = std::clamp<int64_t>((n + min_chunk - 1) / min_chunk, 1, max_count);
    c.size = std::max<int64_t>(1, (n + c.count - 1) / c.count);
    c.count = std::max<int64_t>(1, (n + c.size - 1) / c.size);
    c.local = dev.info().is_gpu ? 64 : 1;
    return c;
}

void launch2d(Device& dev, cl_kernel k, size_t g0, size_t g1, size_t l0) {
    size_t global[2] = {g0, g1}, local[2] = {l0, 1};
    dev.launch(k, 2, global, l0 ? local : nullptr);
}

void check_i32_vector(const char* op, const char* arg, const Tensor& t, int64_t n) {
    check_dtype(op, arg, t, DType::I32);
    RPF_CHECK(t.ndim() == 1 && (n < 0 || t.size(0) == n), op, ": ", arg, " must be (",
              n < 0 ? std::string("N") : std::to_string(n), ") i32, got ", t.describe());
}

void check_grid(const char* op, const Tensor& grid) {
    check_dtype(op, "grid", grid, DType::I32);
    RPF_CHECK(grid.ndim() == 2 && grid.size(1) == 3, op, ": grid must be (N, 3) i32, got ",
              grid.describe());
}

std::vector<int> kinds_of(const std::vector<CurveOrder>& rows) {
    std::vector<int> k;
    for (CurveOrder o : rows) k.push_back(static_cast<int>(o));
    return k;
}

}  // namespace

// ---------------------------------------------------------------- names

CurveOrder curve_order_from_name(const std::string& name) {
    if (name == "z") return CurveOrder::kZ;
    if (name == "z-trans") return CurveOrder::kZTrans;
    if (name == "hilbert") return CurveOrder::kHilbert;
    if (name == "hilbert-trans") return CurveOrder::kHilbertTrans;
    throw Error("unknown serialization order '" + name +
                "' (expected z, z-trans, hilbert or hilbert-trans)");
}

const char* curve_order_name(CurveOrder o) {
    switch (o) {
        case CurveOrder::kZ: return "z";
        case CurveOrder::kZTrans: return "z-trans";
        case CurveOrder::kHilbert: return "hilbert";
        case CurveOrder::kHilbertTrans: return "hilbert-trans";
    }
    return "?";
}

std::vector<CurveOrder> default_curve_orders() {
    return {CurveOrder::kZ, CurveOrder::kZTrans, CurveOrder::kHilbert, CurveOrder::kHilbertTrans};
}

int Serialization::row_of(CurveOrder o) const {
    for (size_t k = 0; k < rows.size(); ++k)
        if (rows[k] == o) return static_cast<int>(k);
    return -1;
}

// ---------------------------------------------------------------- grid coordinates

GridCoords grid_coords(const Tensor& coord, float grid_size) {
    const char* op = "grid_coords";
    check_dtype(op, "coord", coord, DType::F32);
    RPF_CHECK(coord.ndim() == 2 && coord.size(1) == 3, op, ": coord must be (N, 3) f32, got ",
              coord.describe());
    RPF_CHECK(coord.size(0) > 0, op, ": no points (N == 0)");
    RPF_CHECK(std::isfinite(grid_size) && grid_size > 0, op,
              ": grid_size must be a positive finite number, got ", grid_size);
    RPF_CHECK(coord.size(0) < (int64_t(1) << 31) / 3, op, ": too many points ", coord.size(0));
    Device& dev = coord.device();
    Tensor c = coord.contiguous();
    const int64_t n = c.size(0);
    Chunks ch = chunks_for(dev, n);
    Tensor part = Tensor::empty(dev, {ch.count, 7});
    Tensor stats = Tensor::empty(dev, {8});
    cl_kernel k1 = kern(dev, "grid_minmax_partial");
    set_kernel_args(k1, c.buffer(), as_int(c.offset()), as_int(n), as_int(ch.size), part.buffer());
    dev.launch1d(k1, static_cast<size_t>(ch.count), 1);
    cl_kernel k2 = kern(dev, "grid_minmax_final");
    set_kernel_args(k2, part.buffer(), as_int(ch.count), grid_size, stats.buffer());
    dev.launch1d(k2, 1, 1);
    std::vector<float> s = stats.to_host();
    RPF_CHECK(s[7] == 0.0f, op, ": coord ", coord.describe(), " holds a non-finite value");
    GridCoords g;
    for (int a = 0; a < 3; ++a) g.min[a] = s[a];
    const float top = s[6];  // max over axes of (max - min) / grid_size, before trunc
    const float limit = float(1 << kMaxSerializeDepth);
    if (!(top < limit)) {
        float ext = 0;
        for (int a = 0; a < 3; ++a) ext = std::max(ext, s[3 + a] - s[a]);
        RPF_CHECK(false, op, ": the points span ", ext, " along one axis, which is ", top,
                  " cells of grid size ", grid_size, "; the serialization supports at most ",
                  kMaxSerializeDepth, " bits per axis (", int64_t(1) << kMaxSerializeDepth,
                  " cells)");
    }
    g.max_g = static_cast<int>(std::trunc(top));
    g.depth = bit_length(static_cast<uint64_t>(g.max_g));
    g.grid = Tensor::empty(dev, {n, 3}, DType::I32);
    cl_kernel k3 = kern(dev, "grid_from_coord");
    set_kernel_args(k3, c.buffer(), as_int(c.offset()), as_int(n), stats.buffer(), grid_size,
                    g.grid.buffer());
    dev.launch1d(k3, static_cast<size_t>(3 * n));
    return g;
}

// ---------------------------------------------------------------- curve codes

Tensor encode_curves(const Tensor& grid, const Tensor& object, int depth,
                     const std::vector<CurveOrder>& rows) {
    const char* op = "encode_curve";
    check_grid(op, grid);
    check_i32_vector(op, "object", object, grid.size(0));
    RPF_CHECK(depth >= 0 && depth <= kMaxSerializeDepth, op, ": depth ", depth, " is outside [0, ",
              kMaxSerializeDepth, "]");
    RPF_CHECK(!rows.empty(), op, ": no order rows");
    Device& dev = grid.device();
    const int64_t n = grid.size(0), r = static_cast<int64_t>(rows.size());
    Tensor out = Tensor::empty(dev, {r, n}, DType::I64);
    if (n == 0) return out;
    RPF_CHECK(n * r < (int64_t(1) << 31), op, ": too many codes ", n * r);
    Tensor gc = grid.contiguous(), oc = object.contiguous();
    Tensor kinds = Tensor::from_host_i32(dev, {r}, kinds_of(rows));
    cl_kernel k = kern(dev, "encode_curve_rows");
    set_kernel_args(k, gc.buffer(), as_int(gc.offset()), oc.buffer(), as_int(oc.offset()),
                    as_int(n), as_int(depth), kinds.buffer(), as_int(r), out.buffer());
    launch2d(dev, k, static_cast<size_t>(n), static_cast<size_t>(r), 0);
    return out;
}

Tensor encode_curve(const Tensor& grid, const Tensor& object, int depth, CurveOrder o) {
    return encode_curves(grid, object, depth, {o}).view({grid.size(0)});
}

// ---------------------------------------------------------------- radix sort

SortResult radix_sort_rows(const Tensor& keys, int significant_bits) {
    const char* op = "radix_sort";
    check_dtype(op, "keys", keys, DType::I64);
    RPF_CHECK(keys.ndim() == 2, op, ": keys must be (R, N) i64, got ", keys.describe());
    RPF_CHECK(significant_bits >= 0 && significant_bits <= 63, op, ": significant_bits ",
              significant_bits, " is outside [0, 63]");
    Device& dev = keys.device();
    const int64_t rows = keys.size(0), n = keys.size(1);
    RPF_CHECK(rows * n < (int64_t(1) << 31), op, ": too many keys ", keys.describe());
    SortResult res;
    res.keys = Tensor::empty(dev, {rows, n}, DType::I64);
    res.order = Tensor::empty(dev, {rows, n}, DType::I32);
    if (rows == 0 || n == 0) {
        res.inverse = Tensor::empty(dev, {rows, n}, DType::I32);
        return res;
    }
    Tensor kc = keys.contiguous();
    // Keys outside [0, 2^bits) (negative ones included) set the flag during the first pass.
    const uint64_t bad_mask = ~((uint64_t(1) << significant_bits) - 1);
    Tensor bad = Tensor::zeros(dev, {1}, DType::I32);
    const int passes = (significant_bits + 7) / 8;
    if (passes == 0) {
        cl_kernel k = kern(dev, "radix_identity");
        set_kernel_args(k, kc.buffer(), as_int(kc.offset()), as_int(rows * n), as_int(n),
                        res.keys.buffer(), res.order.buffer());
        dev.launch1d(k, static_cast<size_t>(rows * n));
        // every key must be 0: one histogram pass flags the others
        Chunks ch = chunks_for(dev, n);
        Tensor counts = Tensor::empty(dev, {rows, 256, ch.count}, DType::I32);
        cl_kernel kh = kern(dev, "radix_hist");
        set_kernel_args(kh, kc.buffer(), as_int(kc.offset()), as_int(n), as_int(ch.count),
                        as_int(ch.size), as_int(0), static_cast<cl_ulong>(bad_mask),
                        counts.buffer(), bad.buffer());
        launch2d(dev, kh, static_cast<size_t>(ch.count), static_cast<size_t>(rows), ch.local);
    } else {
        Chunks ch = chunks_for(dev, n);
        Tensor counts = Tensor::empty(dev, {rows, 256, ch.count}, DType::I32);
        Tensor totals = Tensor::empty(dev, {rows, 256}, DType::I32);
        // ping-pong buffers; the last pass lands in res
        Tensor kbuf[2], ibuf[2];
        kbuf[passes % 2] = res.keys, ibuf[passes % 2] = res.order;
        kbuf[(passes + 1) % 2] = Tensor::empty(dev, {rows, n}, DType::I64);
        ibuf[(passes + 1) % 2] = Tensor::empty(dev, {rows, n}, DType::I32);
        cl_kernel kh = kern(dev, "radix_hist"), ks1 = kern(dev, "radix_scan_chunks"),
                  ks2 = kern(dev, "radix_scan_digits"), kx = kern(dev, "radix_scatter");
        for (int p = 0; p < passes; ++p) {
            const Tensor& kin = p == 0 ? kc : kbuf[p % 2];
            const Tensor& iin = p == 0 ? kc : ibuf[p % 2];  // unused in pass 0
            const int shift = 8 * p;
            set_kernel_args(kh, kin.buffer(), as_int(kin.offset()), as_int(n), as_int(ch.count),
                            as_int(ch.size), as_int(shift),
                            static_cast<cl_ulong>(p == 0 ? bad_mask : 0), counts.buffer(),
                            bad.buffer());
            launch2d(dev, kh, static_cast<size_t>(ch.count), static_cast<size_t>(rows), ch.local);
            set_kernel_args(ks1, counts.buffer(), as_int(ch.count), totals.buffer(), as_int(rows));
            launch2d(dev, ks1, 256, static_cast<size_t>(rows), 0);
            set_kernel_args(ks2, totals.buffer(), as_int(rows));
            dev.launch1d(ks2, static_cast<size_t>(rows));
            const Tensor& kout = kbuf[(p + 1) % 2];
            const Tensor& iout = ibuf[(p + 1) % 2];
            set_kernel_args(kx, kin.buffer(), as_int(kin.offset()), iin.buffer(),
                            static_cast<cl_int>(p > 0), as_int(n), as_int(ch.count),
                            as_int(ch.size), as_int(shift), counts.buffer(), totals.buffer(),
                            kout.buffer(), iout.buffer());
            launch2d(dev, kx, static_cast<size_t>(ch.count), static_cast<size_t>(rows), ch.local);
        }
    }
    res.inverse = inverse_permutation(res.order);
    int32_t flag = 0;
    dev.read(bad.buffer(), 0, sizeof flag, &flag);
    RPF_CHECK(flag == 0, op, ": a key of ", keys.describe(), " is negative or needs more than ",
              significant_bits, " significant bits");
    return res;
}

SortResult radix_sort_stable(const Tensor& keys, int significant_bits) {
    check_dtype("radix_sort", "keys", keys, DType::I64);
    RPF_CHECK(keys.ndim() == 1, "radix_sort: keys must be (N) i64, got ", keys.describe());
    const int64_t n = keys.size(0);
    Tensor k2 = keys.contiguous();
    SortResult r =
        radix_sort_rows(n == 0 ? Tensor::empty(keys.device(), {1, 0}, DType::I64) : k2.view({1, n}),
                        significant_bits);
    r.keys = r.keys.view({n});
    r.order = r.order.view({n});
    r.inverse = r.inverse.view({n});
    return r;
}

Tensor inverse_permutation(const Tensor& order) {
    const char* op = "inverse_permutation";
    check_dtype(op, "order", order, DType::I32);
    RPF_CHECK(order.ndim() == 1 || order.ndim() == 2, op, ": order must be (N) or (R, N), got ",
              order.describe());
    Device& dev = order.device();
    Tensor out = Tensor::empty(dev, order.shape(), DType::I32);
    const int64_t total = order.numel(), n = order.size(-1);
    if (total == 0) return out;
    Tensor oc = order.contiguous();
    cl_kernel k = kern(dev, "inverse_perm");
    set_kernel_args(k, oc.buffer(), as_int(oc.offset()), as_int(n), as_int(total), out.buffer());
    dev.launch1d(k, static_cast<size_t>(total));
    return out;
}

// ---------------------------------------------------------------- serialize

namespace {
// Counts per object of a non-decreasing object index; throws naming the first violation.
std::vector<int64_t> object_counts_of(const char* op, const std::vector<int32_t>& obj) {
    std::vector<int64_t> counts;
    for (size_t i = 0; i < obj.size(); ++i) {
        RPF_CHECK(obj[i] >= 0 && obj[i] < (1 << 24), op, ": object index ", obj[i], " at point ", i,
                  " is outside [0, 2^24)");
        RPF_CHECK(i == 0 || obj[i] >= obj[i - 1], op, ": object index decreases at point ", i, " (",
                  obj[i - 1], " then ", obj[i],
                  "); the points of each object must be contiguous, objects in increasing order");
        if (static_cast<size_t>(obj[i]) >= counts.size()) counts.resize(obj[i] + 1, 0);
        counts[obj[i]]++;
    }
    return counts;
}
}  // namespace

Serialization serialize(const GridCoords& g, const Tensor& object,
                        const std::vector<CurveOrder>& orders, const std::vector<int>& perm) {
    const char* op = "serialize";
    RPF_CHECK(g.grid.defined(), op, ": grid coordinates are undefined");
    check_grid(op, g.grid);
    const int64_t n = g.grid.size(0);
    RPF_CHECK(n > 0, op, ": no points (N == 0)");
    check_i32_vector(op, "object", object, n);
    RPF_CHECK(g.depth >= 0 && g.depth <= kMaxSerializeDepth, op, ": depth ", g.depth,
              " is outside [0, ", kMaxSerializeDepth, "]");
    RPF_CHECK(!orders.empty() && perm.size() == orders.size(), op, ": perm has ", perm.size(),
              " entries for ", orders.size(), " orders");
    std::vector<bool> seen(orders.size(), false);
    for (int p : perm) {
        RPF_CHECK(p >= 0 && p < static_cast<int>(orders.size()) && !seen[p], op,
                  ": perm is not a permutation of [0, ", orders.size(), ")");
        seen[p] = true;
    }
    Serialization s;
    for (int p : perm) s.rows.push_back(orders[p]);
    s.depth = g.depth;
    s.object_counts = object_counts_of(op, object.to_host_i32());
    s.num_objects = static_cast<int64_t>(s.object_counts.size());
    const int obj_bits = bit_length(static_cast<uint64_t>(s.num_objects - 1));
    const int bits = 3 * g.depth + obj_bits;
    RPF_CHECK(bits <= 63, op, ": ", s.num_objects, " objects at depth ", g.depth, " need ", bits,
              " code bits (at most 63)");
    s.code = encode_curves(g.grid, object, g.depth, s.rows);
    SortResult r = radix_sort_rows(s.code, bits);
    s.sorted_code = r.keys;
    s.order = r.order;
    s.inverse = r.inverse;
    return s;
}

// ---------------------------------------------------------------- patch layout

PatchLayout patch_layout(Device& dev, const std::vector<int64_t>& object_counts, int patch_size) {
    const char* op = "patch_layout";
    RPF_CHECK(patch_size > 0, op, ": patch size must be positive, got ", patch_size);
    RPF_CHECK(!object_counts.empty(), op, ": no objects");
    const int64_t K = patch_size;
    std::vector<int32_t> off{0}, poff{0}, cu;
    for (size_t i = 0; i < object_counts.size(); ++i) {
        const int64_t ni = object_counts[i];
        RPF_CHECK(ni >= 0, op, ": object ", i, " has a negative point count ", ni);
        const int64_t np = ni <= K ? ni : (ni + K - 1) / K * K;
        RPF_CHECK(poff.back() + np < (int64_t(1) << 31), op, ": padded size overflows int32");
        for (int64_t t = 0; t * K < np; ++t)
            cu.push_back(static_cast<int32_t>(poff.back() + t * K));
        off.push_back(static_cast<int32_t>(off.back() + ni));
        poff.push_back(static_cast<int32_t>(poff.back() + np));
    }
    cu.push_back(poff.back());
    const int64_t n = off.back(), npad = poff.back();
    RPF_CHECK(n > 0, op, ": the objects hold no points");
    PatchLayout pl;
    pl.padded = npad;
    pl.cu = attention_segments(dev, cu);
    const int64_t nobj = static_cast<int64_t>(object_counts.size());
    Tensor to = Tensor::from_host_i32(dev, {nobj + 1}, off);
    Tensor tp = Tensor::from_host_i32(dev, {nobj + 1}, poff);
    pl.pad = Tensor::empty(dev, {npad}, DType::I32);
    pl.unpad = Tensor::empty(dev, {n}, DType::I32);
    cl_kernel kp = kern(dev, "patch_pad");
    set_kernel_args(kp, to.buffer(), tp.buffer(), as_int(nobj), as_int(K), as_int(npad),
                    pl.pad.buffer());
    dev.launch1d(kp, static_cast<size_t>(npad));
    cl_kernel ku = kern(dev, "patch_unpad");
    set_kernel_args(ku, to.buffer(), tp.buffer(), as_int(nobj), as_int(n), pl.unpad.buffer());
    dev.launch1d(ku, static_cast<size_t>(n));
    return pl;
}

Tensor compose_index(const Tensor& outer, const Tensor& inner) {
    const char* op = "compose_index";
    check_i32_vector(op, "outer", outer, -1);
    check_i32_vector(op, "inner", inner, -1);
    Device& dev = inner.device();
    const int64_t n = inner.size(0);
    Tensor out = Tensor::empty(dev, {n}, DType::I32);
    if (n == 0) return out;
    Tensor ic = inner.contiguous();
    if (outer.size(0) == 0) {  // every index is out of range
        std::vector<int32_t> neg(static_cast<size_t>(n), -1);
        return Tensor::from_host_i32(dev, {n}, neg);
    }
    Tensor oc = outer.contiguous();
    cl_kernel k = kern(dev, "compose_index");
    set_kernel_args(k, oc.buffer(), as_int(oc.offset()), as_int(outer.size(0)), ic.buffer(),
                    as_int(ic.offset()), as_int(n), out.buffer());
    dev.launch1d(k, static_cast<size_t>(n));
    return out;
}

// ---------------------------------------------------------------- neighbour table

Tensor neighbour_table(const Serialization& s, const Tensor& grid, const Tensor& object,
                       int kernel) {
    const char* op = "neighbour_table";
    RPF_CHECK(kernel == 3 || kernel == 5, op, ": kernel must be 3 or 5, got ", kernel);
    check_grid(op, grid);
    const int64_t n = grid.size(0);
    check_i32_vector(op, "object", object, n);
    RPF_CHECK(s.order.defined() && s.sorted_code.defined() && s.points() == n, op,
              ": the serialization (", s.points(), " points) does not match grid ",
              grid.describe());
    const int zr = s.row_of(CurveOrder::kZ);
    RPF_CHECK(zr >= 0, op, ": the serialization has no \"z\" row");
    const int64_t k3 = int64_t(kernel) * kernel * kernel;
    RPF_CHECK(n * k3 < (int64_t(1) << 31), op, ": table too large for ", n, " points");
    Device& dev = grid.device();
    Tensor out = Tensor::empty(dev, {n, k3}, DType::I32);
    if (n == 0) return out;
    std::vector<int32_t> off{0};
    for (int64_t c : s.object_counts) off.push_back(static_cast<int32_t>(off.back() + c));
    RPF_CHECK(off.back() == n, op, ": object counts (", off.back(), " points) do not match ", n,
              " points");
    Tensor toff = Tensor::from_host_i32(dev, {static_cast<int64_t>(off.size())}, off);
    Tensor gc = grid.contiguous(), oc = object.contiguous();
    Tensor sc = s.sorted_code.select(0, zr), zo = s.order.select(0, zr);
    cl_kernel k = kern(dev, kernel == 3 ? "neighbour_table_k3" : "neighbour_table_k5");
    set_kernel_args(k, gc.buffer(), as_int(gc.offset()), oc.buffer(), as_int(oc.offset()),
                    sc.buffer(), as_int(sc.offset()), zo.buffer(), as_int(zo.offset()),
                    toff.buffer(), as_int(off.size() - 1), as_int(n), as_int(s.depth),
                    out.buffer());
    dev.launch1d(k, static_cast<size_t>(n));
    return out;
}

Tensor neighbour_table_inner3(const Tensor& nbr5) {
    const char* op = "neighbour_table_inner3";
    check_dtype(op, "nbr5", nbr5, DType::I32);
    RPF_CHECK(nbr5.ndim() == 2 && nbr5.size(1) == 125, op, ": nbr5 must be (N, 125) i32, got ",
              nbr5.describe());
    Device& dev = nbr5.device();
    const int64_t n = nbr5.size(0);
    Tensor out = Tensor::empty(dev, {n, 27}, DType::I32);
    if (n == 0) return out;
    Tensor c = nbr5.contiguous();
    cl_kernel k = kern(dev, "neighbour_inner3");
    set_kernel_args(k, c.buffer(), as_int(c.offset()), as_int(n), out.buffer());
    dev.launch1d(k, static_cast<size_t>(27 * n));
    return out;
}

// ---------------------------------------------------------------- serialized pooling

Pooling serialized_pool(const Serialization& fine, const Tensor& grid, const Tensor& object,
                        const std::vector<CurveOrder>& orders,
                        const std::vector<int>& coarse_perm) {
    const char* op = "serialized_pool";
    const int64_t n = fine.points();
    RPF_CHECK(n > 0 && fine.sorted_code.defined(), op, ": empty serialization");
    check_grid(op, grid);
    RPF_CHECK(grid.size(0) == n, op, ": grid ", grid.describe(), " does not match ", n,
              " serialized points");
    check_i32_vector(op, "object", object, n);
    const int64_t rows = static_cast<int64_t>(fine.rows.size());
    RPF_CHECK(rows >= 1 && fine.order.size(0) == rows, op, ": serialization rows do not match");
    {
        std::vector<int> a = kinds_of(orders), b = kinds_of(fine.rows);
        std::sort(a.begin(), a.end());
        std::sort(b.begin(), b.end());
        RPF_CHECK(a == b, op, ": `orders` does not list the order kinds of the fine rows");
    }
    RPF_CHECK(static_cast<int64_t>(coarse_perm.size()) == rows, op, ": coarse_perm has ",
              coarse_perm.size(), " entries for ", rows, " rows");
    std::vector<bool> seen(rows, false);
    for (int p : coarse_perm) {
        RPF_CHECK(p >= 0 && p < rows && !seen[p], op, ": coarse_perm is not a permutation of [0, ",
                  rows, ")");
        seen[p] = true;
    }
    Device& dev = grid.device();
    const int shift = fine.depth >= 1 ? 1 : 0, sh = 3 * shift;
    Chunks ch = chunks_for(dev, n);
    Tensor cnt = Tensor::empty(dev, {rows, ch.count}, DType::I32);
    Tensor tot = Tensor::empty(dev, {rows}, DType::I32);
    Tensor sorted = fine.sorted_code.contiguous(), order = fine.order.contiguous();
    cl_kernel kc = kern(dev, "pool_count");
    set_kernel_args(kc, sorted.buffer(), as_int(n), as_int(ch.count), as_int(ch.size), as_int(sh),
                    cnt.buffer());
    launch2d(dev, kc, static_cast<size_t>(ch.count), static_cast<size_t>(rows), ch.local);
    cl_kernel ks = kern(dev, "pool_scan");
    set_kernel_args(ks, cnt.buffer(), as_int(ch.count), as_int(rows), tot.buffer());
    dev.launch1d(ks, static_cast<size_t>(rows));
    std::vector<int32_t> runs = tot.to_host_i32();
    const int64_t m = runs[0];
    for (int64_t r = 1; r < rows; ++r)
        RPF_CHECK(runs[r] == m, op, ": row ", r, " has ", runs[r], " coarse cells but row 0 has ",
                  m, " (the rows do not encode the same grid)");

    Pooling pl;
    pl.clusters = m;
    pl.cluster = Tensor::empty(dev, {n}, DType::I32);
    pl.indices = fine.order.select(0, 0).clone();
    Tensor run_pos = Tensor::empty(dev, {rows, m}, DType::I32);
    cl_kernel kr = kern(dev, "pool_runs");
    set_kernel_args(kr, sorted.buffer(), order.buffer(), as_int(n), as_int(ch.count),
                    as_int(ch.size), as_int(sh), cnt.buffer(), as_int(m), run_pos.buffer(),
                    pl.cluster.buffer());
    launch2d(dev, kr, static_cast<size_t>(ch.count), static_cast<size_t>(rows), ch.local);

    Serialization& c = pl.coarse;
    c.depth = fine.depth - shift;
    c.num_objects = fine.num_objects;
    for (int p : coarse_perm) c.rows.push_back(fine.rows[p]);
    c.order = Tensor::empty(dev, {rows, m}, DType::I32);
    c.inverse = Tensor::empty(dev, {rows, m}, DType::I32);
    c.sorted_code = Tensor::empty(dev, {rows, m}, DType::I64);
    c.code = Tensor::empty(dev, {rows, m}, DType::I64);
    pl.idx_ptr = Tensor::empty(dev, {m + 1}, DType::I32);
    pl.head = Tensor::empty(dev, {m}, DType::I32);
    pl.grid = Tensor::empty(dev, {m, 3}, DType::I32);
    pl.object = Tensor::empty(dev, {m}, DType::I32);
    Tensor tperm = Tensor::from_host_i32(dev, {rows}, coarse_perm);
    Tensor gc = grid.contiguous(), oc = object.contiguous();
    cl_kernel kk = kern(dev, "pool_coarse");
    set_kernel_args(kk, sorted.buffer(), order.buffer(), as_int(n), run_pos.buffer(), as_int(m),
                    pl.cluster.buffer(), tperm.buffer(), as_int(rows), as_int(sh), as_int(shift),
                    gc.buffer(), as_int(gc.offset()), oc.buffer(), as_int(oc.offset()),
                    c.order.buffer(), c.sorted_code.buffer(), c.code.buffer(), c.inverse.buffer(),
                    pl.idx_ptr.buffer(), pl.head.buffer(), pl.grid.buffer(), pl.object.buffer());
    launch2d(dev, kk, static_cast<size_t>(m), static_cast<size_t>(rows), 0);
    c.object_counts = object_counts_of(op, pl.object.to_host_i32());
    c.object_counts.resize(std::max<size_t>(c.object_counts.size(), fine.object_counts.size()), 0);
    c.num_objects = static_cast<int64_t>(c.object_counts.size());
    return pl;
}

}  // namespace rpf::ops
