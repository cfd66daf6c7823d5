// Tests of host/io/pickle: values pickled by CPython with every protocol (0-5) decode to what
// Python holds (tests/data/ckpt_pickles.safetensors, scripts/make_ckpt_fixtures.py); every call
// stays inert and names its global; the allow-list; errors name the opcode and byte offset;
// limits on objects, memo and marks; deep nesting and cycles.
#include <doctest/doctest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>

#include "host/error.hpp"
#include "host/io/pickle.hpp"
#include "host/safetensors.hpp"
#include "tests/torch_writer.hpp"

using namespace rpf;
using namespace rpf::io;
using rpf::test::PickleWriter;

namespace {

const std::string kData = RPF_TEST_DATA_DIR;

// The canonical JSON of scripts/make_ckpt_fixtures.py::canonical.
nlohmann::json canon(const PickleDoc& d, uint32_t id, int depth = 0) {
    REQUIRE(depth < 64);
    const PyObject& o = d.at(id);
    auto list = [&](const std::vector<uint32_t>& items) {
        nlohmann::json a = nlohmann::json::array();
        for (uint32_t e : items) a.push_back(canon(d, e, depth + 1));
        return a;
    };
    switch (o.kind) {
        case PyKind::None: return nullptr;
        case PyKind::Bool: return o.i != 0;
        case PyKind::Int: return o.i;
        case PyKind::BigInt: return {{"bigint", true}};
        case PyKind::Float:
            if (std::isinf(o.f)) return {{"float", o.f > 0 ? "inf" : "-inf"}};
            return o.f;
        case PyKind::Str: return o.s;
        case PyKind::Bytes: {
            static const char* hex = "0123456789abcdef";
            std::string h;
            for (unsigned char c : o.s) h += hex[c >> 4], h += hex[c & 15];
            return {{"bytes", h}};
        }
        case PyKind::Tuple: return {{"tuple", list(o.items)}};
        case PyKind::List: return list(o.items);
        case PyKind::Set: return {{"set", list(o.items)}};
        case PyKind::FrozenSet: return {{"frozenset", list(o.items)}};
        case PyKind::Dict: {
            nlohmann::json a = nlohmann::json::array();
            for (size_t k = 0; k + 1 < o.items.size(); k += 2)
                a.push_back({canon(d, o.items[k], depth + 1), canon(d, o.items[k + 1], depth + 1)});
            return {{"dict", a}};
        }
        default: FAIL("unexpected ", py_kind_name(o.kind), " in the plain-value fixture");
    }
    return nullptr;
}

PickleDoc run(const PickleWriter& w, const PickleLimits& lim = {}) {
    return unpickle(w.bytes.data(), w.bytes.size(), "test", lim);
}

std::string error_of(const std::vector<uint8_t>& b, const PickleLimits& lim = {}) {
    try {
        unpickle(b.data(), b.size(), "stream.pkl", lim);
    } catch (const Error& e) {
        return e.what();
    }
    return "";
}

std::vector<uint8_t> bytes_of(const std::string& s) { return {s.begin(), s.end()}; }

}  // namespace

TEST_CASE("pickle: CPython's protocols 0-5 decode to the values Python pickled") {
    SafeTensors st = read_safetensors(kData + "/ckpt_pickles.safetensors");
    const nlohmann::json want = nlohmann::json::parse(st.metadata.at("expected"));
    for (int p = 0; p <= 5; ++p) {
        CAPTURE(p);
        const StTensor& t = st.get("protocol" + std::to_string(p));
        PickleDoc d = unpickle(t.data.data(), t.data.size(), "protocol" + std::to_string(p));
        CHECK(d.end_offset() == t.data.size());
        CHECK(d.protocol() == (p >= 2 ? p : 0));
        CHECK(canon(d, d.root()) == want);
        CHECK(d.foreign_globals().empty());  // bytes/set/OrderedDict/_codecs are allow-listed
    }
}

TEST_CASE("pickle: calls are inert and name their globals; the allow-list is interpreted") {
    PickleWriter w;
    w.proto().mark();
    w.global("posix", "system").mark().str("touch pwned").tuple().reduce();  // os.system(...)
    w.global("builtins", "eval").mark().str("1+1").tuple().reduce();
    w.global("collections", "OrderedDict").empty_tuple().reduce();
    w.mark().str("k").integer(3).setitems();
    w.global("_codecs", "encode").mark().str("\xc3\xa9\x01").str("latin1").tuple().reduce();
    w.global("numpy", "dtype").mark().str("f8").tuple().reduce().op('}').op('b');  // BUILD
    w.op('l').stop();  // LIST from the first mark
    PickleDoc d = run(w);
    const PyObject& root = d.at(d.root());
    REQUIRE(root.kind == PyKind::List);
    REQUIRE(root.items.size() == 5);
    const PyObject& sys = d.at(root.items[0]);
    CHECK(sys.kind == PyKind::Object);
    CHECK(sys.name == "posix.system");
    CHECK(d.at(d.at(sys.args).items[0]).s == "touch pwned");
    CHECK(d.describe(root.items[0]) == "object made by posix.system (not run)");
    CHECK(d.at(root.items[1]).name == "builtins.eval");
    const PyObject& od = d.at(root.items[2]);
    CHECK(od.kind == PyKind::Dict);
    CHECK(od.ordered);
    CHECK(d.dict_get(root.items[2], "k") != kNoObject);
    CHECK(d.at(d.dict_get(root.items[2], "k")).i == 3);
    CHECK(d.at(root.items[3]).kind == PyKind::Bytes);
    CHECK(d.at(root.items[3]).s == std::string("\xe9\x01", 2));
    CHECK(d.at(root.items[4]).kind == PyKind::Object);
    CHECK(d.at(root.items[4]).state != kNoObject);
    const auto& fg = d.foreign_globals();
    CHECK(fg.size() == 3);
    CHECK(fg.count("posix.system") == 1);
    CHECK(fg.count("builtins.eval") == 1);
    CHECK(fg.count("numpy.dtype") == 1);
    CHECK(pickle_global_allowed("torch._utils", "_rebuild_tensor_v2"));
    CHECK(pickle_global_allowed("torch", "FloatStorage"));
    CHECK(!pickle_global_allowed("torch", "load"));
    CHECK(!pickle_global_allowed("torch._utils", "_rebuild_device_tensor_from_numpy"));
}

TEST_CASE("pickle: protocol 0 INST and OBJ, PERSID, STACK_GLOBAL, NEWOBJ_EX stay inert") {
    std::string s = "((S'a'\ni__main__\nEvil\np0\n";  // INST with one argument
    s += "(c__main__\nEvil\nI5\no";                   // OBJ
    s += "P17\n";                                     // PERSID
    s += "\x8c\x02os\x8c\x06system\x93";              // STACK_GLOBAL
    s += ")}\x92";                                    // NEWOBJ_EX(cls, (), {})
    s += "l.";
    PickleDoc d = unpickle(reinterpret_cast<const uint8_t*>(s.data()), s.size(), "t");
    const PyObject& r = d.at(d.root());
    REQUIRE(r.kind == PyKind::List);
    REQUIRE(r.items.size() == 4);
    CHECK(d.at(r.items[0]).name == "__main__.Evil");
    CHECK(d.at(d.at(r.items[0]).args).items.size() == 1);
    CHECK(d.at(r.items[1]).name == "__main__.Evil");
    CHECK(d.at(r.items[2]).kind == PyKind::PersistentId);
    CHECK(d.at(d.at(r.items[2]).items[0]).s == "17");
    CHECK(d.at(r.items[3]).name == "os.system");
    CHECK(d.at(r.items[3]).kwargs != kNoObject);
    CHECK(d.foreign_globals().at("__main__.Evil") == 2);
    CHECK(d.foreign_globals().at("os.system") == 1);
}

TEST_CASE("pickle: errors name the opcode and the byte offset") {
    CHECK(error_of({0x80, 0x02, 0xff}) ==
          "stream.pkl: pickle: opcode (0xff) at byte 2: unknown "
          "opcode (not pickle data, or corrupt)");
    CHECK(error_of({0x80, 0x06}).find("PROTO (0x80) at byte 0: protocol 6") != std::string::npos);
    CHECK(error_of({0x80, 0x02, 'X', 0x10, 0, 0, 0, 'a'}).find("BINUNICODE (0x58) at byte 2") !=
          std::string::npos);
    CHECK(error_of({'.'}).find("STOP (0x2e) at byte 0: stack underflow") != std::string::npos);
    CHECK(error_of({'h', 3, '.'}).find("BINGET (0x68) at byte 0: memo key 3 was never PUT") !=
          std::string::npos);
    CHECK(error_of({'N'}).find("stream ends at byte 1 without STOP") != std::string::npos);
    CHECK(error_of({'N', 'N', 'R', '.'}).find("REDUCE (0x52) at byte 2: call arguments are None") !=
          std::string::npos);
    CHECK(error_of({0x82, 1, '.'}).find("EXT1") != std::string::npos);
    CHECK(error_of({0x97, '.'}).find("NEXT_BUFFER") != std::string::npos);
    CHECK(error_of({'K', 1, 'K', 2, 'a', '.'}).find("APPEND (0x61) at byte 4: APPEND to int 1") !=
          std::string::npos);
    CHECK(error_of(bytes_of("I12x\n.")).find("INT (0x49) at byte 0: '12x' is not an integer") !=
          std::string::npos);
    CHECK(error_of(bytes_of("S'abc\n.")).find("not a quoted string") != std::string::npos);
    CHECK(error_of({'(', 'K', 1, 'd', '.'}).find("odd number of items") != std::string::npos);
    CHECK(error_of({0x8b, 0xff, 0xff, 0xff, 0xff, '.'}).find("negative length") !=
          std::string::npos);
}

TEST_CASE("pickle: limits on objects, memo and marks; deep nesting and cycles") {
    PickleLimits lim;
    lim.max_objects = 100;
    std::vector<uint8_t> many(1, ']');
    for (int i = 0; i < 200; ++i) many.push_back('N'), many.push_back('a');
    many.push_back('.');
    CHECK(error_of(many, lim).find("more than 100 objects (limit)") != std::string::npos);
    CHECK(error_of(many).empty());

    std::vector<uint8_t> marks(100000, '(');
    marks.push_back('.');
    CHECK(error_of(marks).find("nested MARKs (limit)") != std::string::npos);

    lim = {};
    lim.max_memo = 10;
    std::vector<uint8_t> memo = {'N'};
    for (int i = 0; i < 20; ++i) memo.push_back('q'), memo.push_back(static_cast<uint8_t>(i));
    memo.push_back('.');
    CHECK(error_of(memo, lim).find("memo larger than 10 entries") != std::string::npos);

    // A list nested 200000 deep (EMPTY_LIST ... APPEND), then a list containing itself: the
    // machine is iterative, so both parse; nothing downstream recurses on pickle values.
    std::vector<uint8_t> deep;
    const int n = 200000;
    for (int i = 0; i < n; ++i) deep.push_back(']');
    for (int i = 0; i < n - 1; ++i) deep.push_back('a');
    deep.push_back('.');
    PickleDoc d = unpickle(deep.data(), deep.size(), "deep");
    CHECK(d.at(d.root()).kind == PyKind::List);
    CHECK(d.size() == static_cast<size_t>(n));
    std::vector<uint8_t> cycle = {']', 'q', 0, 'h', 0, 'a', '.'};
    PickleDoc c = unpickle(cycle.data(), cycle.size(), "cycle");
    CHECK(c.at(c.root()).items.size() == 1);
    CHECK(c.at(c.root()).items[0] == c.root());
    CHECK(c.describe(c.root()) == "list of 1 items");
}

TEST_CASE("pickle: random streams end in a clean error, never a crash or a hang") {
    // 3000 streams of random opcodes and arguments drawn from a fixed seed; every outcome is a
    // value or an rpf::Error.
    uint64_t x = 0x9e3779b97f4a7c15ull;
    auto next = [&] {
        x ^= x << 13, x ^= x >> 7, x ^= x << 17;
        return x;
    };
    const std::string ops = "()012FIJKLMNPQRSTUVXabcd}eghijl]opqrst)uGBC.";
    int ok = 0, failed = 0;
    for (int i = 0; i < 3000; ++i) {
        std::vector<uint8_t> b;
        if (i % 2) b = {0x80, static_cast<uint8_t>(next() % 6)};
        const int len = 1 + static_cast<int>(next() % 60);
        for (int k = 0; k < len; ++k) {
            const uint64_t r = next();
            if (r % 5 == 0) b.push_back(static_cast<uint8_t>(0x80 + (r >> 8) % 25));
            else if (r % 5 == 1) b.push_back(static_cast<uint8_t>(r >> 16));
            else b.push_back(static_cast<uint8_t>(ops[(r >> 8) % ops.size()]));
        }
        try {
            unpickle(b.data(), b.size(), "random");
            ++ok;
        } catch (const Error&) {
            ++failed;
        }
    }
    CHECK(ok + failed == 3000);
    CHECK(failed > 2000);  // random bytes are rarely a pickle
}
