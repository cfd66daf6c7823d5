// torch.save reader: container, persistent ids, tensor records, reads (see torch_file.hpp).
#include "host/io/torch_file.hpp"

#include <algorithm>
#include <cstring>

#include "host/error.hpp"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "torch_file.cpp assumes a little-endian host"
#endif

namespace rpf::io {

namespace {

// The legacy format starts with pickle.dumps(0x1950a86a20f9469cfc6c, protocol=2).
constexpr uint8_t kLegacyMagic[] = {0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c,
                                    0x46, 0xf9, 0x20, 0x6a, 0xa8, 0x50, 0x19};

struct DtypeName {
    const char* storage;  // torch.<X>Storage
    const char* dtype;    // torch.<dtype> (first alias)
    const char* alias;
    const char* st;  // safetensors
    size_t size;
};
constexpr DtypeName kDtypes[] = {
    {"FloatStorage", "float32", "float", "F32", 4},
    {"DoubleStorage", "float64", "double", "F64", 8},
    {"HalfStorage", "float16", "half", "F16", 2},
    {"BFloat16Storage", "bfloat16", "bfloat16", "BF16", 2},
    {"LongStorage", "int64", "long", "I64", 8},
    {"IntStorage", "int32", "int", "I32", 4},
    {"ShortStorage", "int16", "short", "I16", 2},
    {"CharStorage", "int8", "int8", "I8", 1},
    {"ByteStorage", "uint8", "uint8", "U8", 1},
    {"BoolStorage", "bool", "bool", "BOOL", 1},
};
size_t unsupported_size(const std::string& storage) {  // for the byte accounting only
    if (storage == "ComplexFloatStorage") return 8;
    if (storage == "ComplexDoubleStorage") return 16;
    if (storage == "QInt32Storage") return 4;
    return 1;
}

bool int_of(const PickleDoc& d, uint32_t id, int64_t& v) {
    if (id >= d.size()) return false;
    const PyObject& o = d.at(id);
    if (o.kind != PyKind::Int && o.kind != PyKind::Bool) return false;
    v = o.i;
    return true;
}

bool int_list(const PickleDoc& d, uint32_t id, std::vector<int64_t>& out) {
    if (id >= d.size()) return false;
    const PyObject& o = d.at(id);
    if (o.kind != PyKind::Tuple && o.kind != PyKind::List) return false;
    out.clear();
    for (uint32_t e : o.items) {
        int64_t v;
        if (!int_of(d, e, v)) return false;
        out.push_back(v);
    }
    return true;
}

std::string shape_text(const std::vector<int64_t>& s) {
    std::string out = "[";
    for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
    return out + "]";
}

float bf16_to_f32(uint16_t b) {
    uint32_t x = static_cast<uint32_t>(b) << 16;
    float f;
    std::memcpy(&f, &x, 4);
    return f;
}

}  // namespace

std::string dtype_of_storage_type(const std::string& name) {
    for (const auto& d : kDtypes)
        if (name == d.storage) return d.st;
    if (name == "UntypedStorage") return "U8";
    return "";
}

std::string dtype_of_torch_dtype(const std::string& name) {
    for (const auto& d : kDtypes)
        if (name == d.dtype || name == d.alias) return d.st;
    return "";
}

int64_t TorchTensor::numel() const {
    int64_t n = 1;
    for (int64_t s : shape) n *= s;
    return n;
}

bool TorchTensor::contiguous() const {
    int64_t expect = 1;
    for (size_t i = shape.size(); i-- > 0;) {
        if (shape[i] == 1) continue;
        if (stride[i] != expect) return false;
        expect *= shape[i];
    }
    return true;
}

TorchFormat sniff_torch_format(const ByteSource& src) {
    uint8_t head[sizeof(kLegacyMagic)] = {};
    const size_t n = static_cast<size_t>(std::min<uint64_t>(src.size(), sizeof(head)));
    src.read(0, head, n, "magic");
    if (n >= 4 && head[0] == 'P' && head[1] == 'K' && head[2] == 3 && head[3] == 4)
        return TorchFormat::kZip;
    if (n == sizeof(kLegacyMagic) && std::memcmp(head, kLegacyMagic, n) == 0)
        return TorchFormat::kLegacy;
    return TorchFormat::kUnknown;
}

TorchFile TorchFile::open(const std::string& path, const TorchLimits& limits) {
    return TorchFile(ByteSource::open_file(path), limits);
}

TorchFile::TorchFile(ByteSource src, const TorchLimits& limits)
    : src_(std::move(src)), max_expansion_(limits.max_expansion) {
    format_ = sniff_torch_format(src_);
    if (format_ == TorchFormat::kZip) {
        open_zip(limits);
    } else if (format_ == TorchFormat::kLegacy) {
        open_legacy(limits);
    } else {
        uint8_t h[512] = {};
        const size_t n = static_cast<size_t>(std::min<uint64_t>(src_.size(), 512));
        src_.read(0, h, n, "magic");
        if (n >= 262 && std::memcmp(h + 257, "ustar", 5) == 0)
            throw Error(label() +
                        ": a tar archive (the torch.save format of PyTorch < 0.4), "
                        "not supported: load and re-save it with a recent PyTorch");
        throw Error(label() +
                    ": not a PyTorch checkpoint (neither a ZIP archive nor the legacy "
                    "torch.save format)");
    }
    resolve(limits);
    crc_done_.assign(storages_.size(), 0);
}

void TorchFile::open_zip(const TorchLimits& limits) {
    zip_ = std::make_unique<ZipArchive>(src_, limits.zip);
    const ZipEntry* pkl = nullptr;
    for (const ZipEntry& e : zip_->entries()) {
        records_.push_back(e.name);
        const size_t slash = e.name.find('/');
        if (slash != std::string::npos &&
            e.name.compare(slash, std::string::npos, "/data.pkl") == 0) {
            RPF_CHECK(pkl == nullptr, label(), ": two pickles, '", pkl ? pkl->name : "", "' and '",
                      e.name, "' (not a torch.save archive)");
            pkl = &e;
            archive_ = e.name.substr(0, slash);
        }
    }
    if (!pkl) {
        for (const auto& r : records_)
            RPF_CHECK(r.size() < 14 || r.compare(r.size() - 14, 14, "/constants.pkl") != 0, label(),
                      ": a TorchScript archive (torch.jit.save), not a checkpoint");
        throw Error(label() +
                    ": a ZIP archive without '<archive>/data.pkl': not a torch.save "
                    "checkpoint");
    }
    const std::string pre = archive_ + "/";
    for (const char* v : {"version", ".data/version"})
        if (const ZipEntry* e = zip_->find(pre + v)) {
            std::vector<uint8_t> b = zip_->read(*e, 64);
            std::string s(b.begin(), b.end());
            while (!s.empty() && (s.back() == '\n' || s.back() == '\r' || s.back() == ' '))
                s.pop_back();
            char* end = nullptr;
            long long x = std::strtoll(s.c_str(), &end, 10);
            RPF_CHECK(!s.empty() && end && *end == '\0' && x >= 0, label(), ": record '", e->name,
                      "' holds '", s.substr(0, 20), "', not a version number (corrupt)");
            version_ = x;
        }
    if (const ZipEntry* e = zip_->find(pre + "byteorder")) {
        std::vector<uint8_t> b = zip_->read(*e, 64);
        const std::string bo(b.begin(), b.end());
        RPF_CHECK(bo != "big", label(),
                  ": a big-endian checkpoint (its byteorder record says 'big'); this reader takes "
                  "little-endian files: re-save it on a little-endian machine");
        RPF_CHECK(bo == "little", label(), ": byteorder record holds '", bo.substr(0, 20),
                  "', expected 'little' (corrupt)");
    }
    std::vector<uint8_t> bytes = zip_->read(*pkl, limits.max_pickle_bytes);
    doc_ = unpickle(bytes.data(), bytes.size(), label() + ": " + pkl->name, limits.pickle);
}

void TorchFile::open_legacy(const TorchLimits& limits) {
    // The pickles come first; read a prefix of the file large enough for them.
    const uint64_t head = std::min<uint64_t>(src_.size(), limits.max_pickle_bytes);
    std::vector<uint8_t> b = src_.read_vec(0, head, "legacy header");
    const std::string L = label() + ": legacy torch.save";
    uint64_t pos = 0;
    auto next = [&](const char* what) {
        RPF_CHECK(pos < b.size(), L, ": the file ends before the ", what, " (truncated)");
        PickleDoc d = unpickle(b.data() + pos, b.size() - pos, L + " " + what, limits.pickle);
        pos += d.end_offset();
        return d;
    };
    {
        PickleDoc magic = next("magic number");
        (void)magic;  // sniffed already
    }
    {
        PickleDoc proto = next("protocol version");
        RPF_CHECK(proto.is_int(proto.root()) && proto.at(proto.root()).i == 1001, L,
                  ": protocol version is ", proto.describe(proto.root()), ", expected 1001");
    }
    {
        PickleDoc info = next("system info");
        uint32_t le = info.dict_get(info.root(), "little_endian");
        if (le != kNoObject && info.at(le).kind == PyKind::Bool)
            RPF_CHECK(info.at(le).i != 0, label(),
                      ": a big-endian checkpoint (legacy format, little_endian False); this "
                      "reader takes little-endian files: re-save it on a little-endian machine");
    }
    const uint64_t obj_at = pos;
    doc_ = next("object");
    PickleDoc keys = next("storage keys");
    const PyObject& kl = keys.at(keys.root());
    RPF_CHECK(kl.kind == PyKind::List, L, ": the storage key list is ", keys.describe(keys.root()));
    (void)obj_at;
    // Root storages follow in key order: int64 element count, then the elements. Their element
    // sizes come from the persistent ids in the object pickle.
    std::unordered_map<std::string, size_t> elem;
    for (size_t i = 0; i < doc_.size(); ++i) {
        const PyObject& o = doc_.at(static_cast<uint32_t>(i));
        if (o.kind != PyKind::PersistentId) continue;
        const PyObject& t = doc_.at(o.items[0]);
        if (t.kind != PyKind::Tuple || t.items.size() < 4) continue;
        const PyObject& ty = doc_.at(t.items[1]);
        const PyObject& k = doc_.at(t.items[2]);
        if (ty.kind != PyKind::Global || k.kind != PyKind::Str) continue;
        const std::string dt = dtype_of_storage_type(ty.name);
        elem[k.s] = dt.empty() ? unsupported_size(ty.name) : st_dtype_size(dt);
    }
    for (uint32_t kid : kl.items) {
        RPF_CHECK(keys.is_str(kid), L, ": a storage key is ", keys.describe(kid), ", not a string");
        const std::string& key = keys.at(kid).s;
        auto it = elem.find(key);
        RPF_CHECK(it != elem.end(), L, ": storage key '", key, "' is listed but no tensor uses it");
        uint8_t cnt[8];
        src_.read(pos, cnt, 8, "legacy storage size");
        int64_t n;
        std::memcpy(&n, cnt, 8);
        RPF_CHECK(n >= 0 && static_cast<uint64_t>(n) <= src_.size() / it->second, L, ": storage '",
                  key, "' claims ", n, " elements at offset ", pos, " (corrupt)");
        const uint64_t bytes = static_cast<uint64_t>(n) * it->second;
        RPF_CHECK(src_.contains(pos + 8, bytes), L, ": storage '", key, "' (", bytes,
                  " bytes at offset ", pos + 8, ") runs past the end of the file (truncated)");
        RPF_CHECK(legacy_roots_.emplace(key, std::make_pair(pos + 8, n)).second, L,
                  ": storage key '", key, "' listed twice");
        pos += 8 + bytes;
    }
}

int TorchFile::storage_for(uint32_t pid_obj, uint64_t at) {
    const std::string where = label() + ": pickle byte " + std::to_string(at);
    const PyObject& p = doc_.at(pid_obj);
    RPF_CHECK(p.kind == PyKind::PersistentId, where, ": tensor storage is ", doc_.describe(pid_obj),
              ", not a persistent id");
    const uint32_t tid = p.items[0];
    const PyObject& t = doc_.at(tid);
    const bool legacy = format_ == TorchFormat::kLegacy;
    const size_t want = legacy ? 6 : 5;
    RPF_CHECK(t.kind == PyKind::Tuple && t.items.size() == want && doc_.is_str(t.items[0]) &&
                  doc_.at(t.items[0]).s == "storage",
              where, ": persistent id is ", doc_.describe(tid),
              ", expected ('storage', type, key, "
              "location, numel",
              legacy ? ", view" : "", ")");
    const PyObject& ty = doc_.at(t.items[1]);
    RPF_CHECK(ty.kind == PyKind::Global && ty.s == "torch" && ty.name.size() > 7 &&
                  ty.name.compare(ty.name.size() - 7, 7, "Storage") == 0,
              where, ": storage type is ", doc_.describe(t.items[1]), ", not torch.<T>Storage");
    RPF_CHECK(doc_.is_str(t.items[2]) && doc_.is_str(t.items[3]), where,
              ": storage key and location must be strings");
    std::string key = doc_.at(t.items[2]).s;
    int64_t numel = 0;
    RPF_CHECK(int_of(doc_, t.items[4], numel) && numel >= 0, where, ": storage '", key,
              "' has size ", doc_.describe(t.items[4]));
    TorchStorage s;
    s.torch_type = ty.name;
    s.dtype = dtype_of_storage_type(ty.name);
    s.elem_size = s.dtype.empty() ? unsupported_size(ty.name) : st_dtype_size(s.dtype);
    s.location = doc_.at(t.items[3]).s;
    RPF_CHECK(static_cast<uint64_t>(numel) <= src_.size() / s.elem_size, where, ": storage '", key,
              "' claims ", numel, " elements, more than the file holds (", src_.size(), " bytes)");
    s.numel = numel;
    s.nbytes = static_cast<uint64_t>(numel) * s.elem_size;
    if (legacy) {
        auto root = legacy_roots_.find(key);
        RPF_CHECK(root != legacy_roots_.end(), where, ": storage '", key,
                  "' is not among the stored storages");
        RPF_CHECK(root->second.second == numel, where, ": storage '", key, "' has ",
                  root->second.second, " elements in the file, the pickle says ", numel);
        s.data_offset = root->second.first;
        const uint32_t view = t.items[5];
        if (doc_.at(view).kind != PyKind::None) {  // (view_key, offset, size) of the root
            const PyObject& v = doc_.at(view);
            int64_t off = 0, n = 0;
            RPF_CHECK(v.kind == PyKind::Tuple && v.items.size() == 3 && doc_.is_str(v.items[0]) &&
                          int_of(doc_, v.items[1], off) && int_of(doc_, v.items[2], n) &&
                          off >= 0 && n >= 0 && off <= numel && n <= numel - off,
                      where, ": storage view of '", key, "' is not inside it");
            key = doc_.at(v.items[0]).s;
            s.data_offset += static_cast<uint64_t>(off) * s.elem_size;
            s.numel = n;
            s.nbytes = static_cast<uint64_t>(n) * s.elem_size;
        }
    } else {
        const std::string rec = archive_ + "/data/" + key;
        const ZipEntry* e = zip_->find(rec);
        RPF_CHECK(e != nullptr, where, ": storage '", key, "' has no record '", rec, "'");
        zip_->require_stored(*e);
        RPF_CHECK(e->size >= s.nbytes, label(), ": storage '", key, "' needs ", s.nbytes,
                  " bytes (", numel, " x ", s.elem_size, "), its record has ", e->size,
                  " (truncated or corrupt)");
        s.data_offset = e->data_offset;
        s.entry = e;
    }
    s.key = key;
    auto it = storage_index_.find(key);
    if (it != storage_index_.end()) {
        const TorchStorage& old = storages_[it->second];
        RPF_CHECK(old.torch_type == s.torch_type && old.numel == s.numel &&
                      old.data_offset == s.data_offset,
                  where, ": storage '", key, "' is referenced as ", s.torch_type, " of ", s.numel,
                  " and as ", old.torch_type, " of ", old.numel);
        return it->second;
    }
    storages_.push_back(std::move(s));
    storage_index_[key] = static_cast<int>(storages_.size() - 1);
    return static_cast<int>(storages_.size() - 1);
}

void TorchFile::resolve(const TorchLimits& limits) {
    // Tensor rebuild calls in the order they were made (a Parameter wraps an earlier tensor).
    for (uint32_t id = 0; id < doc_.size(); ++id) {
        const PyObject& o = doc_.at(id);
        if (o.kind != PyKind::Tensor) continue;
        const std::string where = label() + ": tensor at pickle byte " + std::to_string(o.offset);
        const std::vector<uint32_t>& a = doc_.at(o.args).items;
        if (o.name == "torch._utils._rebuild_parameter" ||
            o.name == "torch._utils._rebuild_parameter_with_state") {
            RPF_CHECK(!a.empty(), where, ": ", o.name, " without arguments");
            auto inner = tensor_index_.find(a[0]);
            RPF_CHECK(inner != tensor_index_.end(), where, ": ", o.name, " of ",
                      doc_.describe(a[0]), ", not of a tensor");
            tensor_index_[id] = inner->second;
            continue;
        }
        const bool v3 = o.name == "torch._utils._rebuild_tensor_v3";
        const size_t lo = v3 ? 7 : 6;
        RPF_CHECK(a.size() == lo || a.size() == lo + 1, where, ": ", o.name, " takes ", lo, " or ",
                  lo + 1, " arguments, got ", a.size());
        TorchTensor t;
        t.pickle_offset = o.offset;
        t.storage = storage_for(a[0], o.offset);
        const TorchStorage& s = storages_[t.storage];
        if (v3) {
            const PyObject& dt = doc_.at(a[6]);
            RPF_CHECK(dt.kind == PyKind::Global && dt.s == "torch", where, ": dtype is ",
                      doc_.describe(a[6]));
            t.torch_dtype = dt.name;
            t.dtype = dtype_of_torch_dtype(dt.name);
        } else {
            t.torch_dtype = s.torch_type;
            t.dtype = s.dtype;
        }
        t.elem_size = t.dtype.empty() ? s.elem_size : st_dtype_size(t.dtype);
        RPF_CHECK(int_of(doc_, a[1], t.offset) && t.offset >= 0, where, ": storage offset is ",
                  doc_.describe(a[1]));
        RPF_CHECK(int_list(doc_, a[2], t.shape), where, ": size is ", doc_.describe(a[2]),
                  ", not a tuple of ints");
        RPF_CHECK(int_list(doc_, a[3], t.stride), where, ": stride is ", doc_.describe(a[3]),
                  ", not a tuple of ints");
        RPF_CHECK(t.shape.size() == t.stride.size(), where, ": size ", shape_text(t.shape),
                  " and stride ", shape_text(t.stride), " differ in length");
        RPF_CHECK(static_cast<int>(t.shape.size()) <= limits.max_ndim, where, ": ", t.shape.size(),
                  " dimensions (limit ", limits.max_ndim, ")");
        // Extent inside the storage, in 128-bit arithmetic (sizes and strides are int64).
        __int128 last = t.offset, numel = 1;
        bool empty = false;
        for (size_t i = 0; i < t.shape.size(); ++i) {
            RPF_CHECK(t.shape[i] >= 0 && t.stride[i] >= 0, where,
                      ": negative size or stride (size ", shape_text(t.shape), ", stride ",
                      shape_text(t.stride), ")");
            if (t.shape[i] == 0) empty = true;
            numel *= t.shape[i];
            RPF_CHECK(numel <= (static_cast<__int128>(1) << 62), where, ": size ",
                      shape_text(t.shape), " has too many elements");
            last += static_cast<__int128>(t.shape[i] > 0 ? t.shape[i] - 1 : 0) * t.stride[i];
        }
        const __int128 capacity = static_cast<__int128>(s.nbytes / t.elem_size);
        RPF_CHECK(empty || last < capacity, where, ": size ", shape_text(t.shape), ", stride ",
                  shape_text(t.stride), " at offset ", t.offset, " reach element ",
                  static_cast<long long>(std::min<__int128>(last, INT64_MAX)), " of storage '",
                  s.key, "', which holds ", static_cast<long long>(capacity));
        tensor_index_[id] = static_cast<int>(tensors_.size());
        tensors_.push_back(std::move(t));
    }
}

const TorchTensor* TorchFile::tensor(uint32_t obj) const {
    auto it = tensor_index_.find(obj);
    return it == tensor_index_.end() ? nullptr : &tensors_[it->second];
}

std::string TorchFile::output_dtype(const TorchTensor& t, bool floats_to_f32) {
    if (floats_to_f32 && (t.dtype == "F64" || t.dtype == "F16" || t.dtype == "BF16")) return "F32";
    return t.dtype;
}

void TorchFile::release_cache() const {
    cache_index_ = -1;
    std::vector<uint8_t>().swap(cache_);
}

void TorchFile::check_storage_crc(const TorchStorage& s, const uint8_t* bytes) const {
    if (s.entry) zip_->check_crc(*s.entry, bytes, s.entry->size);
}

// The whole record of storage `index` in memory (its CRC checked), kept until another one is
// needed: strided and shared-storage tensors gather from it.
const uint8_t* TorchFile::cached_storage(int index) const {
    if (cache_index_ == index) return cache_.data();
    const TorchStorage& s = storages_[index];
    const uint64_t n = s.entry ? s.entry->size : s.nbytes;
    release_cache();
    cache_.resize(n);
    src_.read(s.data_offset, cache_.data(), n, "storage");
    if (verify_crc_ && !crc_done_[index]) {
        check_storage_crc(s, cache_.data());
        crc_done_[index] = 1;
    }
    cache_index_ = index;
    return cache_.data();
}

void TorchFile::read_into(const TorchTensor& t, bool floats_to_f32, uint8_t* dst,
                          const std::string& what) const {
    RPF_CHECK(!t.dtype.empty(), label(), ": ", what, ": dtype ", t.torch_dtype,
              " is not supported (F32, F64, F16, BF16, I64, I32, I16, I8, U8, BOOL are)");
    const std::string out = output_dtype(t, floats_to_f32);
    const int64_t numel = t.numel();
    if (numel == 0) return;
    const TorchStorage& s = storages_[t.storage];
    const size_t esz = t.elem_size, osz = st_dtype_size(out);
    const double limit = max_expansion_ * static_cast<double>(src_.size()) + (1 << 20);
    RPF_CHECK(static_cast<double>(numel) * static_cast<double>(osz) <= limit, label(), ": ", what,
              ": ", numel, " elements from a file of ", src_.size(),
              " bytes (its strides repeat elements beyond the limit)");
    const uint64_t first = static_cast<uint64_t>(t.offset) * esz;
    const uint64_t record = s.entry ? s.entry->size : s.nbytes;
    const bool whole = t.contiguous() && first == 0 && static_cast<uint64_t>(numel) * esz == record;
    const bool need_crc = verify_crc_ && s.entry && s.entry->crc32 != 0 && !crc_done_[t.storage];
    const bool direct = t.contiguous() && out == t.dtype && (!need_crc || whole);

    std::vector<uint8_t> tmp;
    const uint8_t* src = nullptr;  // contiguous elements of the tensor, stored dtype
    if (direct) {
        src_.read(s.data_offset + first, dst, static_cast<size_t>(numel) * esz, "tensor data");
        if (need_crc) {
            check_storage_crc(s, dst);
            crc_done_[t.storage] = 1;
        }
        return;
    }
    if (t.contiguous() && (!need_crc || whole)) {
        tmp.resize(static_cast<size_t>(numel) * esz);
        src_.read(s.data_offset + first, tmp.data(), tmp.size(), "tensor data");
        if (need_crc) {
            check_storage_crc(s, tmp.data());
            crc_done_[t.storage] = 1;
        }
        src = tmp.data();
    } else {
        const uint8_t* base = cached_storage(t.storage);
        if (t.contiguous()) {
            src = base + first;
        } else {  // gather row-major with an odometer over the dimensions
            tmp.resize(static_cast<size_t>(numel) * esz);
            const size_t nd = t.shape.size();
            std::vector<int64_t> idx(nd, 0);
            uint8_t* w = tmp.data();
            for (int64_t k = 0; k < numel; ++k) {
                int64_t e = t.offset;
                for (size_t d = 0; d < nd; ++d) e += idx[d] * t.stride[d];
                std::memcpy(w, base + static_cast<uint64_t>(e) * esz, esz);
                w += esz;
                for (size_t d = nd; d-- > 0;) {
                    if (++idx[d] < t.shape[d]) break;
                    idx[d] = 0;
                }
            }
            src = tmp.data();
        }
    }
    if (out == t.dtype) {
        std::memcpy(dst, src, static_cast<size_t>(numel) * esz);
        return;
    }
    float* o = reinterpret_cast<float*>(dst);  // out is F32
    if (t.dtype == "F64") {
        for (int64_t k = 0; k < numel; ++k) {
            double v;
            std::memcpy(&v, src + 8 * k, 8);
            o[k] = static_cast<float>(v);
        }
    } else {
        for (int64_t k = 0; k < numel; ++k) {
            uint16_t b;
            std::memcpy(&b, src + 2 * k, 2);
            o[k] = t.dtype == "F16" ? st_half_to_float(b) : bf16_to_f32(b);
        }
    }
}

StTensor TorchFile::read(const TorchTensor& t, bool floats_to_f32, const std::string& what) const {
    StTensor out;
    out.dtype = output_dtype(t, floats_to_f32);
    RPF_CHECK(!out.dtype.empty(), label(), ": ", what, ": dtype ", t.torch_dtype,
              " is not supported (F32, F64, F16, BF16, I64, I32, I16, I8, U8, BOOL are)");
    out.shape = t.shape;
    const double limit = max_expansion_ * static_cast<double>(src_.size()) + (1 << 20);
    RPF_CHECK(
        static_cast<double>(t.numel()) * static_cast<double>(st_dtype_size(out.dtype)) <= limit,
        label(), ": ", what, ": ", t.numel(), " elements from a file of ", src_.size(),
        " bytes (its strides repeat elements beyond the limit)");
    out.data.resize(static_cast<size_t>(t.numel()) * st_dtype_size(out.dtype));
    read_into(t, floats_to_f32, out.data.data(), what);
    return out;
}

}  // namespace rpf::io
