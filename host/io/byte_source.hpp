// Random-access bytes for the format readers of host/io: a file read with pread (never mapped,
// so reading a 357 MB checkpoint does not count its pages against the process's memory) or a
// buffer in memory (tests, fuzzing). Every read is bounds-checked and throws rpf::Error naming
// the source, the offset and the size; short reads and EINTR are retried.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace rpf::io {

class ByteSource {
public:
    ByteSource() = default;
    // Opens `path` read-only; throws "<path>: cannot open: <reason>" (also for a directory).
    static ByteSource open_file(const std::string& path);
    // Wraps bytes already in memory; `label` names them in errors.
    static ByteSource from_memory(std::shared_ptr<const std::vector<uint8_t>> bytes,
                                  std::string label);
    static ByteSource from_memory(std::vector<uint8_t> bytes, std::string label);

    uint64_t size() const { return size_; }
    const std::string& label() const { return label_; }
    bool valid() const { return fd_ || mem_; }

    // Reads exactly n bytes at `offset` into dst; throws when [offset, offset + n) leaves the
    // source ("<label>: <what>: N bytes at offset X run past the end (size S)") or on I/O errors.
    void read(uint64_t offset, void* dst, size_t n, const char* what = "read") const;
    std::vector<uint8_t> read_vec(uint64_t offset, size_t n, const char* what = "read") const;
    // Whether [offset, offset + n) lies inside the source (overflow-safe).
    bool contains(uint64_t offset, uint64_t n) const {
        return offset <= size_ && n <= size_ - offset;
    }

private:
    struct Fd;
    std::shared_ptr<Fd> fd_;
    std::shared_ptr<const std::vector<uint8_t>> mem_;
    uint64_t size_ = 0;
    std::string label_;
};

// Writes a file atomically as it streams: the bytes go to temp_path_beside(path)
// (host/file_io.hpp), are fsync'd, then renamed over `path`. On any error (including an exception
// thrown between open and commit) the temporary file is removed and `path` is left as it was.
class AtomicFile {
public:
    explicit AtomicFile(const std::string& path);
    ~AtomicFile();  // removes the temporary file unless commit() succeeded
    AtomicFile(const AtomicFile&) = delete;
    AtomicFile& operator=(const AtomicFile&) = delete;

    void write(const void* data, size_t n);
    // Flush, fsync, close and rename into place.
    void commit();
    const std::string& path() const { return path_; }
    uint64_t written() const { return written_; }

private:
    std::string path_, tmp_;
    int fd_ = -1;
    bool committed_ = false;
    uint64_t written_ = 0;
};

}  // namespace rpf::io
