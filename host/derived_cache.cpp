// The derived-copy registry of host/derived_cache.hpp: one process-wide map from cl_mem to its
// version and stored copies, under one mutex. Copies are dropped outside the lock (their own
// ~Buffer calls released() and the pool).
#include "host/derived_cache.hpp"

#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <unordered_map>
#include <vector>

#include "host/device.hpp"

namespace rpf::derived_cache {

namespace {

struct Entry {
    uint64_t version = 0;
    std::map<std::string, std::shared_ptr<Buffer>> copies;
};

struct Registry {
    std::mutex mu;
    std::unordered_map<cl_mem, Entry> entries;
};

Registry& registry() {
    static Registry* r = new Registry;  // never destroyed: buffers may outlive static teardown
    return *r;
}

// Moves the copies of `mem` out (to be dropped by the caller after unlocking).
std::vector<std::shared_ptr<Buffer>> take_copies(Entry& e) {
    std::vector<std::shared_ptr<Buffer>> out;
    for (auto& [k, b] : e.copies) out.push_back(std::move(b));
    e.copies.clear();
    return out;
}

}  // namespace

bool enabled() {
    static const bool on = [] {
        const char* s = std::getenv("RPF_DERIVED_CACHE");
        return !(s && !std::strcmp(s, "0"));
    }();
    return on;
}

void mark(cl_mem mem) {
    if (!mem || !enabled()) return;
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mu);
    r.entries.try_emplace(mem);
}

bool marked(cl_mem mem) {
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mu);
    return r.entries.count(mem) != 0;
}

std::shared_ptr<Buffer> find(cl_mem mem, const std::string& key) {
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mu);
    auto it = r.entries.find(mem);
    if (it == r.entries.end()) return nullptr;
    auto c = it->second.copies.find(key);
    return c == it->second.copies.end() ? nullptr : c->second;
}

void store(cl_mem mem, const std::string& key, std::shared_ptr<Buffer> copy) {
    std::shared_ptr<Buffer> old;
    {
        Registry& r = registry();
        std::lock_guard<std::mutex> lock(r.mu);
        auto it = r.entries.find(mem);
        if (it == r.entries.end()) return;
        old = std::move(it->second.copies[key]);
        it->second.copies[key] = std::move(copy);
    }
}

namespace {
// Drops every copy of mem (dropped after unlocking) and counts a write, or forgets mem.
void drop(cl_mem mem, bool forget) {
    std::vector<std::shared_ptr<Buffer>> copies;
    {
        Registry& r = registry();
        std::lock_guard<std::mutex> lock(r.mu);
        auto it = r.entries.find(mem);
        if (it == r.entries.end()) return;
        ++it->second.version;
        copies = take_copies(it->second);
        if (forget) r.entries.erase(it);
    }
}
}  // namespace

void written(cl_mem mem) { drop(mem, false); }

void released(cl_mem mem) { drop(mem, true); }

uint64_t version(cl_mem mem) {
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mu);
    auto it = r.entries.find(mem);
    return it == r.entries.end() ? 0 : it->second.version;
}

size_t entries() {
    Registry& r = registry();
    std::lock_guard<std::mutex> lock(r.mu);
    size_t n = 0;
    for (const auto& [m, e] : r.entries) n += e.copies.size();
    return n;
}

}  // namespace rpf::derived_cache
