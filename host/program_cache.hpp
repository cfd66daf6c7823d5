// On-disk cache of compiled OpenCL program binaries. The key is SHA-256 over the final source,
// the build options, the device name, the driver version, the platform version and the cache
// format version. Writes are atomic (temporary file, then rename); a missing, truncated or
// rejected entry falls back to a build from source. RPF_CL_CACHE_DIR picks the folder
// (default $XDG_CACHE_HOME/rpf-cl or ~/.cache/rpf-cl); RPF_CL_CACHE_DIR=off disables it.
// Beside the binaries, a manifest per device lists the programs built on it, so that
// `rpf devices --warm` (Device::prebuild) can rebuild them all in parallel ahead of time.
#pragma once
#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace rpf {

std::string sha256_hex(const std::string& data);

class ProgramCache {
public:
    ProgramCache();                          // reads RPF_CL_CACHE_DIR
    explicit ProgramCache(std::string dir);  // "" or "off": disabled
    bool enabled() const { return !dir_.empty(); }
    const std::string& dir() const { return dir_; }

    static std::string key(const std::string& source, const std::string& options,
                           const std::string& device_name, const std::string& driver_version,
                           const std::string& platform_version);
    std::optional<std::vector<unsigned char>> load(const std::string& key) const;
    // Best effort: a cache that cannot be written is not an error (returns false).
    bool store(const std::string& key, const std::vector<unsigned char>& binary) const;
    std::string path_for(const std::string& key) const;

    // The manifest of programs built on one device (device_key: see device_key()), one
    // "family<TAB>options" line each: note_program appends a pair once (best effort, atomic
    // appends), programs() lists them without duplicates.
    static std::string device_key(const std::string& device_name, const std::string& driver_version,
                                  const std::string& platform_version);
    void note_program(const std::string& device_key, const std::string& family,
                      const std::string& options) const;
    std::vector<std::pair<std::string, std::string>> programs(const std::string& device_key) const;

    // The launch manifest of one device: one line per kernel launch variant (program, kernel,
    // local size, grid class: see Device::new_launch_variants) ever launched on this cache.
    // Returns true when `line` was in neither the manifest (as read at this process's first
    // use) nor noted by this process before, and appends it (best effort). With the cache
    // off, only this process's earlier notes count.
    bool note_launch(const std::string& device_key, const std::string& line) const;

private:
    std::string dir_;
};

}  // namespace rpf
