// A writer of torch.save files for the tests and the benchmark: a protocol-2 pickle of the
// opcodes torch.save emits and a ZIP of stored entries laid out as PyTorch's writer does (data
// 64-byte aligned by an "FB" extra field of 'Z' padding, caffe2/serialize/inline_container.cc).
// It builds what the fixtures of scripts/make_ckpt_fixtures.py cannot hold: files of the official
// size (rpf-bench ckpt), official shapes as stride-0 views of a tiny storage, hostile pickles.
#pragma once
#include <cstdint>
#include <cstring>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "host/io/zip.hpp"

namespace rpf::test {

class PickleWriter {
public:
    std::vector<uint8_t> bytes;

    PickleWriter& op(uint8_t o) { return raw(&o, 1); }
    PickleWriter& raw(const void* p, size_t n) {
        const auto* b = static_cast<const uint8_t*>(p);
        bytes.insert(bytes.end(), b, b + n);
        return *this;
    }
    PickleWriter& le(uint64_t v, int n) {
        for (int i = 0; i < n; ++i) op(static_cast<uint8_t>(v >> (8 * i)));
        return *this;
    }
    PickleWriter& proto() { return op(0x80).op(2); }
    PickleWriter& mark() { return op('('); }
    PickleWriter& none() { return op('N'); }
    PickleWriter& boolean(bool b) { return op(b ? 0x88 : 0x89); }
    PickleWriter& integer(int64_t v) {
        if (v >= 0 && v < 256) return op('K').le(static_cast<uint64_t>(v), 1);
        if (v >= 0 && v < 65536) return op('M').le(static_cast<uint64_t>(v), 2);
        if (v >= INT32_MIN && v <= INT32_MAX) return op('J').le(static_cast<uint32_t>(v), 4);
        return op(0x8a).op(8).le(static_cast<uint64_t>(v), 8);
    }
    PickleWriter& real(double d) {
        uint64_t b;
        std::memcpy(&b, &d, 8);
        op('G');
        for (int i = 7; i >= 0; --i) op(static_cast<uint8_t>(b >> (8 * i)));
        return *this;
    }
    PickleWriter& str(const std::string& s) {
        op('X').le(s.size(), 4);
        return raw(s.data(), s.size());
    }
    PickleWriter& global(const std::string& module, const std::string& name) {
        op('c');
        raw(module.data(), module.size()).op('\n');
        return raw(name.data(), name.size()).op('\n');
    }
    PickleWriter& tuple() { return op('t'); }  // from the mark
    PickleWriter& empty_dict() { return op('}'); }
    PickleWriter& empty_list() { return op(']'); }
    PickleWriter& empty_tuple() { return op(')'); }
    PickleWriter& setitems() { return op('u'); }  // from the mark
    PickleWriter& appends() { return op('e'); }
    PickleWriter& reduce() { return op('R'); }
    PickleWriter& binpersid() { return op('Q'); }
    PickleWriter& stop() { return op('.'); }
    PickleWriter& int_tuple(const std::vector<int64_t>& v) {
        mark();
        for (int64_t x : v) integer(x);
        return tuple();
    }
    // torch._utils._rebuild_tensor_v2(('storage', torch.<type>, key, 'cpu', numel), offset,
    // size, stride, False, OrderedDict())
    PickleWriter& tensor(const std::string& storage_type, const std::string& key, int64_t numel,
                         int64_t offset, const std::vector<int64_t>& size,
                         const std::vector<int64_t>& stride) {
        global("torch._utils", "_rebuild_tensor_v2");
        mark();
        mark().str("storage").global("torch", storage_type).str(key).str("cpu").integer(numel);
        tuple().binpersid();
        integer(offset).int_tuple(size).int_tuple(stride).boolean(false);
        global("collections", "OrderedDict").empty_tuple().reduce();
        return tuple().reduce();
    }
};

// Stored entries, torch's layout. `out` receives the archive bytes in order.
class ZipWriter {
public:
    explicit ZipWriter(std::function<void(const void*, size_t)> out) : out_(std::move(out)) {}

    void add(const std::string& name, const void* data, size_t n) {
        begin(name, n, io::crc32_update(0, data, n));
        put(data, n);
    }
    // An entry whose bytes come in pieces (the CRC must be known up front).
    void begin(const std::string& name, uint64_t size, uint32_t crc) {
        Entry e{name, crc, size, pos_};
        const uint64_t start = pos_ + 30 + name.size() + 4;
        const uint64_t pad = (64 - start % 64) % 64;
        std::vector<uint8_t> h;
        le(h, 0x04034b50, 4), le(h, 20, 2), le(h, 0, 2), le(h, 0, 2), le(h, 0, 2), le(h, 0x21, 2);
        le(h, crc, 4), le(h, size, 4), le(h, size, 4), le(h, name.size(), 2), le(h, 4 + pad, 2);
        h.insert(h.end(), name.begin(), name.end());
        h.push_back('F'), h.push_back('B'), le(h, pad, 2);
        h.insert(h.end(), pad, 'Z');
        put(h.data(), h.size());
        entries_.push_back(e);
    }
    void put(const void* data, size_t n) {
        out_(data, n);
        pos_ += n;
    }
    void finish() {
        const uint64_t cd = pos_;
        std::vector<uint8_t> h;
        for (const Entry& e : entries_) {
            le(h, 0x02014b50, 4), le(h, 20, 2), le(h, 20, 2), le(h, 0, 2), le(h, 0, 2);
            le(h, 0, 2), le(h, 0x21, 2), le(h, e.crc, 4), le(h, e.size, 4), le(h, e.size, 4);
            le(h, e.name.size(), 2), le(h, 0, 2), le(h, 0, 2), le(h, 0, 2), le(h, 0, 2);
            le(h, 0, 4), le(h, e.offset, 4);
            h.insert(h.end(), e.name.begin(), e.name.end());
        }
        const uint64_t cd_size = h.size();
        le(h, 0x06054b50, 4), le(h, 0, 2), le(h, 0, 2), le(h, entries_.size(), 2);
        le(h, entries_.size(), 2), le(h, cd_size, 4), le(h, cd, 4), le(h, 0, 2);
        put(h.data(), h.size());
    }

private:
    struct Entry {
        std::string name;
        uint32_t crc;
        uint64_t size, offset;
    };
    static void le(std::vector<uint8_t>& v, uint64_t x, int n) {
        for (int i = 0; i < n; ++i) v.push_back(static_cast<uint8_t>(x >> (8 * i)));
    }
    std::function<void(const void*, size_t)> out_;
    std::vector<Entry> entries_;
    uint64_t pos_ = 0;
};

// {"state_dict": OrderedDict(name -> tensor), "epoch": 7, "global_step": 70} as torch.save
// writes it: storage "<i>" for tensor i unless `shared`, where every tensor is a stride-0 view
// of one element of the storage named after its type ("FloatStorage", "LongStorage", ...).
struct WriterTensor {
    std::string name;
    std::vector<int64_t> shape;
    std::string storage_type = "FloatStorage";
};

inline std::vector<int64_t> row_major_strides(const std::vector<int64_t>& shape) {
    std::vector<int64_t> st(shape.size(), 1);
    for (size_t i = shape.size(); i-- > 1;) st[i - 1] = st[i] * shape[i];
    return st;
}

inline PickleWriter state_dict_pickle(const std::vector<WriterTensor>& tensors, bool shared,
                                      bool bare = false) {  // bare: the state_dict alone
    PickleWriter p;
    p.proto();
    if (!bare) {
        p.empty_dict().mark().str("epoch").integer(7).str("global_step").integer(70);
        p.str("state_dict");
    }
    p.global("collections", "OrderedDict").empty_tuple().reduce().mark();
    for (size_t i = 0; i < tensors.size(); ++i) {
        const WriterTensor& t = tensors[i];
        int64_t n = 1;
        for (int64_t d : t.shape) n *= d;
        p.str(t.name);
        if (shared)
            p.tensor(t.storage_type, t.storage_type, 1, 0, t.shape,
                     std::vector<int64_t>(t.shape.size(), 0));
        else p.tensor(t.storage_type, std::to_string(i), n, 0, t.shape, row_major_strides(t.shape));
    }
    p.setitems();
    if (!bare) p.setitems();
    p.stop();
    return p;
}

}  // namespace rpf::test
