// ByteSource (pread or memory) and AtomicFile (temporary file, fsync, rename); see byte_source.hpp.
#include "host/io/byte_source.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "host/error.hpp"
#include "host/file_io.hpp"

namespace rpf::io {

struct ByteSource::Fd {
    int fd = -1;
    ~Fd() {
        if (fd >= 0) ::close(fd);
    }
};

ByteSource ByteSource::open_file(const std::string& path) {
    ByteSource s;
    s.label_ = path;
    auto h = std::make_shared<Fd>();
    h->fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (h->fd < 0) throw Error(path + ": cannot open: " + std::strerror(errno));
    struct stat st;
    if (::fstat(h->fd, &st) != 0) throw Error(path + ": cannot stat: " + std::strerror(errno));
    if (S_ISDIR(st.st_mode)) throw Error(path + ": is a directory, not a file");
    RPF_CHECK(S_ISREG(st.st_mode), path, ": not a regular file");
    s.size_ = static_cast<uint64_t>(st.st_size);
    s.fd_ = std::move(h);
    return s;
}

ByteSource ByteSource::from_memory(std::shared_ptr<const std::vector<uint8_t>> bytes,
                                   std::string label) {
    ByteSource s;
    s.label_ = std::move(label);
    s.size_ = bytes ? bytes->size() : 0;
    s.mem_ = bytes ? std::move(bytes) : std::make_shared<const std::vector<uint8_t>>();
    return s;
}

ByteSource ByteSource::from_memory(std::vector<uint8_t> bytes, std::string label) {
    return from_memory(std::make_shared<const std::vector<uint8_t>>(std::move(bytes)),
                       std::move(label));
}

void ByteSource::read(uint64_t offset, void* dst, size_t n, const char* what) const {
    RPF_CHECK(valid(), "read from an empty byte source");
    RPF_CHECK(contains(offset, n), label_, ": ", what, ": ", n, " bytes at offset ", offset,
              " run past the end (size ", size_, "; truncated file?)");
    if (n == 0) return;
    if (mem_) {
        std::memcpy(dst, mem_->data() + offset, n);
        return;
    }
    auto* p = static_cast<uint8_t*>(dst);
    size_t done = 0;
    while (done < n) {
        ssize_t r = ::pread(fd_->fd, p + done, n - done, static_cast<off_t>(offset + done));
        if (r < 0 && errno == EINTR) continue;
        RPF_CHECK(r >= 0, label_, ": ", what, ": read error at offset ", offset + done, ": ",
                  std::strerror(errno));
        RPF_CHECK(r > 0, label_, ": ", what, ": file ended at offset ", offset + done,
                  " (it shrank while being read?)");
        done += static_cast<size_t>(r);
    }
}

std::vector<uint8_t> ByteSource::read_vec(uint64_t offset, size_t n, const char* what) const {
    RPF_CHECK(contains(offset, n), label_, ": ", what, ": ", n, " bytes at offset ", offset,
              " run past the end (size ", size_, "; truncated file?)");
    std::vector<uint8_t> v(n);
    read(offset, v.data(), n, what);
    return v;
}

AtomicFile::AtomicFile(const std::string& path) : path_(path), tmp_(temp_path_beside(path)) {
    fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd_ < 0)
        throw Error(path + ": cannot create temporary file '" + tmp_ +
                    "': " + std::strerror(errno));
}

AtomicFile::~AtomicFile() {
    if (fd_ >= 0) ::close(fd_);
    if (!committed_) ::unlink(tmp_.c_str());
}

void AtomicFile::write(const void* data, size_t n) {
    RPF_CHECK(fd_ >= 0 && !committed_, path_, ": write after commit");
    const auto* p = static_cast<const uint8_t*>(data);
    size_t done = 0;
    while (done < n) {
        ssize_t w = ::write(fd_, p + done, n - done);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) throw Error(path_ + ": writing failed: " + std::strerror(w < 0 ? errno : EIO));
        done += static_cast<size_t>(w);
    }
    written_ += n;
}

void AtomicFile::commit() {
    RPF_CHECK(fd_ >= 0 && !committed_, path_, ": commit twice");
    if (::fsync(fd_) != 0) throw Error(path_ + ": writing failed: " + std::strerror(errno));
    const int fd = fd_;
    fd_ = -1;
    if (::close(fd) != 0) throw Error(path_ + ": writing failed: " + std::strerror(errno));
    committed_ = true;  // from here the temporary file is try_rename_into_place's to remove
    if (auto problem = try_rename_into_place(tmp_, path_)) throw Error(path_ + ": " + *problem);
}

}  // namespace rpf::io
