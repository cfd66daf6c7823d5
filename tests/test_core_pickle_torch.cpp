// Tests of host/io/zip and host/io/torch_file on files written by PyTorch
// (scripts/make_ckpt_fixtures.py): every supported dtype, non-contiguous and expanded tensors,
// shared storages, the legacy format, the PyTorch >= 2.1 layout (byteorder record, other folder,
// data descriptors, ZIP64 extras), the Lightning/RPF dict; a hostile checkpoint whose payloads
// Python runs (the script checks that) leaves no trace here; corrupt containers fail cleanly.
#include <doctest/doctest.h>

#include <dlfcn.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <string>

#include "host/error.hpp"
#include "host/io/torch_file.hpp"
#include "host/safetensors.hpp"
#include "tests/ref_support.hpp"
#include "tests/torch_writer.hpp"

using namespace rpf;
using namespace rpf::io;
namespace fs = std::filesystem;

using test::error_of;

namespace {

const std::string kData = RPF_TEST_DATA_DIR;

std::vector<uint8_t> file_bytes(const std::string& path) {
    ByteSource s = ByteSource::open_file(path);
    return s.read_vec(0, s.size());
}

// A ZIP of the given records (torch layout) in memory.
std::vector<uint8_t> zip_of(const std::vector<std::pair<std::string, std::vector<uint8_t>>>& recs) {
    std::vector<uint8_t> out;
    test::ZipWriter z([&](const void* p, size_t n) {
        const auto* b = static_cast<const uint8_t*>(p);
        out.insert(out.end(), b, b + n);
    });
    for (const auto& [name, data] : recs) z.add(name, data.data(), data.size());
    z.finish();
    return out;
}

// One float tensor `t` of `size`/`stride` over storage "0" of `numel` floats (record of `bytes`).
std::vector<uint8_t> one_tensor_file(int64_t numel, size_t bytes, const std::vector<int64_t>& size,
                                     const std::vector<int64_t>& stride, int64_t offset = 0) {
    test::PickleWriter p;
    p.proto().empty_dict().mark().str("t").tensor("FloatStorage", "0", numel, offset, size, stride);
    p.setitems().stop();
    return zip_of({{"archive/data.pkl", p.bytes},
                   {"archive/data/0", std::vector<uint8_t>(bytes, 1)},
                   {"archive/version", {'3', '\n'}}});
}

std::map<std::string, const TorchTensor*> state_of(const TorchFile& f) {
    const PickleDoc& d = f.doc();
    const uint32_t sd = d.dict_get(f.root(), "state_dict");
    REQUIRE(sd != kNoObject);
    std::map<std::string, const TorchTensor*> out;
    const auto& it = d.at(sd).items;
    for (size_t k = 0; k + 1 < it.size(); k += 2) out[d.at(it[k]).s] = f.tensor(it[k + 1]);
    return out;
}

}  // namespace

TEST_CASE(
    "torch file: every dtype, strides, shared storages; ZIP, legacy and PyTorch 2.x layouts") {
    SafeTensors want = read_safetensors(kData + "/ckpt_dtypes_expected.safetensors");
    for (const char* name : {"ckpt_dtypes.pt", "ckpt_dtypes_legacy.pt", "ckpt_zip64.pt"}) {
        CAPTURE(name);
        TorchFile f = TorchFile::open(kData + "/" + name);
        CHECK(f.format() == (std::string(name) == "ckpt_dtypes_legacy.pt" ? TorchFormat::kLegacy
                                                                          : TorchFormat::kZip));
        auto state = state_of(f);
        REQUIRE(state.size() == want.tensors.size());
        for (const auto& [key, t] : state) {
            CAPTURE(key);
            REQUIRE(t != nullptr);
            const StTensor& w = want.get(key);
            const StTensor got = f.read(*t, t->dtype == "F16" || t->dtype == "BF16", key);
            CHECK(got.shape == w.shape);
            CHECK(got.dtype == w.dtype);
            CHECK(got.data == w.data);
        }
        CHECK(!state["f32_transposed"]->contiguous());
        CHECK(!state["expanded"]->contiguous());
        CHECK(state["expanded"]->stride[0] == 0);
        CHECK(state["shared_a"]->storage == state["shared_b"]->storage);
        CHECK(state["shared_b"]->storage == state["shared_c"]->storage);
        CHECK(state["shared_c"]->offset == 5);
        // F64 -> F32 rounds to nearest (exact for these draws' float conversion)
        const StTensor f64 = f.read(*state["f64"], true, "f64");
        CHECK(f64.dtype == "F32");
        const auto w64 = want.get_f64("f64");
        const auto g32 = st_to_f32(f64);
        for (size_t i = 0; i < w64.size(); ++i) CHECK(g32[i] == static_cast<float>(w64[i]));
    }
    TorchFile z = TorchFile::open(kData + "/ckpt_zip64.pt");
    CHECK(z.archive_name() == "model-v2");
    CHECK(z.version() == 3);
    CHECK(TorchFile::open(kData + "/ckpt_dtypes.pt").archive_name() == "ckpt_dtypes");
    CHECK(error_of([&] {
              TorchFile::open(kData + "/ckpt_bigendian.pt");
          }).find("ckpt_bigendian.pt: a big-endian checkpoint") != std::string::npos);
}

TEST_CASE("torch file: the Lightning + RPF dict (rng_state, Counter, optimizer) reads inertly") {
    TorchFile f = TorchFile::open(kData + "/ckpt_full.ckpt");
    CHECK(f.archive_name() == "archive");  // saved through a file object, as Lightning does
    const PickleDoc& d = f.doc();
    const uint32_t root = d.root();
    CHECK(d.at(d.dict_get(root, "epoch")).i == 1999);
    CHECK(d.at(d.dict_get(root, "global_step")).i == 287000);
    CHECK(d.at(d.dict_get(root, "pytorch-lightning_version")).s == "2.5.2");
    const uint32_t rng = d.dict_get(root, "rng_state");
    const PyObject& py = d.at(d.dict_get(rng, "python"));  // (3, (625 ints), None)
    REQUIRE(py.kind == PyKind::Tuple);
    CHECK(d.at(py.items[0]).i == 3);
    CHECK(d.at(py.items[1]).items.size() == 625);
    const PyObject& np = d.at(d.dict_get(rng, "numpy"));  // ('MT19937', ndarray, pos, ...)
    REQUIRE(np.kind == PyKind::Tuple);
    CHECK(d.at(np.items[0]).s == "MT19937");
    CHECK(d.at(np.items[1]).name == "numpy.core.multiarray._reconstruct");
    const TorchTensor* cpu = f.tensor(d.dict_get(rng, "torch_cpu"));
    REQUIRE(cpu != nullptr);
    CHECK(cpu->dtype == "U8");
    CHECK(cpu->numel() == 5056);
    const uint32_t sched = d.at(d.dict_get(root, "lr_schedulers")).items.at(0);
    const PyObject& ms = d.at(d.dict_get(sched, "milestones"));
    CHECK(ms.name == "collections.Counter");
    const auto& fg = d.foreign_globals();
    CHECK(fg.count("collections.Counter") == 1);
    CHECK(fg.count("numpy.core.multiarray._reconstruct") == 1);
    CHECK(fg.count("numpy.ndarray") == 1);
    CHECK(fg.count("numpy.dtype") == 1);
    CHECK(fg.size() == 4);
}

TEST_CASE("torch file: a checkpoint whose unpickling runs code leaves no trace") {
    // scripts/make_ckpt_fixtures.py checks that Python's torch.load on this file creates the
    // three marker files and imports a module. Here: nothing is created, no interpreter exists in
    // the process (so nothing can be imported), and every payload is named.
    REQUIRE(dlsym(RTLD_DEFAULT, "Py_Initialize") == nullptr);
    const fs::path dir = fs::temp_directory_path() / ("rpf_evil_" + std::to_string(::getpid()));
    fs::create_directories(dir);
    const fs::path cwd = fs::current_path();
    fs::current_path(dir);
    {
        TorchFile f = TorchFile::open(kData + "/ckpt_evil.ckpt");
        for (const auto& [name, t] : state_of(f)) f.read(*t, true, name);
        const PickleDoc& d = f.doc();
        const uint32_t cb = d.dict_get(d.dict_get(f.root(), "callbacks"), "EvilCallback");
        const PyObject& shell = d.at(d.dict_get(cb, "shell"));
        CHECK(shell.kind == PyKind::Object);
        CHECK(shell.name == "posix.system");
        CHECK(d.at(d.at(shell.args).items.at(0)).s == "touch rpf-pwned-system");
        CHECK(d.at(d.dict_get(cb, "file")).name == "io.open");
        CHECK(d.at(d.dict_get(cb, "exec")).name == "__builtin__.exec");
        CHECK(d.at(d.dict_get(cb, "import")).name == "importlib.import_module");
        const auto& fg = d.foreign_globals();
        for (const char* g :
             {"posix.system", "io.open", "__builtin__.exec", "importlib.import_module"})
            CHECK(fg.count(g) == 1);
        CHECK(fg.size() == 4);
    }
    fs::current_path(cwd);
    CHECK(fs::is_empty(dir));
    CHECK(!fs::exists(fs::temp_directory_path() / "rpf-pwned-system"));
    fs::remove_all(dir);
}

TEST_CASE("torch file: corrupt containers and tensors fail with the file and the problem named") {
    auto open_mem = [](std::vector<uint8_t> b) {
        TorchFile f(ByteSource::from_memory(std::move(b), "mem.ckpt"));
        return f.storages().size();
    };
    CHECK(error_of([&] {
              open_mem({'h', 'e', 'l', 'l', 'o'});
          }) ==
          "mem.ckpt: not a PyTorch checkpoint (neither a ZIP archive nor the legacy torch.save "
          "format)");
    std::vector<uint8_t> good = file_bytes(kData + "/ckpt_dtypes.pt");
    std::vector<uint8_t> cut(good.begin(), good.end() - 10);
    CHECK(error_of([&] { open_mem(cut); }).find("mem.ckpt: not a ZIP archive or truncated") == 0);
    // data.pkl marked deflated in the central directory
    std::vector<uint8_t> comp = good;
    const size_t cd = [&] {
        for (size_t i = comp.size() - 22;; --i)
            if (comp[i] == 'P' && comp[i + 1] == 'K' && comp[i + 2] == 5 && comp[i + 3] == 6)
                return static_cast<size_t>(comp[i + 16] | comp[i + 17] << 8 | comp[i + 18] << 16 |
                                           comp[i + 19] << 24);
    }();
    comp[cd + 10] = 8;
    CHECK(error_of([&] { open_mem(comp); }).find("is compressed (method 8)") != std::string::npos);
    // a storage byte flipped: the CRC-32 check of the record
    {
        TorchFile f(ByteSource::from_memory(good, "mem.ckpt"));
        const TorchStorage& s = f.storages().at(0);
        std::vector<uint8_t> bad = good;
        bad[s.data_offset] ^= 0x40;
        TorchFile g(ByteSource::from_memory(bad, "mem.ckpt"));
        std::string msg;
        for (const auto& [name, t] : state_of(g))
            if (msg.empty()) msg = error_of([&] { g.read(*t, false, name); });
        CHECK(msg.find("fails its CRC-32 check (corrupt file)") != std::string::npos);
    }
    CHECK(error_of([&] {
              open_mem(one_tensor_file(6, 16, {2, 3}, {3, 1}));
          }).find("storage '0' needs 24 bytes (6 x 4), its record has 16") != std::string::npos);
    CHECK(error_of([&] {
              open_mem(one_tensor_file(6, 24, {2, 4}, {3, 1}));
          }).find("reach element 6 of storage '0', which holds 6") != std::string::npos);
    CHECK(error_of([&] {
              open_mem(one_tensor_file(6, 24, {3}, {-1}));
          }).find("negative size or stride") != std::string::npos);
    CHECK(error_of([&] {
              open_mem(one_tensor_file(1, 4, {1ll << 40, 1ll << 40}, {0, 0}));
          }).find("has too many elements") != std::string::npos);
    {  // a stride-0 view that would expand a 4-byte storage to 4 TB: listed, but never read
        TorchFile f(
            ByteSource::from_memory(one_tensor_file(1, 4, {1 << 20, 1 << 20}, {0, 0}), "m"));
        const TorchTensor* t = f.tensor(f.doc().dict_get(f.root(), "t"));
        REQUIRE(t != nullptr);
        CHECK(error_of([&] { f.read(*t, false, "t"); }).find("repeat elements beyond the limit") !=
              std::string::npos);
    }
    test::PickleWriter p;
    p.proto().none().stop();
    CHECK(error_of([&] {
              open_mem(zip_of({{"archive/other.pkl", p.bytes}}));
          }).find("without '<archive>/data.pkl'") != std::string::npos);
    CHECK(error_of([&] {
              open_mem(zip_of({{"m/constants.pkl", p.bytes}}));
          }).find("a TorchScript archive") != std::string::npos);
}

TEST_CASE("zip: the CRC-32 fast path equals zlib's for every length and alignment") {
    std::vector<uint8_t> buf(3000 + 64);
    uint64_t x = 12345;
    for (auto& b : buf) {
        x ^= x << 13, x ^= x >> 7, x ^= x << 17;
        b = static_cast<uint8_t>(x);
    }
    for (size_t off = 0; off < 16; ++off)
        for (size_t n = 0; n + off <= 3000; n += (n < 300 ? 1 : 37)) {
            CAPTURE(off);
            CAPTURE(n);
            const uint32_t seed = static_cast<uint32_t>(n * 2654435761u);
            REQUIRE(crc32_update(seed, buf.data() + off, n) ==
                    crc32_reference(seed, buf.data() + off, n));
        }
    CHECK(crc32_update(0, "123456789", 9) == 0xCBF43926u);  // the CRC-32 check value
    std::vector<uint8_t> big(1 << 20, 0xA5);
    CHECK(crc32_update(crc32_update(0, big.data(), 1000), big.data() + 1000, big.size() - 1000) ==
          crc32_reference(0, big.data(), big.size()));
}
