// Device copies derived from a buffer's contents (the GEMM's packed B panels of a weight), kept
// until the buffer is written or goes back to its pool, so that a weight is repacked once per
// update instead of on every call.
//
// Only buffers marked as cacheable get entries (ParamStore::add marks every parameter). Every
// write path of this code base drops them: Device::write / copy / fill_zero, Tensor::copy_from
// and the optimizer step (ops::adamw_step) call written(), and ~Buffer calls released() (the
// pool hands the same cl_mem out again). A kernel of your own that writes a marked buffer in
// place must call written() too. RPF_DERIVED_CACHE=0 turns the cache off (every call repacks).
#pragma once
#include <CL/cl.h>

#include <cstdint>
#include <memory>
#include <string>

namespace rpf {

class Buffer;

namespace derived_cache {

bool enabled();         // false when RPF_DERIVED_CACHE=0
void mark(cl_mem mem);  // the buffer's derived copies may be cached
bool marked(cl_mem mem);
// The derived copy stored under `key` for `mem`, or null (not marked, not stored, or stale).
std::shared_ptr<Buffer> find(cl_mem mem, const std::string& key);
// Stores `copy` for `mem` (only when marked; otherwise a no-op).
void store(cl_mem mem, const std::string& key, std::shared_ptr<Buffer> copy);
void written(cl_mem mem);      // drops every copy of mem; its version goes up by one
void released(cl_mem mem);     // drops the mark and every copy
uint64_t version(cl_mem mem);  // writes seen since the mark (0 when not marked)
size_t entries();              // stored copies, all buffers (tests, bench)

}  // namespace derived_cache
}  // namespace rpf
