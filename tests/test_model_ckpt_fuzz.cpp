// Mutated checkpoints end in a clean rpf::Error, never a crash, a hang or unbounded memory:
// thousands of variants of a real pretraining checkpoint written by PyTorch (truncations,
// flipped bytes anywhere and in the pickle, corrupted ZIP offsets and sizes, huge tensor sizes
// and counts, deep nesting), each opened, planned and converted in memory like any --ckpt.
// Fixed seed; a few seconds. The suite runs under ctest's timeout (a hang fails it), and the
// peak resident memory of the process is checked at the end.
#include <doctest/doctest.h>

#include <sys/resource.h>

#include <cstring>
#include <fstream>
#include <sstream>

#include "host/error.hpp"
#include "model/io/convert.hpp"
#include "tests/torch_writer.hpp"

using namespace rpf;

namespace {

std::string data_path(const std::string& f) { return std::string(RPF_TEST_DATA_DIR) + "/" + f; }

struct Rng {
    uint64_t s;
    uint64_t next() {
        s ^= s << 13, s ^= s >> 7, s ^= s << 17;
        return s;
    }
    size_t below(size_t n) { return n ? static_cast<size_t>(next() % n) : 0; }
};

uint32_t le32(const std::vector<uint8_t>& b, size_t at) {
    return b[at] | b[at + 1] << 8 | b[at + 2] << 16 | static_cast<uint32_t>(b[at + 3]) << 24;
}
void put32(std::vector<uint8_t>& b, size_t at, uint32_t v) {
    for (int i = 0; i < 4; ++i) b[at + i] = static_cast<uint8_t>(v >> (8 * i));
}

// Outcome of converting one variant: 0 converted, 1 a clean rpf::Error.
int convert(const std::vector<uint8_t>& bytes, const ConvertOptions& o) {
    try {
        io::TorchFile f(io::ByteSource::from_memory(bytes, "fuzz.ckpt"));
        CheckpointPlan p = plan_conversion(f, o);
        SafeTensors st = convert_to_memory(f, p);
        return st.tensors.empty() ? 1 : 0;
    } catch (const Error& e) {
        const std::string m = e.what();
        if (m.rfind("fuzz.ckpt", 0) != 0 && m.rfind("ckpt_full_encoder.json", 0) != 0)
            FAIL_CHECK("error does not name the file: ", m);
        if (m.find('\n') != std::string::npos) FAIL_CHECK("multi-line error: ", m);
        return 1;
    }
}

}  // namespace

TEST_CASE("ckpt fuzz: thousands of mutated checkpoints end in a clean error") {
    std::ifstream in(data_path("ckpt_pretrain.ckpt"), std::ios::binary);
    REQUIRE(in.good());
    const std::vector<uint8_t> good((std::istreambuf_iterator<char>(in)), {});
    std::ifstream js(data_path("ckpt_full_encoder.json"));
    std::stringstream jss;
    jss << js.rdbuf();
    ConvertOptions o;
    o.encoder_config_json = jss.str();
    o.encoder_config_source = "ckpt_full_encoder.json";
    REQUIRE(convert(good, o) == 0);

    // The layout of the file: end of central directory, central directory, data.pkl.
    size_t eocd = good.size() - 22;
    while (le32(good, eocd) != 0x06054b50) --eocd;
    const size_t cd = le32(good, eocd + 16), cd_end = cd + le32(good, eocd + 12);
    const size_t pkl = 30 + (good[26] | good[27] << 8) + (good[28] | good[29] << 8);
    const size_t pkl_len = le32(good, 22);
    std::vector<size_t> entries;  // central directory headers
    for (size_t p = cd; p + 46 <= cd_end; p += 46 + (good[p + 28] | good[p + 29] << 8) +
                                               (good[p + 30] | good[p + 31] << 8) +
                                               (good[p + 32] | good[p + 33] << 8))
        entries.push_back(p);
    REQUIRE(entries.size() > 100);

    Rng rng{0x5eed2025ull};
    int converted = 0, refused = 0;
    auto run = [&](const std::vector<uint8_t>& b) { (convert(b, o) == 0 ? converted : refused)++; };
    const uint32_t huge[] = {0xFFFFFFFFu,
                             0x7FFFFFFFu,
                             0x80000000u,
                             0,
                             1,
                             static_cast<uint32_t>(good.size()),
                             static_cast<uint32_t>(good.size() + 1)};
    for (int i = 0; i < 400; ++i) {  // truncated anywhere
        const size_t n = i < 64 ? good.size() - 1 - i : rng.below(good.size());
        run(std::vector<uint8_t>(good.begin(), good.begin() + n));
    }
    for (int i = 0; i < 800; ++i) {  // 1-8 bytes flipped anywhere
        std::vector<uint8_t> b = good;
        for (size_t k = 0, n = 1 + rng.below(8); k < n; ++k)
            b[rng.below(b.size())] ^= static_cast<uint8_t>(1 + rng.below(255));
        run(b);
    }
    for (int i = 0; i < 1200; ++i) {  // the pickle: flipped bytes, or one int argument made huge
        std::vector<uint8_t> b = good;
        const size_t at = pkl + rng.below(pkl_len);
        if (i % 3 == 0) {
            for (size_t k = 0, n = 1 + rng.below(4); k < n; ++k)
                b[pkl + rng.below(pkl_len)] = static_cast<uint8_t>(rng.next());
        } else {  // the next BININT / BININT1 / BININT2 / LONG_BINPUT / BINUNICODE argument
            size_t p = at;
            while (p < pkl + pkl_len - 5 && b[p] != 'J' && b[p] != 'K' && b[p] != 'M' &&
                   b[p] != 'r' && b[p] != 'X')
                ++p;
            if (b[p] == 'K') b[p + 1] = 0xFF;
            else if (b[p] == 'M') b[p + 1] = b[p + 2] = 0xFF;
            else put32(b, p + 1, huge[rng.below(3)]);
        }
        run(b);
    }
    for (int i = 0; i < 600; ++i) {  // a central-directory field: size, offset, name length, ...
        std::vector<uint8_t> b = good;
        const size_t e = entries[rng.below(entries.size())];
        static const size_t fields[] = {10, 16, 20, 24, 28, 30, 42};
        const size_t f = fields[rng.below(7)];
        if (f == 28 || f == 30 || f == 10) {
            b[e + f] = static_cast<uint8_t>(rng.next());
            b[e + f + 1] = static_cast<uint8_t>(rng.below(3) ? 0 : rng.next());
        } else {
            put32(b, e + f, huge[rng.below(7)] + static_cast<uint32_t>(rng.below(3)) - 1);
        }
        run(b);
    }
    for (int i = 0; i < 200; ++i) {  // the end-of-central-directory record
        std::vector<uint8_t> b = good;
        static const size_t fields[] = {4, 6, 8, 10, 12, 16, 20};
        const size_t f = fields[rng.below(7)];
        if (f < 12 || f == 20) {
            b[eocd + f] = static_cast<uint8_t>(rng.next());
            b[eocd + f + 1] = static_cast<uint8_t>(rng.next());
        } else {
            put32(b, eocd + f, huge[rng.below(7)]);
        }
        run(b);
    }
    // Deep nesting and big counts inside a valid archive: the pickle replaced.
    auto with_pickle = [&](const std::vector<uint8_t>& p) {
        std::vector<uint8_t> out;
        test::ZipWriter z([&](const void* d, size_t n) {
            const auto* c = static_cast<const uint8_t*>(d);
            out.insert(out.end(), c, c + n);
        });
        z.add("archive/data.pkl", p.data(), p.size());
        z.add("archive/version", "3\n", 2);
        z.finish();
        return out;
    };
    for (int depth : {1000, 30000, 200000}) {
        std::vector<uint8_t> lists(static_cast<size_t>(depth), ']');
        lists.insert(lists.end(), static_cast<size_t>(depth - 1), 'a');
        lists.push_back('.');
        run(with_pickle(lists));
        std::vector<uint8_t> marks(static_cast<size_t>(depth), '(');
        marks.push_back(')');
        marks.push_back('.');
        run(with_pickle(marks));
        std::vector<uint8_t> dicts = {0x80, 2};
        for (int k = 0; k < depth; ++k) {  // a dict and an empty key, `depth` times
            dicts.push_back('}');
            dicts.push_back('X');
            dicts.insert(dicts.end(), 4, 0);
        }
        dicts.push_back('.');
        run(with_pickle(dicts));
    }
    CHECK(converted + refused == 400 + 800 + 1200 + 600 + 200 + 9);
    CHECK(refused > 2000);
    MESSAGE(converted, " variants converted (mutations of padding or of unused values), ", refused,
            " refused cleanly");
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    CHECK(ru.ru_maxrss < 2L * 1024 * 1024);  // KiB: the whole suite stays under 2 GiB
}
