// Reader and writer of safetensors files (CPU only): an 8-byte little-endian header length, a
// JSON header mapping each tensor name to {dtype, shape, data_offsets} plus an optional
// "__metadata__" string map, then the raw little-endian tensor bytes. Reading validates the whole
// file and throws rpf::Error naming the file and the tensor; writing is atomic (temp + rename).
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

namespace rpf {

// One tensor as stored: dtype is the safetensors name ("F32", "F16", "BF16", "F64", "I64",
// "I32", "I16", "I8", "U8", "U16", "U32", "U64", "BOOL"), data the raw little-endian bytes.
struct StTensor {
    std::string dtype;
    std::vector<int64_t> shape;
    std::vector<uint8_t> data;

    int64_t numel() const;  // product of shape (1 for a scalar)
};

// Bytes per element of a safetensors dtype; throws rpf::Error for an unknown dtype.
size_t st_dtype_size(const std::string& dtype);
bool st_dtype_known(const std::string& dtype);

// Element conversions. `what` names the tensor (and file) in error messages.
// Floats: F32, F64, F16, BF16 (converted to float / double).
std::vector<float> st_to_f32(const StTensor& t, const std::string& what = "tensor");
std::vector<double> st_to_f64(const StTensor& t, const std::string& what = "tensor");
// Integers: any integer dtype or BOOL; throws if a value does not fit.
std::vector<int64_t> st_to_i64(const StTensor& t, const std::string& what = "tensor");
std::vector<int32_t> st_to_i32(const StTensor& t, const std::string& what = "tensor");
// Booleans (0/1 bytes): BOOL, or any integer dtype whose values are all 0 or 1.
std::vector<uint8_t> st_to_bool(const StTensor& t, const std::string& what = "tensor");

// Builders for writing.
StTensor st_from_f32(const std::vector<int64_t>& shape, const std::vector<float>& values);
StTensor st_from_f64(const std::vector<int64_t>& shape, const std::vector<double>& values);
StTensor st_from_i64(const std::vector<int64_t>& shape, const std::vector<int64_t>& values);
StTensor st_from_i32(const std::vector<int64_t>& shape, const std::vector<int32_t>& values);
StTensor st_from_bool(const std::vector<int64_t>& shape, const std::vector<uint8_t>& values);

// Half-precision bit patterns to float (exact: every F16 / BF16 value is a float).
float st_half_to_float(uint16_t bits);
// float to IEEE half, rounding to nearest even (overflow to inf, NaN kept NaN).
uint16_t st_float_to_half(float f);
float st_bf16_to_float(uint16_t bits);

// A parsed file. `source` is the path (or label) used in error messages.
struct SafeTensors {
    std::string source;
    std::map<std::string, StTensor> tensors;
    std::map<std::string, std::string> metadata;

    bool contains(const std::string& name) const { return tensors.count(name) != 0; }
    const StTensor& get(const std::string& name) const;  // throws naming the file and the tensor
    std::vector<std::string> names() const;              // sorted
    std::vector<float> get_f32(const std::string& name) const;
    std::vector<double> get_f64(const std::string& name) const;
    std::vector<int64_t> get_i64(const std::string& name) const;
    std::vector<int32_t> get_i32(const std::string& name) const;
    std::vector<uint8_t> get_bool(const std::string& name) const;
};

// Reads and validates a file: truncation, header length beyond the file, bad JSON, unknown
// dtype, negative or non-integer shapes, offsets out of range, overlapping or leaving holes,
// bytes not matching shape x dtype, duplicate names, non-string metadata.
SafeTensors read_safetensors(const std::string& path);
// The same on bytes already in memory; `source` names them in error messages.
SafeTensors parse_safetensors(const std::vector<uint8_t>& bytes, const std::string& source);

// Serializes (tensors in name order, contiguous, header padded with spaces to 8 bytes).
std::vector<uint8_t> serialize_safetensors(const std::map<std::string, StTensor>& tensors,
                                           const std::map<std::string, std::string>& metadata = {});
// Writes atomically: a temporary file in the same directory, then rename over `path`.
void write_safetensors(const std::string& path, const std::map<std::string, StTensor>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// A tensor of a streamed file: its name, dtype and shape; the bytes come from a callback.
struct StEntry {
    std::string name, dtype;
    std::vector<int64_t> shape;
};
// Writes the same layout as write_safetensors (atomic, tensors in name order) without holding
// the tensors: fill(entry, dst, n) must write the entry's n bytes into dst. Memory: one buffer
// of the largest tensor. An exception from fill leaves `path` untouched.
void write_safetensors_streamed(const std::string& path, std::vector<StEntry> entries,
                                const std::map<std::string, std::string>& metadata,
                                const std::function<void(const StEntry&, uint8_t*, size_t)>& fill);

}  // namespace rpf
