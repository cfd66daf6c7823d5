// Whole-or-nothing file writes and temporary names (see file_io.hpp).
#include "host/file_io.hpp"

#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>

#include "host/error.hpp"

namespace rpf {

std::string temp_path_beside(const std::string& path) {
    static const unsigned r = std::random_device{}() & 0xffffffu;
    static std::atomic<unsigned> counter{0};
    return path + ".tmp." + std::to_string(::getpid()) + "." +
           std::to_string(counter.fetch_add(1)) + "." + std::to_string(r);
}

std::optional<std::string> try_rename_into_place(const std::string& tmp, const std::string& path) {
    if (std::rename(tmp.c_str(), path.c_str()) == 0) return std::nullopt;
    const int e = errno;
    std::error_code ec;
    std::filesystem::remove_all(tmp, ec);
    return "cannot rename the temporary '" + tmp + "' into place: " + std::strerror(e);
}

std::optional<std::string> try_write_file_atomic(const std::string& path, const void* data,
                                                 size_t size, bool sync) {
    const std::string tmp = temp_path_beside(path);
    std::FILE* f = std::fopen(tmp.c_str(), "wb");
    if (!f) return "cannot create the temporary file '" + tmp + "': " + std::strerror(errno);
    bool ok = size == 0 || std::fwrite(data, 1, size, f) == size;
    ok = ok && std::fflush(f) == 0;
    ok = ok && (!sync || ::fsync(::fileno(f)) == 0);
    const int saved = ok ? 0 : errno;
    ok = (std::fclose(f) == 0) && ok;
    if (!ok) {
        const int e = saved ? saved : errno;
        std::remove(tmp.c_str());
        return std::string("writing failed (disk full?): ") + std::strerror(e);
    }
    return try_rename_into_place(tmp, path);
}

void write_file_atomic(const std::string& path, const void* data, size_t size, bool sync) {
    if (auto problem = try_write_file_atomic(path, data, size, sync))
        throw Error(path + ": " + *problem);
}

bool path_exists(const std::string& path) {
    struct stat s;
    return ::stat(path.c_str(), &s) == 0;
}

}  // namespace rpf
