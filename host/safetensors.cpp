// safetensors reading (with full validation), element conversions and atomic writing.
// Format: u64 little-endian header length N, N bytes of JSON, then the data section; each
// tensor's data_offsets are [begin, end) byte offsets relative to the start of the data section.
#include "host/safetensors.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>

#include <nlohmann/json.hpp>

#include "host/error.hpp"
#include "host/file_io.hpp"
#include "host/io/byte_source.hpp"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "safetensors.cpp assumes a little-endian host"
#endif

namespace rpf {

namespace {

using json = nlohmann::json;

constexpr uint64_t kMaxHeaderBytes = 100'000'000;  // the limit of the reference implementation

struct DtypeInfo {
    const char* name;
    size_t size;
};
constexpr DtypeInfo kDtypes[] = {
    {"F64", 8}, {"F32", 4}, {"F16", 2}, {"BF16", 2}, {"I64", 8}, {"I32", 4},  {"I16", 2},
    {"I8", 1},  {"U64", 8}, {"U32", 4}, {"U16", 2},  {"U8", 1},  {"BOOL", 1},
};

const DtypeInfo* find_dtype(const std::string& d) {
    for (const auto& info : kDtypes)
        if (d == info.name) return &info;
    return nullptr;
}

std::string known_dtypes() {
    std::string s;
    for (const auto& info : kDtypes) s += (s.empty() ? "" : ", ") + std::string(info.name);
    return s;
}

// numel of a shape with overflow detection; returns false on overflow or negative extent.
bool checked_numel(const std::vector<int64_t>& shape, int64_t& out) {
    int64_t n = 1;
    for (int64_t d : shape) {
        if (d < 0) return false;
        if (d != 0 && n > std::numeric_limits<int64_t>::max() / d) return false;
        n *= d;
    }
    out = n;
    return true;
}

std::string shape_str(const std::vector<int64_t>& shape) {
    std::string s = "[";
    for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
    return s + "]";
}

template <typename T>
T load(const uint8_t* p) {
    T v;
    std::memcpy(&v, p, sizeof(T));
    return v;
}

// Reads every element of an integer or BOOL tensor as int64 (U64 values above INT64_MAX throw).
std::vector<int64_t> integers(const StTensor& t, const std::string& what) {
    const size_t n = t.data.size() / std::max<size_t>(1, st_dtype_size(t.dtype));
    std::vector<int64_t> out(n);
    const uint8_t* p = t.data.data();
    const std::string& d = t.dtype;
    for (size_t i = 0; i < n; ++i) {
        if (d == "I64") out[i] = load<int64_t>(p + 8 * i);
        else if (d == "I32") out[i] = load<int32_t>(p + 4 * i);
        else if (d == "I16") out[i] = load<int16_t>(p + 2 * i);
        else if (d == "I8") out[i] = load<int8_t>(p + i);
        else if (d == "U32") out[i] = load<uint32_t>(p + 4 * i);
        else if (d == "U16") out[i] = load<uint16_t>(p + 2 * i);
        else if (d == "U8" || d == "BOOL") out[i] = p[i];
        else if (d == "U64") {
            uint64_t v = load<uint64_t>(p + 8 * i);
            RPF_CHECK(v <= uint64_t(std::numeric_limits<int64_t>::max()), what, ": element ", i,
                      " (", v, ") does not fit in int64");
            out[i] = int64_t(v);
        } else {
            throw Error(what + ": dtype " + d + " is not an integer or BOOL dtype");
        }
    }
    return out;
}

void check_consistent(const StTensor& t, const std::string& what) {
    const DtypeInfo* info = find_dtype(t.dtype);
    RPF_CHECK(info, what, ": unknown dtype '", t.dtype, "' (known: ", known_dtypes(), ")");
    int64_t n = 0;
    RPF_CHECK(checked_numel(t.shape, n), what, ": invalid shape ", shape_str(t.shape));
    RPF_CHECK(uint64_t(n) * info->size == t.data.size(), what, ": shape ", shape_str(t.shape),
              " x ", t.dtype, " needs ", uint64_t(n) * info->size, " bytes but holds ",
              t.data.size());
}

template <typename T>
StTensor make(const char* dtype, const std::vector<int64_t>& shape, const std::vector<T>& v) {
    StTensor t;
    t.dtype = dtype;
    t.shape = shape;
    int64_t n = 0;
    RPF_CHECK(checked_numel(shape, n), "tensor builder: invalid shape ", shape_str(shape));
    RPF_CHECK(uint64_t(n) == v.size(), "tensor builder: shape ", shape_str(shape), " has ", n,
              " elements but ", v.size(), " values were given");
    t.data.resize(v.size() * sizeof(T));
    if (!v.empty()) std::memcpy(t.data.data(), v.data(), t.data.size());
    return t;
}

// Parses a non-negative JSON integer (nlohmann stores those as unsigned or non-negative signed).
bool json_to_u64(const json& j, uint64_t& out) {
    if (j.is_number_unsigned()) {
        out = j.get<uint64_t>();
        return true;
    }
    if (j.is_number_integer() && j.get<int64_t>() >= 0) {
        out = uint64_t(j.get<int64_t>());
        return true;
    }
    return false;
}

}  // namespace

int64_t StTensor::numel() const {
    int64_t n = 0;
    if (!checked_numel(shape, n)) throw Error("invalid shape " + shape_str(shape));
    return n;
}

size_t st_dtype_size(const std::string& dtype) {
    const DtypeInfo* info = find_dtype(dtype);
    RPF_CHECK(info, "unknown safetensors dtype '", dtype, "' (known: ", known_dtypes(), ")");
    return info->size;
}

bool st_dtype_known(const std::string& dtype) { return find_dtype(dtype) != nullptr; }

float st_half_to_float(uint16_t h) {
    const uint32_t sign = uint32_t(h & 0x8000u) << 16;
    const uint32_t exp = (h >> 10) & 0x1fu;
    const uint32_t mant = h & 0x3ffu;
    uint32_t bits;
    if (exp == 0) {
        if (mant == 0) {
            bits = sign;
        } else {  // subnormal: mant * 2^-24, exact in float
            float f = std::ldexp(float(mant), -24);
            std::memcpy(&bits, &f, 4);
            bits |= sign;
        }
    } else if (exp == 31) {
        bits = sign | 0x7f800000u | (mant << 13);
    } else {
        bits = sign | ((exp + 112u) << 23) | (mant << 13);
    }
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
}

float st_bf16_to_float(uint16_t b) {
    uint32_t bits = uint32_t(b) << 16;
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
}

std::vector<double> st_to_f64(const StTensor& t, const std::string& what) {
    check_consistent(t, what);
    const size_t n = t.data.size() / st_dtype_size(t.dtype);
    std::vector<double> out(n);
    const uint8_t* p = t.data.data();
    if (t.dtype == "F64") {
        if (n) std::memcpy(out.data(), p, n * 8);
    } else if (t.dtype == "F32") {
        for (size_t i = 0; i < n; ++i) out[i] = load<float>(p + 4 * i);
    } else if (t.dtype == "F16") {
        for (size_t i = 0; i < n; ++i) out[i] = st_half_to_float(load<uint16_t>(p + 2 * i));
    } else if (t.dtype == "BF16") {
        for (size_t i = 0; i < n; ++i) out[i] = st_bf16_to_float(load<uint16_t>(p + 2 * i));
    } else {
        throw Error(what + ": dtype " + t.dtype + " is not a floating-point dtype " +
                    "(expected F32, F64, F16 or BF16)");
    }
    return out;
}

std::vector<float> st_to_f32(const StTensor& t, const std::string& what) {
    if (t.dtype == "F32") {
        check_consistent(t, what);
        std::vector<float> out(t.data.size() / 4);
        if (!out.empty()) std::memcpy(out.data(), t.data.data(), t.data.size());
        return out;
    }
    std::vector<double> d = st_to_f64(t, what);
    return std::vector<float>(d.begin(), d.end());
}

std::vector<int64_t> st_to_i64(const StTensor& t, const std::string& what) {
    check_consistent(t, what);
    return integers(t, what);
}

std::vector<int32_t> st_to_i32(const StTensor& t, const std::string& what) {
    check_consistent(t, what);
    std::vector<int64_t> v = integers(t, what);
    std::vector<int32_t> out(v.size());
    for (size_t i = 0; i < v.size(); ++i) {
        RPF_CHECK(v[i] >= std::numeric_limits<int32_t>::min() &&
                      v[i] <= std::numeric_limits<int32_t>::max(),
                  what, ": element ", i, " (", v[i], ") does not fit in int32");
        out[i] = int32_t(v[i]);
    }
    return out;
}

std::vector<uint8_t> st_to_bool(const StTensor& t, const std::string& what) {
    check_consistent(t, what);
    std::vector<int64_t> v = integers(t, what);
    std::vector<uint8_t> out(v.size());
    for (size_t i = 0; i < v.size(); ++i) {
        RPF_CHECK(v[i] == 0 || v[i] == 1, what, ": element ", i, " is ", v[i],
                  ", not a boolean (0 or 1)");
        out[i] = uint8_t(v[i]);
    }
    return out;
}

StTensor st_from_f32(const std::vector<int64_t>& s, const std::vector<float>& v) {
    return make("F32", s, v);
}
StTensor st_from_f64(const std::vector<int64_t>& s, const std::vector<double>& v) {
    return make("F64", s, v);
}
StTensor st_from_i64(const std::vector<int64_t>& s, const std::vector<int64_t>& v) {
    return make("I64", s, v);
}
StTensor st_from_i32(const std::vector<int64_t>& s, const std::vector<int32_t>& v) {
    return make("I32", s, v);
}
StTensor st_from_bool(const std::vector<int64_t>& s, const std::vector<uint8_t>& v) {
    for (size_t i = 0; i < v.size(); ++i)
        RPF_CHECK(v[i] <= 1, "tensor builder: BOOL element ", i, " is ", int(v[i]));
    return make("BOOL", s, v);
}

const StTensor& SafeTensors::get(const std::string& name) const {
    auto it = tensors.find(name);
    if (it == tensors.end()) throw Error(source + ": no tensor named '" + name + "'");
    return it->second;
}

std::vector<std::string> SafeTensors::names() const {
    std::vector<std::string> out;
    for (const auto& kv : tensors) out.push_back(kv.first);
    return out;
}

#define RPF_ST_GETTER(fn, conv, T)                                  \
    std::vector<T> SafeTensors::fn(const std::string& name) const { \
        return conv(get(name), source + ": tensor '" + name + "'"); \
    }
RPF_ST_GETTER(get_f32, st_to_f32, float)
RPF_ST_GETTER(get_f64, st_to_f64, double)
RPF_ST_GETTER(get_i64, st_to_i64, int64_t)
RPF_ST_GETTER(get_i32, st_to_i32, int32_t)
RPF_ST_GETTER(get_bool, st_to_bool, uint8_t)
#undef RPF_ST_GETTER

namespace {

SafeTensors parse_impl(const uint8_t* bytes, size_t size, const std::string& src) {
    RPF_CHECK(size >= 8, src, ": truncated safetensors file (", size,
              " bytes, less than the 8-byte header length)");
    const uint64_t header_len = load<uint64_t>(bytes);
    RPF_CHECK(header_len <= kMaxHeaderBytes, src, ": header length ", header_len,
              " exceeds the limit of ", kMaxHeaderBytes, " bytes (corrupt or not safetensors)");
    RPF_CHECK(header_len <= size - 8, src, ": header length ", header_len,
              " runs beyond the end of the file (", size, " bytes): truncated or corrupt");
    RPF_CHECK(header_len >= 2, src, ": header of ", header_len, " bytes cannot hold a JSON object");
    const char* hbeg = reinterpret_cast<const char*>(bytes + 8);
    const char* hend = hbeg + header_len;
    RPF_CHECK(*hbeg == '{', src, ": header does not start with '{' (not a safetensors file)");

    // Parse, rejecting duplicate top-level keys (the JSON library would silently keep one).
    std::set<std::string> seen_keys;
    std::string duplicate;
    json::parser_callback_t cb = [&](int depth, json::parse_event_t ev, json& parsed) {
        if (ev == json::parse_event_t::key && depth == 1) {
            const std::string k = parsed.get<std::string>();
            if (!seen_keys.insert(k).second && duplicate.empty()) duplicate = k;
        }
        return true;
    };
    json header;
    try {
        header = json::parse(hbeg, hend, cb);
    } catch (const json::exception& e) {
        throw Error(src + ": header is not valid JSON: " + e.what());
    }
    RPF_CHECK(header.is_object(), src, ": header JSON is not an object");
    RPF_CHECK(duplicate.empty(), src, ": header names '", duplicate, "' twice");

    SafeTensors out;
    out.source = src;
    const uint8_t* data = bytes + 8 + header_len;
    const uint64_t data_size = size - 8 - header_len;

    struct Span {
        uint64_t begin, end;
        std::string name;
    };
    std::vector<Span> spans;
    for (auto it = header.begin(); it != header.end(); ++it) {
        const std::string& name = it.key();
        const json& v = it.value();
        if (name == "__metadata__") {
            if (v.is_null()) continue;  // some writers store an absent map as null
            RPF_CHECK(v.is_object(), src, ": __metadata__ is not a JSON object");
            for (auto m = v.begin(); m != v.end(); ++m) {
                RPF_CHECK(m.value().is_string(), src, ": __metadata__ entry '", m.key(),
                          "' is not a string (safetensors metadata maps strings to strings)");
                out.metadata[m.key()] = m.value().get<std::string>();
            }
            continue;
        }
        const std::string what = src + ": tensor '" + name + "'";
        RPF_CHECK(v.is_object(), what, ": header entry is not a JSON object");
        RPF_CHECK(v.contains("dtype") && v["dtype"].is_string(), what, ": missing string 'dtype'");
        RPF_CHECK(v.contains("shape") && v["shape"].is_array(), what, ": missing array 'shape'");
        RPF_CHECK(v.contains("data_offsets") && v["data_offsets"].is_array() &&
                      v["data_offsets"].size() == 2,
                  what, ": 'data_offsets' must be an array of two integers");
        StTensor t;
        t.dtype = v["dtype"].get<std::string>();
        const DtypeInfo* info = find_dtype(t.dtype);
        RPF_CHECK(info, what, ": unknown dtype '", t.dtype, "' (known: ", known_dtypes(), ")");
        for (const json& d : v["shape"]) {
            uint64_t e = 0;
            RPF_CHECK(json_to_u64(d, e) && e <= uint64_t(std::numeric_limits<int64_t>::max()), what,
                      ": shape entry ", d.dump(), " is not a non-negative integer");
            t.shape.push_back(int64_t(e));
        }
        uint64_t begin = 0, end = 0;
        RPF_CHECK(
            json_to_u64(v["data_offsets"][0], begin) && json_to_u64(v["data_offsets"][1], end),
            what, ": data_offsets ", v["data_offsets"].dump(), " are not non-negative integers");
        RPF_CHECK(begin <= end, what, ": data_offsets [", begin, ", ", end, "] are reversed");
        RPF_CHECK(end <= data_size, what, ": data_offsets [", begin, ", ", end,
                  "] run beyond the data section (", data_size,
                  " bytes): truncated or corrupt file");
        int64_t n = 0;
        RPF_CHECK(checked_numel(t.shape, n) &&
                      uint64_t(n) <= std::numeric_limits<uint64_t>::max() / info->size,
                  what, ": shape ", shape_str(t.shape), " overflows");
        RPF_CHECK(uint64_t(n) * info->size == end - begin, what, ": shape ", shape_str(t.shape),
                  " x ", t.dtype, " needs ", uint64_t(n) * info->size, " bytes but data_offsets [",
                  begin, ", ", end, "] span ", end - begin);
        t.data.assign(data + begin, data + end);
        spans.push_back({begin, end, name});
        out.tensors.emplace(name, std::move(t));
    }

    // The data section must be covered exactly: no overlaps, no holes, no trailing bytes.
    std::sort(spans.begin(), spans.end(), [](const Span& a, const Span& b) {
        return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
    });
    uint64_t expected = 0;
    std::string prev;
    for (const Span& s : spans) {
        RPF_CHECK(s.begin >= expected, src, ": tensor '", s.name, "' (bytes [", s.begin, ", ",
                  s.end, ")) overlaps tensor '", prev, "' (which ends at ", expected, ")");
        RPF_CHECK(s.begin == expected, src, ": tensor '", s.name, "' starts at byte ", s.begin,
                  " of the data section, leaving a hole after byte ", expected);
        expected = s.end;
        prev = s.name;
    }
    RPF_CHECK(expected == data_size, src, ": data section has ", data_size,
              " bytes but the tensors cover ", expected, " (trailing bytes: corrupt file)");
    return out;
}

}  // namespace

SafeTensors parse_safetensors(const std::vector<uint8_t>& bytes, const std::string& source) {
    return parse_impl(bytes.data(), bytes.size(), source);
}

SafeTensors read_safetensors(const std::string& path) {
    std::error_code ec;
    if (std::filesystem::exists(path, ec) && !std::filesystem::is_regular_file(path, ec))
        throw Error(path + ": not a regular file");
    std::ifstream in(path, std::ios::binary | std::ios::ate);
    if (!in) throw Error(path + ": cannot open safetensors file: " + std::strerror(errno));
    const std::streamoff size = in.tellg();
    RPF_CHECK(size >= 0, path, ": cannot determine the file size");
    in.seekg(0);
    std::vector<uint8_t> bytes(static_cast<size_t>(size));
    if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), size))
        throw Error(path + ": read error");
    return parse_impl(bytes.data(), bytes.size(), path);
}

namespace {

// The header of a file holding `entries` in this order (8-byte padded), and the data size.
std::string header_text(const std::vector<StEntry>& entries,
                        const std::map<std::string, std::string>& metadata, uint64_t& data_bytes) {
    json header = json::object();
    if (!metadata.empty()) {
        json m = json::object();
        for (const auto& kv : metadata) m[kv.first] = kv.second;
        header["__metadata__"] = m;
    }
    uint64_t offset = 0;
    for (const StEntry& e : entries) {
        const std::string what = "write_safetensors: tensor '" + e.name + "'";
        RPF_CHECK(!e.name.empty() && e.name != "__metadata__", what, ": invalid name");
        RPF_CHECK(!header.contains(e.name), what, ": appears twice");
        const DtypeInfo* info = find_dtype(e.dtype);
        RPF_CHECK(info, what, ": unknown dtype '", e.dtype, "' (known: ", known_dtypes(), ")");
        int64_t n = 0;
        RPF_CHECK(checked_numel(e.shape, n), what, ": invalid shape ", shape_str(e.shape));
        const uint64_t bytes = uint64_t(n) * info->size;
        json j = json::object();
        j["dtype"] = e.dtype;
        j["shape"] = e.shape;
        j["data_offsets"] = {offset, offset + bytes};
        header[e.name] = j;
        offset += bytes;
    }
    std::string h = header.dump();
    while (h.size() % 8 != 0) h.push_back(' ');  // keeps the data section 8-byte aligned
    data_bytes = offset;
    return h;
}

std::vector<StEntry> entries_of(const std::map<std::string, StTensor>& tensors) {
    std::vector<StEntry> e;
    for (const auto& kv : tensors) {
        check_consistent(kv.second, "write_safetensors: tensor '" + kv.first + "'");
        e.push_back({kv.first, kv.second.dtype, kv.second.shape});
    }
    return e;
}

}  // namespace

std::vector<uint8_t> serialize_safetensors(const std::map<std::string, StTensor>& tensors,
                                           const std::map<std::string, std::string>& metadata) {
    uint64_t data_bytes = 0;
    const std::string h = header_text(entries_of(tensors), metadata, data_bytes);
    std::vector<uint8_t> out(8 + h.size() + data_bytes);
    const uint64_t hl = h.size();
    std::memcpy(out.data(), &hl, 8);
    std::memcpy(out.data() + 8, h.data(), h.size());
    size_t pos = 8 + h.size();
    for (const auto& kv : tensors) {
        if (!kv.second.data.empty())
            std::memcpy(out.data() + pos, kv.second.data.data(), kv.second.data.size());
        pos += kv.second.data.size();
    }
    return out;
}

void write_safetensors(const std::string& path, const std::map<std::string, StTensor>& tensors,
                       const std::map<std::string, std::string>& metadata) {
    const std::vector<uint8_t> bytes = serialize_safetensors(tensors, metadata);
    write_file_atomic(path, bytes.data(), bytes.size(), /*sync=*/true);
}

void write_safetensors_streamed(const std::string& path, std::vector<StEntry> entries,
                                const std::map<std::string, std::string>& metadata,
                                const std::function<void(const StEntry&, uint8_t*, size_t)>& fill) {
    std::sort(entries.begin(), entries.end(),
              [](const StEntry& a, const StEntry& b) { return a.name < b.name; });
    uint64_t data_bytes = 0;
    const std::string h = header_text(entries, metadata, data_bytes);
    io::AtomicFile f(path);
    const uint64_t hl = h.size();
    f.write(&hl, 8);
    f.write(h.data(), h.size());
    std::vector<uint8_t> buf;
    for (const StEntry& e : entries) {
        int64_t n = 0;
        checked_numel(e.shape, n);
        const size_t bytes = static_cast<size_t>(n) * st_dtype_size(e.dtype);
        if (buf.size() < bytes) buf.resize(bytes);
        fill(e, buf.data(), bytes);
        f.write(buf.data(), bytes);
    }
    f.commit();
}

uint16_t st_float_to_half(float f) {
    uint32_t x;
    std::memcpy(&x, &f, 4);
    uint32_t sign = (x >> 16) & 0x8000u;
    uint32_t mag = x & 0x7fffffffu;
    if (mag >= 0x7f800000u)
        return static_cast<uint16_t>(sign | 0x7c00u | (mag > 0x7f800000u ? 0x200u : 0u));
    if (mag >= 0x477ff000u) return static_cast<uint16_t>(sign | 0x7c00u);  // rounds to inf
    if (mag < 0x38800000u) {  // subnormal half (or zero)
        if (mag < 0x33000000u) return static_cast<uint16_t>(sign);
        uint32_t e = mag >> 23;
        uint32_t m = (mag & 0x7fffffu) | 0x800000u;
        uint32_t sh = 126 - e;  // value = m 2^(e-150); in units of 2^-24: m >> (126 - e)
        uint32_t q = m >> sh, rem = m & ((1u << sh) - 1), mid = 1u << (sh - 1);
        if (rem > mid || (rem == mid && (q & 1u))) ++q;
        return static_cast<uint16_t>(sign | q);
    }
    uint32_t e = (mag >> 23) - 112;  // rebias 127 -> 15
    uint32_t m = mag & 0x7fffffu;
    uint32_t q = (e << 10) | (m >> 13);
    uint32_t rem = m & 0x1fffu;
    if (rem > 0x1000u || (rem == 0x1000u && (q & 1u))) ++q;  // may carry into the exponent
    return static_cast<uint16_t>(sign | q);
}

}  // namespace rpf
