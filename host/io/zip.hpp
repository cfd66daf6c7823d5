// A reader of ZIP archives whose entries are stored (method 0), as torch.save writes them.
//
// Why our own reader and not libzip or minizip: torch.save never compresses (PyTorch's writer,
// caffe2/serialize/inline_container.cc, adds every record uncompressed and pads its local
// header so the data start 64-byte aligned), and what the converter needs is each entry's byte
// range in the file, so that storages are read with pread straight into tensors and errors can
// name offsets. That is ~300 lines over ByteSource: the end-of-central-directory record, ZIP64
// (record, locator and extra fields), the central directory, the local headers, CRC-32 (zlib).
// A compressed entry is reported as such ("method 8, not read"), never inflated.
//
// Checks (each throws rpf::Error naming the source, the entry and the offset): the EOCD record
// within the last 64 KiB + 22 bytes, one disk, the central directory inside the file and before
// the EOCD, entry count and name lengths within limits, ZIP64 fields where a 32-bit field says
// 0xFFFFFFFF, local header signature and name equal to the central one, each entry's data
// inside the file and before the central directory, no duplicate names, no encryption.
#pragma once
#include <cstdint>
#include <string>
#include <unordered_map>
#include <vector>

#include "host/io/byte_source.hpp"

namespace rpf::io {

struct ZipLimits {
    uint64_t max_entries = 1u << 20;
    uint64_t max_central_directory_bytes = 256ull << 20;
};

struct ZipEntry {
    std::string name;
    uint16_t method = 0;  // 0 stored, 8 deflate, ...
    uint16_t flags = 0;
    uint32_t crc32 = 0;
    uint64_t compressed_size = 0, size = 0;
    uint64_t local_header_offset = 0;
    uint64_t data_offset = 0;  // first byte of the entry's data in the archive
};

class ZipArchive {
public:
    // Parses the central directory and every local header; throws on any inconsistency.
    explicit ZipArchive(ByteSource src, const ZipLimits& limits = {});

    const std::vector<ZipEntry>& entries() const { return entries_; }
    const ZipEntry* find(const std::string& name) const;
    const ByteSource& source() const { return src_; }
    const std::string& label() const { return src_.label(); }

    // The whole data of a stored entry (refused above max_bytes or when compressed); checks the
    // CRC-32 when the archive records one (non-zero).
    std::vector<uint8_t> read(const ZipEntry& e, uint64_t max_bytes) const;
    // n bytes of a stored entry from `offset` within it.
    void read_range(const ZipEntry& e, uint64_t offset, void* dst, size_t n) const;
    // Throws "<label>: entry <name> is compressed (method m); torch.save stores entries ..."
    void require_stored(const ZipEntry& e) const;
    // Compares the entry's recorded CRC-32 (skipped when 0: not recorded) with `data`.
    void check_crc(const ZipEntry& e, const void* data, size_t n) const;

private:
    ByteSource src_;
    std::vector<ZipEntry> entries_;
    std::unordered_map<std::string, size_t> index_;
};

// CRC-32 (ISO 3309, as ZIP uses it), continuing from `crc` (0 to start): carry-less multiply
// folding where the CPU has PCLMULQDQ (x86-64), else zlib's crc32.
uint32_t crc32_update(uint32_t crc, const void* data, size_t n);
// zlib's crc32 alone, the reference of the fast path's tests.
uint32_t crc32_reference(uint32_t crc, const void* data, size_t n);

// Whether the first bytes look like a ZIP local file header ("PK\3\4") or an empty archive.
bool looks_like_zip(const ByteSource& src);

}  // namespace rpf::io
