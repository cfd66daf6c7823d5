// The RPF_* knob table and its parser (see env.hpp).
#include "host/env.hpp"

#include <array>
#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>
#include <mutex>

#include "host/error.hpp"
#include "host/strings.hpp"

namespace rpf::env {

namespace {

constexpr int64_t kIntMax = INT_MAX;

constexpr std::array<KnobInfo, static_cast<size_t>(Knob::kCount)> kTable = {{
    {Knob::kDevice, "RPF_DEVICE", Kind::kInt, "", 0, kIntMax,
     "device index as listed by `rpf devices` (default: first GPU, else first CPU)"},
    {Knob::kDebug, "RPF_DEBUG", Kind::kInt, "", 0, kIntMax,
     "`1`: log program builds and cache hits; `2`: also wait after every launch (errors surface "
     "at the launching op)"},
    {Knob::kProfile, "RPF_PROFILE", Kind::kInt, "", 0, kIntMax,
     "`1`: wait after every launch and print a per-kernel wall-time table at exit (slows the run)"},
    {Knob::kClSourceDir, "RPF_CL_SOURCE_DIR", Kind::kText, "DIR", 0, 0,
     "read kernel sources from `DIR` (e.g. `cl_kernels/`) instead of the embedded copies, so "
     "kernel edits need no rebuild"},
    {Knob::kClCacheDir, "RPF_CL_CACHE_DIR", Kind::kText, "DIR", 0, 0,
     "program binary cache folder (default `$XDG_CACHE_HOME/rpf-cl`, else `~/.cache/rpf-cl`); "
     "`off` disables the cache"},
    {Knob::kGemmVariant, "RPF_GEMM_VARIANT", Kind::kChoice, "cpu|gpu", 0, 0,
     "force a GEMM kernel variant (default: `cpu` on CPU devices, else `gpu`)"},
    {Knob::kGemmVw, "RPF_GEMM_VW", Kind::kChoice, "8|16", 0, 0,
     "float vector width of the CPU GEMM's register block (8: 6 x 16, 16: 12 x 32; default: the "
     "kernel-parameter table's, by the device's native width)"},
    {Knob::kGemmKc, "RPF_GEMM_KC", Kind::kInt, "", 1, kIntMax,
     "K per launch of the CPU GEMM (default from the kernel-parameter table: all of K up to "
     "768, else near-equal chunks <= 512)"},
    {Knob::kGemmNc, "RPF_GEMM_NC", Kind::kInt, "", 1, kIntMax,
     "B columns per launch of the CPU GEMM (default: the table's B slice, about 2 MiB)"},
    {Knob::kGemmA, "RPF_GEMM_A", Kind::kChoice, "direct|pack", 0, 0,
     "CPU GEMM: read any A in place, or pack any A into row tiles (default: pack unless A's rows "
     "are contiguous)"},
    {Knob::kAttnQv, "RPF_ATTN_QV", Kind::kChoice, "1|2", 0, 0,
     "CPU attention: lane blocks sharing each broadcast (default from the kernel-parameter "
     "table: 2 where the native float width is 16)"},
    {Knob::kAttnVariant, "RPF_ATTN_VARIANT", Kind::kChoice, "cpu|cpu-fused|gpu", 0, 0,
     "force an attention kernel variant (cpu: SIMD-lane kernels, backward as separate dQ and "
     "dK/dV passes; cpu-fused: the same with the one-pass backward, the CPU default for head "
     "dims >= 64; gpu: local-memory tiles)"},
    {Knob::kSpconvFwd, "RPF_SPCONV_FWD", Kind::kChoice, "direct|gemm", 0, 0,
     "sparse conv forward: the direct kernel or im2col + GEMM (default: direct for Cin >= 16)"},
    {Knob::kSpconvNtRows, "RPF_SPCONV_NT_ROWS", Kind::kInt, "", 0, kIntMax,
     "sparse conv forward: the few-rows kernel up to this many output rows (default 512; 0: "
     "always the panel kernel)"},
    {Knob::kSpconvDx, "RPF_SPCONV_DX", Kind::kChoice, "direct|gemm", 0, 0,
     "sparse conv dX: the direct kernel (default) or transpose gathers + GEMM"},
    {Knob::kSpconvDw, "RPF_SPCONV_DW", Kind::kChoice, "direct|gemm", 0, 0,
     "sparse conv dW: the direct kernel or dy^T @ im2col GEMMs (default: direct when Cin % 16 == "
     "0)"},
    {Knob::kSpconvChunkRows, "RPF_SPCONV_CHUNK_ROWS", Kind::kInt, "", 1, kIntMax,
     "rows per im2col chunk of the GEMM paths (default: an 8 M-float chunk, at least 256 rows)"},
    {Knob::kSpconvRows, "RPF_SPCONV_ROWS", Kind::kChoice, "mask|none", 0, 0,
     "sparse conv row order: by neighbour mask (default) or as given"},
    {Knob::kPtv3Profile, "RPF_PTV3_PROFILE", Kind::kInt, "", 0, 1,
     "`1`: wall time per section and op kind of the PTv3 encoder on stderr (drains the device at "
     "each mark)"},
    {Knob::kWeightsDir, "RPF_WEIGHTS_DIR", Kind::kText, "DIR", 0, 0,
     "where librpf and the CLI look first for the shipped models (then `<librpf's "
     "folder>/../share/rpf`)"},
    {Knob::kLibrary, "RPF_LIBRARY", Kind::kText, "FILE", 0, 0,
     "the librpf that the Python package `rpfcl` loads (default: the one installed beside it; "
     "read by `host/capi/python/rpfcl/_lib.py`, listed here so that every knob is in one place)"},
    {Knob::kDemoData, "RPF_DEMO_DATA", Kind::kText, "DIR", 0, 0,
     "tests only: run the dataset tests' demo cases on the official demo folder (its 9 PartNet, "
     "2 IKEA, 2 ModelNet val objects) instead of the committed `tests/data/rpf-mini`; the ctest "
     "`datasets_demo` sets it"},
    {Knob::kBenchUnsetOpenblasEnv, "RPF_BENCH_UNSET_OPENBLAS_ENV", Kind::kInt, "", 0, 1,
     "set by `rpf-bench` itself when it re-executed without `OPENBLAS_CORETYPE` and "
     "`OPENBLAS_L2_SIZE` (reported in its JSON); not for users"},
    {Knob::kBenchTorchPython, "RPF_BENCH_TORCH_PYTHON", Kind::kText, "FILE", 0, 0,
     "the Python that `rpf-bench attention --torch` runs the PyTorch baseline with (default "
     "`python3`)"},
}};

// Every Knob has its entry, in Knob order (a missing entry would be a zero-filled one).
constexpr bool table_complete() {
    for (size_t i = 0; i < kTable.size(); ++i)
        if (static_cast<size_t>(kTable[i].knob) != i || kTable[i].name == nullptr) return false;
    return true;
}
static_assert(table_complete(), "host/env.cpp: kTable must list every env::Knob in order");

struct Cached {
    bool valid = false;
    std::optional<std::string> raw;  // the value the cache was parsed from
    std::optional<int64_t> number;
};

std::mutex g_mutex;
Cached g_cache[static_cast<int>(Knob::kCount)];

std::string accepted(const KnobInfo& k) {
    switch (k.kind) {
        case Kind::kInt:
            return k.hi == kIntMax
                       ? detail::concat_message("an integer >= ", k.lo)
                       : detail::concat_message("an integer in [", k.lo, ", ", k.hi, "]");
        case Kind::kChoice: {
            std::string s;
            const auto vs = split_list(k.values, '|');
            for (size_t i = 0; i < vs.size(); ++i)
                s += (i ? (i + 1 == vs.size() ? " or " : ", ") : "") + ("'" + vs[i] + "'");
            return s;
        }
        case Kind::kText: return k.values;
    }
    return "";
}

bool is_choice(const KnobInfo& k, const std::string& v) {
    for (const auto& c : split_list(k.values, '|'))
        if (v == c) return true;
    return false;
}

// Reads k now; parses (and checks) only when its value differs from the cached one.
const Cached& read(const KnobInfo& k) {
    const char* s = std::getenv(k.name);
    std::optional<std::string> raw;
    if (s && *s) raw = s;
    Cached& c = g_cache[static_cast<int>(k.knob)];
    if (c.valid && c.raw == raw) return c;
    Cached next;
    next.raw = raw;
    if (raw) {
        const auto bad = [&] {
            throw Error(std::string(k.name) + " must be " + accepted(k) + ", got '" + *raw + "'");
        };
        if (k.kind == Kind::kInt) {
            errno = 0;
            char* end = nullptr;
            const long long v = std::strtoll(raw->c_str(), &end, 10);
            if (end == raw->c_str() || *end || errno == ERANGE || v < k.lo || v > k.hi) bad();
            next.number = v;
        } else if (k.kind == Kind::kChoice && !is_choice(k, *raw)) {
            bad();
        }
    }
    next.valid = true;
    c = std::move(next);
    return c;
}

const KnobInfo& checked(Knob k, Kind want, const char* getter) {
    const KnobInfo& i = info(k);
    RPF_CHECK(i.kind == want || (want == Kind::kText && i.kind == Kind::kChoice), "env::", getter,
              "(", i.name, "): wrong kind of knob");
    return i;
}

}  // namespace

const std::vector<KnobInfo>& table() {
    static const std::vector<KnobInfo> t(kTable.begin(), kTable.end());
    return t;
}

const KnobInfo& info(Knob k) {
    const int i = static_cast<int>(k);
    RPF_CHECK(i >= 0 && i < static_cast<int>(kTable.size()), "env: knob ", i,
              " is not in the table");
    return kTable[size_t(i)];
}

std::optional<std::string> text(Knob k) {
    const KnobInfo& i = checked(k, Kind::kText, "text");
    std::lock_guard<std::mutex> lock(g_mutex);
    return read(i).raw;
}

std::optional<int64_t> integer(Knob k) {
    const KnobInfo& i = checked(k, Kind::kInt, "integer");
    std::lock_guard<std::mutex> lock(g_mutex);
    return read(i).number;
}

int64_t integer_or(Knob k, int64_t fallback) { return integer(k).value_or(fallback); }

bool is(Knob k, const char* value) {
    const KnobInfo& i = checked(k, Kind::kChoice, "is");
    RPF_CHECK(is_choice(i, value), "env::is(", i.name, ", '", value, "'): not one of ", i.values);
    std::lock_guard<std::mutex> lock(g_mutex);
    const Cached& c = read(i);
    return c.raw && *c.raw == value;
}

}  // namespace rpf::env
