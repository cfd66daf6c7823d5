// Small file helpers shared by every layer (rpf_base: no OpenCL): whole-or-nothing writes (a
// temporary file beside the target, then rename, so a reader never sees a half-written file
// and a failed write leaves the old one), unique temporary names for writers that create the
// file themselves (HDF5, dataset folders), and an existence check.
#pragma once
#include <cstddef>
#include <optional>
#include <string>

namespace rpf {

// "<path>.tmp.<pid>.<n>.<r>": in the same folder as `path` (so rename is atomic), unique to
// this process and call (r is drawn once per process, for caches shared between machines).
std::string temp_path_beside(const std::string& path);

// Renames `tmp` over `path`; on failure removes `tmp` (a file or a folder) and returns the
// problem ("cannot rename ... into place: <strerror>"). nullopt on success.
std::optional<std::string> try_rename_into_place(const std::string& tmp, const std::string& path);

// Writes `size` bytes to `path` whole or not at all (temp_path_beside, then rename); `sync`
// flushes the data to the disk (fsync) before the rename, as checkpoints want. Returns the
// problem on failure (`path` untouched, no temporary left), nullopt on success. The folder of
// `path` must exist.
std::optional<std::string> try_write_file_atomic(const std::string& path, const void* data,
                                                 size_t size, bool sync = false);
// The same, throwing rpf::Error "<path>: <problem>".
void write_file_atomic(const std::string& path, const void* data, size_t size, bool sync = false);
inline void write_file_atomic(const std::string& path, const std::string& bytes,
                              bool sync = false) {
    write_file_atomic(path, bytes.data(), bytes.size(), sync);
}

// True when `path` names an existing file or folder (never throws).
bool path_exists(const std::string& path);

}  // namespace rpf
