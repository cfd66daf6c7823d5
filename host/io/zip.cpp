// Stored-entry ZIP reader (see zip.hpp). Field layouts from the PKWARE APPNOTE (4.3.7 local
// header, 4.3.12 central directory header, 4.3.14-16 ZIP64 and EOCD records, 4.5.3 ZIP64 extra).
#include "host/io/zip.hpp"

#include <zlib.h>

#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <cstring>

#include "host/error.hpp"

namespace rpf::io {

namespace {

constexpr uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEocdSig = 0x06054b50,
                   kZip64EocdSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;
constexpr size_t kLocalHeader = 30, kCentralHeader = 46, kEocd = 22, kZip64Eocd = 56,
                 kZip64Locator = 20;

uint16_t le16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
uint32_t le32(const uint8_t* p) {
    return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
           (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}
uint64_t le64(const uint8_t* p) {
    return static_cast<uint64_t>(le32(p)) | (static_cast<uint64_t>(le32(p + 4)) << 32);
}

}  // namespace

namespace {

uint32_t crc32_zlib(uint32_t crc, const uint8_t* p, size_t n) {
    uLong c = crc;
    while (n > 0) {  // zlib takes uInt lengths
        const uInt chunk = static_cast<uInt>(std::min<size_t>(n, 1u << 30));
        c = ::crc32(c, p, chunk);
        p += chunk;
        n -= chunk;
    }
    return static_cast<uint32_t>(c);
}

#if defined(__x86_64__) && defined(__GNUC__)
// CRC-32 by carry-less multiplication (Intel, "Fast CRC Computation for Generic Polynomials
// Using PCLMULQDQ", 2009): four 128-bit lanes are folded forward 64 bytes at a time with
// x^(512+32) and x^(512-32) mod P, then into one lane with x^(128+32) and x^(128-32) mod P
// (bit-reflected, P = 0x104C11DB7). Folding keeps the message's remainder mod P, so the CRC of
// the last lane's 16 bytes followed by the tail (taken by zlib, with the register at 0, i.e.
// zlib's crc argument 0xFFFFFFFF) is the CRC of the whole message. Checked against zlib on
// every length and alignment in tests/test_core_pickle_torch.cpp.
__attribute__((target("pclmul,sse4.1"))) inline __m128i fold(__m128i x, __m128i k) {
    return _mm_xor_si128(_mm_clmulepi64_si128(x, k, 0x00), _mm_clmulepi64_si128(x, k, 0x11));
}
__attribute__((target("pclmul,sse4.1"))) inline __m128i load(const uint8_t* q) {
    return _mm_loadu_si128(reinterpret_cast<const __m128i*>(q));
}
__attribute__((target("pclmul,sse4.1"))) uint32_t crc32_clmul(uint32_t crc, const uint8_t* p,
                                                              size_t n) {
    const __m128i k512 = _mm_set_epi64x(0x1c6e41596ll, 0x154442bd4ll);
    const __m128i k128 = _mm_set_epi64x(0x0ccaa009ell, 0x1751997d0ll);
    __m128i x0 = _mm_xor_si128(load(p), _mm_cvtsi32_si128(static_cast<int>(~crc)));
    __m128i x1 = load(p + 16), x2 = load(p + 32), x3 = load(p + 48);
    p += 64, n -= 64;
    for (; n >= 64; p += 64, n -= 64) {
        x0 = _mm_xor_si128(fold(x0, k512), load(p));
        x1 = _mm_xor_si128(fold(x1, k512), load(p + 16));
        x2 = _mm_xor_si128(fold(x2, k512), load(p + 32));
        x3 = _mm_xor_si128(fold(x3, k512), load(p + 48));
    }
    __m128i x = _mm_xor_si128(fold(x0, k128), x1);
    x = _mm_xor_si128(fold(x, k128), x2);
    x = _mm_xor_si128(fold(x, k128), x3);
    for (; n >= 16; p += 16, n -= 16) x = _mm_xor_si128(fold(x, k128), load(p));
    alignas(16) uint8_t last[16];
    _mm_store_si128(reinterpret_cast<__m128i*>(last), x);
    return crc32_zlib(crc32_zlib(0xFFFFFFFFu, last, 16), p, n);
}

bool have_clmul() {
    static const bool yes = __builtin_cpu_supports("pclmul") && __builtin_cpu_supports("sse4.1");
    return yes;
}
#endif

}  // namespace

uint32_t crc32_update(uint32_t crc, const void* data, size_t n) {
    const auto* p = static_cast<const uint8_t*>(data);
#if defined(__x86_64__) && defined(__GNUC__)
    if (n >= 64 && have_clmul()) return crc32_clmul(crc, p, n);
#endif
    return crc32_zlib(crc, p, n);
}

// zlib's CRC-32 alone (for tests of the fast path).
uint32_t crc32_reference(uint32_t crc, const void* data, size_t n) {
    return crc32_zlib(crc, static_cast<const uint8_t*>(data), n);
}

bool looks_like_zip(const ByteSource& src) {
    if (src.size() < 4) return false;
    uint8_t m[4];
    src.read(0, m, 4, "magic");
    const uint32_t sig = le32(m);
    return sig == kLocalSig || sig == kEocdSig;
}

ZipArchive::ZipArchive(ByteSource src, const ZipLimits& limits) : src_(std::move(src)) {
    const std::string& L = src_.label();
    const uint64_t size = src_.size();
    RPF_CHECK(size >= kEocd, L, ": not a ZIP archive (", size, " bytes; too short)");

    // End of central directory: the last EOCD signature within the comment window whose
    // comment length reaches exactly the end of the file (a signature inside a comment or in
    // stored data that does not fit is skipped).
    const uint64_t window = std::min<uint64_t>(size, kEocd + 0xFFFF);
    std::vector<uint8_t> tail = src_.read_vec(size - window, window, "end of central directory");
    int64_t eocd_at = -1;
    for (int64_t i = static_cast<int64_t>(window - kEocd); i >= 0; --i)
        if (le32(&tail[i]) == kEocdSig &&
            static_cast<uint64_t>(i) + kEocd + le16(&tail[i + 20]) == window) {
            eocd_at = i;
            break;
        }
    RPF_CHECK(eocd_at >= 0, L,
              ": not a ZIP archive or truncated (no end-of-central-directory record in the last ",
              window, " bytes)");
    const uint8_t* e = &tail[eocd_at];
    const uint64_t eocd_off = size - window + static_cast<uint64_t>(eocd_at);
    uint64_t disk = le16(e + 4), cd_disk = le16(e + 6), n_disk = le16(e + 8),
             n_total = le16(e + 10);
    uint64_t cd_size = le32(e + 12), cd_off = le32(e + 16);
    uint64_t cd_limit = eocd_off;  // the central directory ends before this

    // ZIP64: a locator right before the EOCD points at the ZIP64 EOCD record.
    if (eocd_off >= kZip64Locator) {
        uint8_t loc[kZip64Locator];
        src_.read(eocd_off - kZip64Locator, loc, kZip64Locator, "ZIP64 locator");
        if (le32(loc) == kZip64LocatorSig) {
            const uint64_t rec_off = le64(loc + 8);
            RPF_CHECK(le32(loc + 4) == 0 && le32(loc + 16) <= 1, L,
                      ": multi-disk ZIP archives are not supported");
            RPF_CHECK(rec_off <= eocd_off - kZip64Locator &&
                          eocd_off - kZip64Locator - rec_off >= kZip64Eocd,
                      L, ": ZIP64 end-of-central-directory offset ", rec_off,
                      " is outside the archive (corrupt)");
            uint8_t r[kZip64Eocd];
            src_.read(rec_off, r, kZip64Eocd, "ZIP64 end of central directory");
            RPF_CHECK(le32(r) == kZip64EocdSig, L,
                      ": no ZIP64 end-of-central-directory record at offset ", rec_off,
                      " (corrupt)");
            disk = le32(r + 16), cd_disk = le32(r + 20);
            n_disk = le64(r + 24), n_total = le64(r + 32);
            cd_size = le64(r + 40), cd_off = le64(r + 48);
            cd_limit = rec_off;
        }
    }
    RPF_CHECK(disk == 0 && cd_disk == 0 && n_disk == n_total, L,
              ": multi-disk ZIP archives are not supported");
    RPF_CHECK(n_total <= limits.max_entries, L, ": ", n_total, " entries (limit ",
              limits.max_entries, ")");
    RPF_CHECK(cd_size <= limits.max_central_directory_bytes, L, ": central directory of ", cd_size,
              " bytes (limit ", limits.max_central_directory_bytes, ")");
    RPF_CHECK(cd_off <= cd_limit && cd_size <= cd_limit - cd_off, L, ": central directory [",
              cd_off, ", +", cd_size, ") does not end before offset ", cd_limit,
              " (truncated or corrupt)");
    RPF_CHECK(n_total * kCentralHeader <= cd_size, L, ": central directory of ", cd_size,
              " bytes cannot hold ", n_total, " entries (corrupt)");

    std::vector<uint8_t> cd = src_.read_vec(cd_off, cd_size, "central directory");
    entries_.reserve(n_total);
    size_t pos = 0;
    for (uint64_t k = 0; k < n_total; ++k) {
        RPF_CHECK(pos + kCentralHeader <= cd.size() && le32(&cd[pos]) == kCentralSig, L,
                  ": central directory entry ", k, " at offset ", cd_off + pos,
                  " has no valid header (corrupt)");
        const uint8_t* h = &cd[pos];
        ZipEntry z;
        z.flags = le16(h + 8);
        z.method = le16(h + 10);
        z.crc32 = le32(h + 16);
        z.compressed_size = le32(h + 20);
        z.size = le32(h + 24);
        const size_t nlen = le16(h + 28), xlen = le16(h + 30), clen = le16(h + 32);
        uint64_t disk_start = le16(h + 34);
        z.local_header_offset = le32(h + 42);
        RPF_CHECK(pos + kCentralHeader + nlen + xlen + clen <= cd.size(), L,
                  ": central directory entry ", k, " at offset ", cd_off + pos,
                  " runs past the directory (corrupt)");
        z.name.assign(reinterpret_cast<const char*>(h + kCentralHeader), nlen);
        // ZIP64 extra field: 64-bit values for exactly the 32-bit fields that hold 0xFFFFFFFF.
        const uint8_t* x = h + kCentralHeader + nlen;
        for (size_t q = 0; q + 4 <= xlen;) {
            const uint16_t id = le16(x + q), len = le16(x + q + 2);
            RPF_CHECK(q + 4 + len <= xlen, L, ": entry '", z.name,
                      "': extra field runs past its end (corrupt)");
            if (id == 0x0001) {
                size_t f = q + 4;
                auto take = [&](uint64_t& v, const char* what) {
                    RPF_CHECK(f + 8 <= q + 4 + len, L, ": entry '", z.name,
                              "': ZIP64 extra field lacks the ", what, " (corrupt)");
                    v = le64(x + f);
                    f += 8;
                };
                if (z.size == 0xFFFFFFFFu) take(z.size, "size");
                if (z.compressed_size == 0xFFFFFFFFu) take(z.compressed_size, "compressed size");
                if (z.local_header_offset == 0xFFFFFFFFu) take(z.local_header_offset, "offset");
                if (disk_start == 0xFFFFu) {
                    RPF_CHECK(f + 4 <= q + 4 + len, L, ": entry '", z.name,
                              "': ZIP64 extra field lacks the disk (corrupt)");
                    disk_start = le32(x + f);
                }
            }
            q += 4 + len;
        }
        pos += kCentralHeader + nlen + xlen + clen;
        RPF_CHECK(disk_start == 0, L, ": entry '", z.name, "' is on another disk");
        RPF_CHECK((z.flags & 1u) == 0, L, ": entry '", z.name, "' is encrypted");
        RPF_CHECK(!z.name.empty(), L, ": entry ", k, " has an empty name (corrupt)");
        RPF_CHECK(z.method != 0 || z.compressed_size == z.size, L, ": stored entry '", z.name,
                  "' has compressed size ", z.compressed_size, " != size ", z.size, " (corrupt)");

        // The local header gives where the data start (its extra field holds torch's padding).
        RPF_CHECK(z.local_header_offset <= cd_off && cd_off - z.local_header_offset >= kLocalHeader,
                  L, ": entry '", z.name, "': local header offset ", z.local_header_offset,
                  " is not before the central directory (corrupt)");
        uint8_t lh[kLocalHeader];
        src_.read(z.local_header_offset, lh, kLocalHeader, "local header");
        RPF_CHECK(le32(lh) == kLocalSig, L, ": entry '", z.name, "': no local header at offset ",
                  z.local_header_offset, " (corrupt)");
        const uint64_t lnlen = le16(lh + 26), lxlen = le16(lh + 28);
        RPF_CHECK(lnlen == nlen, L, ": entry '", z.name, "': local header at offset ",
                  z.local_header_offset, " names ", lnlen, " bytes, the directory ", nlen,
                  " (corrupt)");
        z.data_offset = z.local_header_offset + kLocalHeader + lnlen + lxlen;
        RPF_CHECK(z.data_offset <= cd_off && z.compressed_size <= cd_off - z.data_offset, L,
                  ": entry '", z.name, "': data [", z.data_offset, ", +", z.compressed_size,
                  ") run into the central directory at ", cd_off, " (truncated or corrupt)");
        std::string lname(lnlen, '\0');
        src_.read(z.local_header_offset + kLocalHeader, lname.data(), lnlen, "local header name");
        RPF_CHECK(lname == z.name, L, ": entry '", z.name, "': local header at offset ",
                  z.local_header_offset, " names '", lname, "' (corrupt)");
        RPF_CHECK(index_.emplace(z.name, entries_.size()).second, L, ": entry '", z.name,
                  "' appears twice");
        entries_.push_back(std::move(z));
    }
}

const ZipEntry* ZipArchive::find(const std::string& name) const {
    auto it = index_.find(name);
    return it == index_.end() ? nullptr : &entries_[it->second];
}

void ZipArchive::require_stored(const ZipEntry& e) const {
    RPF_CHECK(e.method == 0, label(), ": entry '", e.name, "' is compressed (method ", e.method,
              "); torch.save stores entries uncompressed and this reader does not inflate");
}

void ZipArchive::check_crc(const ZipEntry& e, const void* data, size_t n) const {
    if (e.crc32 == 0) return;  // not recorded (PyTorch can be told to skip CRCs)
    const uint32_t c = crc32_update(0, data, n);
    RPF_CHECK(c == e.crc32, label(), ": entry '", e.name, "' (", e.size, " bytes at offset ",
              e.data_offset, ") fails its CRC-32 check (corrupt file)");
}

std::vector<uint8_t> ZipArchive::read(const ZipEntry& e, uint64_t max_bytes) const {
    require_stored(e);
    RPF_CHECK(e.size <= max_bytes, label(), ": entry '", e.name, "' has ", e.size, " bytes (limit ",
              max_bytes, ")");
    std::vector<uint8_t> v = src_.read_vec(e.data_offset, e.size, "entry data");
    check_crc(e, v.data(), v.size());
    return v;
}

void ZipArchive::read_range(const ZipEntry& e, uint64_t offset, void* dst, size_t n) const {
    require_stored(e);
    RPF_CHECK(offset <= e.size && n <= e.size - offset, label(), ": entry '", e.name, "': ", n,
              " bytes at ", offset, " run past its ", e.size, " bytes");
    src_.read(e.data_offset + offset, dst, n, "entry data");
}

}  // namespace rpf::io
