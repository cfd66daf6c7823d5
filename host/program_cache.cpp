// SHA-256 (FIPS 180-4) and the on-disk program binary cache. An entry is the file
// "<key>.bin" = 8-byte magic "RPFCLBN1", 8-byte little-endian length, the binary, and the
// binary's SHA-256 in hex (64 bytes), so truncated or corrupted entries are detected.
#include "host/program_cache.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <map>
#include <mutex>
#include <set>
#include <sstream>

#include "host/env.hpp"
#include "host/file_io.hpp"

namespace rpf {

namespace {
constexpr std::array<uint32_t, 64> kSha256K = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};
inline uint32_t rotr(uint32_t x, int n) { return (x >> n) | (x << (32 - n)); }
constexpr char kMagic[8] = {'R', 'P', 'F', 'C', 'L', 'B', 'N', '1'};
constexpr const char* kCacheFormatVersion = "rpf-cl program cache v1";
}  // namespace

std::string sha256_hex(const std::string& data) {
    uint32_t h[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                     0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    std::string msg = data;
    uint64_t bit_len = static_cast<uint64_t>(data.size()) * 8;
    msg.push_back(static_cast<char>(0x80));
    while (msg.size() % 64 != 56) msg.push_back(0);
    for (int i = 7; i >= 0; --i) msg.push_back(static_cast<char>((bit_len >> (8 * i)) & 0xff));
    for (size_t off = 0; off < msg.size(); off += 64) {
        uint32_t w[64];
        for (int i = 0; i < 16; ++i) {
            const auto* p = reinterpret_cast<const unsigned char*>(msg.data() + off + 4 * i);
            w[i] = (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3];
        }
        for (int i = 16; i < 64; ++i) {
            uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
            uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16] + s0 + w[i - 7] + s1;
        }
        uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4], f = h[5], g = h[6], hh = h[7];
        for (int i = 0; i < 64; ++i) {
            uint32_t S1 = rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25);
            uint32_t ch = (e & f) ^ (~e & g);
            uint32_t t1 = hh + S1 + ch + kSha256K[i] + w[i];
            uint32_t S0 = rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22);
            uint32_t maj = (a & b) ^ (a & c) ^ (b & c);
            uint32_t t2 = S0 + maj;
            hh = g, g = f, f = e, e = d + t1, d = c, c = b, b = a, a = t1 + t2;
        }
        h[0] += a, h[1] += b, h[2] += c, h[3] += d, h[4] += e, h[5] += f, h[6] += g, h[7] += hh;
    }
    char out[65];
    for (int i = 0; i < 8; ++i) std::snprintf(out + 8 * i, 9, "%08x", h[i]);
    return std::string(out, 64);
}

static std::string default_cache_dir() {
    if (const auto dir = env::text(env::Knob::kClCacheDir)) return *dir == "off" ? "" : *dir;
    if (const char* xdg = std::getenv("XDG_CACHE_HOME"); xdg && *xdg)
        return std::string(xdg) + "/rpf-cl";
    if (const char* home = std::getenv("HOME"); home && *home)
        return std::string(home) + "/.cache/rpf-cl";
    return "";
}

static bool make_dirs(const std::string& dir) {
    std::string cur;
    std::stringstream ss(dir);
    std::string part;
    if (!dir.empty() && dir[0] == '/') cur = "/";
    while (std::getline(ss, part, '/')) {
        if (part.empty()) continue;
        cur += part + "/";
        if (mkdir(cur.c_str(), 0755) != 0 && errno != EEXIST) return false;
    }
    return true;
}

ProgramCache::ProgramCache() : dir_(default_cache_dir()) {}
ProgramCache::ProgramCache(std::string dir) : dir_(dir == "off" ? "" : std::move(dir)) {}

std::string ProgramCache::key(const std::string& source, const std::string& options,
                              const std::string& device_name, const std::string& driver_version,
                              const std::string& platform_version) {
    std::string blob;
    for (const std::string* s :
         {&source, &options, &device_name, &driver_version, &platform_version}) {
        blob += std::to_string(s->size()) + ":" + *s + "\n";
    }
    blob += kCacheFormatVersion;
    return sha256_hex(blob);
}

std::string ProgramCache::path_for(const std::string& key) const {
    return dir_ + "/" + key + ".bin";
}

std::optional<std::vector<unsigned char>> ProgramCache::load(const std::string& key) const {
    if (!enabled()) return std::nullopt;
    std::ifstream in(path_for(key), std::ios::binary);
    if (!in) return std::nullopt;
    char magic[8];
    uint64_t len = 0;
    if (!in.read(magic, 8) || std::memcmp(magic, kMagic, 8) != 0) return std::nullopt;
    unsigned char lb[8];
    if (!in.read(reinterpret_cast<char*>(lb), 8)) return std::nullopt;
    for (int i = 7; i >= 0; --i) len = (len << 8) | lb[i];
    if (len == 0 || len > (1ull << 31)) return std::nullopt;
    std::vector<unsigned char> bin(len);
    if (!in.read(reinterpret_cast<char*>(bin.data()), static_cast<std::streamsize>(len)))
        return std::nullopt;
    char digest[64];
    if (!in.read(digest, 64)) return std::nullopt;
    std::string actual = sha256_hex(std::string(bin.begin(), bin.end()));
    if (actual != std::string(digest, 64)) return std::nullopt;
    return bin;
}

bool ProgramCache::store(const std::string& key, const std::vector<unsigned char>& bin) const {
    if (!enabled() || bin.empty()) return false;
    if (!make_dirs(dir_)) return false;
    // magic, u64 little-endian length, the binary, its SHA-256 in hex (load() checks each)
    std::string entry(kMagic, 8);
    const uint64_t len = bin.size();
    for (int i = 0; i < 8; ++i) entry.push_back(static_cast<char>((len >> (8 * i)) & 0xff));
    entry.append(reinterpret_cast<const char*>(bin.data()), bin.size());
    entry += sha256_hex(std::string(bin.begin(), bin.end()));
    return !try_write_file_atomic(path_for(key), entry.data(), entry.size());
}

std::string ProgramCache::device_key(const std::string& device_name,
                                     const std::string& driver_version,
                                     const std::string& platform_version) {
    return sha256_hex(device_name + "\n" + driver_version + "\n" + platform_version).substr(0, 16);
}

static std::string manifest_path(const std::string& dir, const std::string& device_key) {
    return dir + "/programs-" + device_key + ".txt";
}

std::vector<std::pair<std::string, std::string>> ProgramCache::programs(
    const std::string& device_key) const {
    std::vector<std::pair<std::string, std::string>> out;
    if (!enabled()) return out;
    std::ifstream in(manifest_path(dir_, device_key));
    std::string line;
    std::set<std::string> seen;
    while (std::getline(in, line)) {
        const size_t tab = line.find('\t');
        if (tab == std::string::npos || tab == 0 || !seen.insert(line).second) continue;
        out.emplace_back(line.substr(0, tab), line.substr(tab + 1));
    }
    return out;
}

static std::string launch_manifest_path(const std::string& dir, const std::string& device_key) {
    return dir + "/launches-" + device_key + ".txt";
}

// The lines of one manifest this process knows: the file's, read at its first use here, and
// those noted since. Returns true when `line` is new, and then appends it to the file (best
// effort). An empty `path` keeps the set in this process only (the cache is off); `set_key`
// tells the manifests apart.
static bool note_manifest_line(const std::string& set_key, const std::string& dir,
                               const std::string& path, const std::string& line) {
    static std::mutex mu;
    static std::map<std::string, std::set<std::string>> known;
    std::lock_guard<std::mutex> lock(mu);
    auto [it, first_use] = known.try_emplace(set_key);
    if (first_use && !path.empty()) {
        std::ifstream in(path);
        for (std::string l; std::getline(in, l);)
            if (!l.empty()) it->second.insert(l);
    }
    if (!it->second.insert(line).second) return false;
    if (!path.empty() && make_dirs(dir)) {
        // One write(2) of one short line with O_APPEND: concurrent processes do not interleave.
        const std::string text = line + "\n";
        const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) {
            const ssize_t n = ::write(fd, text.data(), text.size());
            (void)n;
            ::close(fd);
        }
    }
    return true;
}

bool ProgramCache::note_launch(const std::string& device_key, const std::string& line) const {
    if (line.find('\n') != std::string::npos) return false;
    const std::string path = enabled() ? launch_manifest_path(dir_, device_key) : "";
    return note_manifest_line("launches\n" + path + "\n" + device_key, dir_, path, line);
}

void ProgramCache::note_program(const std::string& device_key, const std::string& family,
                                const std::string& options) const {
    if (!enabled() || options.find('\n') != std::string::npos) return;
    const std::string path = manifest_path(dir_, device_key);
    note_manifest_line("programs\n" + path, dir_, path, family + "\t" + options);
}

}  // namespace rpf
