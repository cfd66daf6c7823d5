// A reader of torch.save files that runs no Python and no pickle code (pickle.hpp).
//
// Formats (PyTorch torch/serialization.py, caffe2/serialize/inline_container.cc):
// - ZIP (PyTorch >= 1.6): "<archive>/data.pkl" is the pickled object (protocol 2), each storage
//   is the stored entry "<archive>/data/<key>" (raw little-endian elements), plus "version" or
//   ".data/version", "byteorder" (PyTorch >= 2.1; "little" when absent) and
//   ".data/serialization_id". <archive> is the writer's choice (the file stem when torch.save is
//   given a path, "archive" when given a file object, as Lightning does): we look for the one
//   "*/data.pkl".
// - Legacy (before 1.6): the pickles magic, protocol 1001, sys_info, the object, the list of
//   storage keys, then each storage as an int64 element count and its bytes.
// Tensors are torch._utils._rebuild_tensor_v2(storage, offset, size, stride, requires_grad,
// hooks[, metadata]) or _v3(..., dtype[, metadata]) and nn.Parameter wrappers of them; a
// storage is the persistent id ("storage", torch.<T>Storage, key, location, numel). Several
// tensors may share one storage at different offsets and strides.
//
// Everything is validated when the file is opened: the archive, the pickle, every persistent id
// (known storage type, the record exists, is stored and holds numel elements), every tensor
// (sizes, strides and offset inside its storage, with overflow checks). Reading a tensor then
// preads its bytes straight into the destination (a contiguous tensor of the stored dtype) or
// gathers strided elements; each storage's CRC-32 is checked once when it is first read.
#pragma once
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "host/io/byte_source.hpp"
#include "host/io/pickle.hpp"
#include "host/io/zip.hpp"
#include "host/safetensors.hpp"

namespace rpf::io {

enum class TorchFormat { kZip, kLegacy, kUnknown };
// By content: "PK\3\4" (ZIP) or the legacy magic-number pickle.
TorchFormat sniff_torch_format(const ByteSource& src);

struct TorchLimits {
    PickleLimits pickle;
    ZipLimits zip;
    uint64_t max_pickle_bytes = 256ull << 20;
    int max_ndim = 64;
    // Tensors that read() may produce, in bytes, relative to the file size: reading refuses a
    // tensor whose strides repeat elements beyond this (a 4-byte storage viewed as 10^12 zeros).
    double max_expansion = 2.0;
};

struct TorchStorage {
    std::string key;
    std::string dtype;       // safetensors dtype name ("F32", ...); "" when unsupported
    std::string torch_type;  // "FloatStorage", "UntypedStorage", ...
    std::string location;    // "cpu", "cuda:0", ...
    size_t elem_size = 1;
    int64_t numel = 0;                // in elements of the storage type (bytes for UntypedStorage)
    uint64_t data_offset = 0;         // first byte in the file
    uint64_t nbytes = 0;              // numel * elem_size
    const ZipEntry* entry = nullptr;  // its ZIP record (CRC), null for legacy files
};

struct TorchTensor {
    int storage = -1;
    std::string dtype;        // safetensors name; "" when unsupported
    std::string torch_dtype;  // for messages when unsupported
    size_t elem_size = 1;
    std::vector<int64_t> shape, stride;
    int64_t offset = 0;          // in elements
    uint64_t pickle_offset = 0;  // byte of the rebuild call in the pickle
    int64_t numel() const;
    bool contiguous() const;  // row-major dense (dims of size 1 ignored)
};

class TorchFile {
public:
    explicit TorchFile(ByteSource src, const TorchLimits& limits = {});
    static TorchFile open(const std::string& path, const TorchLimits& limits = {});

    const std::string& label() const { return src_.label(); }
    uint64_t file_size() const { return src_.size(); }
    TorchFormat format() const { return format_; }
    const std::string& archive_name() const { return archive_; }          // ZIP: the folder
    const std::vector<std::string>& records() const { return records_; }  // ZIP entry names
    int64_t version() const { return version_; }                          // -1 if absent
    const PickleDoc& doc() const { return doc_; }
    uint32_t root() const { return doc_.root(); }

    // The tensor a pickle object stands for (a rebuild call), or nullptr.
    const TorchTensor* tensor(uint32_t obj) const;
    const std::vector<TorchStorage>& storages() const { return storages_; }

    // Checks the CRC-32 of each storage record when it is first read (default on).
    void set_verify_crc(bool on) { verify_crc_ = on; }

    // The dtype read() gives: the tensor's own, or F32 for F64/F16/BF16 when floats_to_f32.
    static std::string output_dtype(const TorchTensor& t, bool floats_to_f32);
    // Writes the tensor's elements contiguously (row-major) into dst, which must hold
    // numel * size(output dtype) bytes. `what` names the tensor in errors.
    void read_into(const TorchTensor& t, bool floats_to_f32, uint8_t* dst,
                   const std::string& what) const;
    StTensor read(const TorchTensor& t, bool floats_to_f32, const std::string& what) const;
    // Drops the one-storage cache that strided and shared-storage reads fill.
    void release_cache() const;

private:
    void open_zip(const TorchLimits& limits);
    void open_legacy(const TorchLimits& limits);
    void resolve(const TorchLimits& limits);
    int storage_for(uint32_t pid, uint64_t at);
    void check_storage_crc(const TorchStorage& s, const uint8_t* bytes) const;
    const uint8_t* cached_storage(int index) const;

    ByteSource src_;
    TorchFormat format_ = TorchFormat::kUnknown;
    std::string archive_;
    std::vector<std::string> records_;
    int64_t version_ = -1;
    std::unique_ptr<ZipArchive> zip_;
    PickleDoc doc_;
    // legacy: key -> (offset of the element count, numel) of each root storage
    std::unordered_map<std::string, std::pair<uint64_t, int64_t>> legacy_roots_;
    std::vector<TorchStorage> storages_;
    std::unordered_map<std::string, int> storage_index_;
    std::vector<TorchTensor> tensors_;
    std::unordered_map<uint32_t, int> tensor_index_;
    bool verify_crc_ = true;
    double max_expansion_ = 2.0;
    mutable std::vector<uint8_t> crc_done_;
    mutable int cache_index_ = -1;
    mutable std::vector<uint8_t> cache_;
};

// Safetensors dtype name of a torch storage type ("FloatStorage" -> "F32"), "" if unsupported;
// of a torch dtype global name ("float32" -> "F32").
std::string dtype_of_storage_type(const std::string& name);
std::string dtype_of_torch_dtype(const std::string& name);

}  // namespace rpf::io
