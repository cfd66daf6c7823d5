// Tests of host/safetensors: round trip of every dtype with metadata, atomic writes, analytic
// half-precision conversions, every corruption case the reader must reject (with the file and
// tensor named), interoperability with files written by Python (numpy / torch), and the checked
// load of a stored tensor into a device tensor (host/tensor_io.hpp).
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include "host/error.hpp"
#include "host/safetensors.hpp"
#include "host/tensor_io.hpp"
#include "tests/ref_support.hpp"
#include "tests/temp_dir.hpp"

namespace fs = std::filesystem;
using rpf::SafeTensors;
using rpf::StTensor;
using rpf::test::TempDir;

namespace {

void write_bytes(const std::string& path, const std::vector<uint8_t>& b) {
    std::ofstream out(path, std::ios::binary);
    out.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}

// A file from a raw header string and a data section (header length written as given).
std::vector<uint8_t> raw_file(const std::string& header, const std::vector<uint8_t>& data,
                              uint64_t header_len_override = 0) {
    std::vector<uint8_t> b(8);
    const uint64_t n = header_len_override ? header_len_override : header.size();
    std::memcpy(b.data(), &n, 8);
    b.insert(b.end(), header.begin(), header.end());
    b.insert(b.end(), data.begin(), data.end());
    return b;
}

// The message of the rpf::Error that parsing `bytes` throws ("" if it does not throw).
std::string parse_error(const std::vector<uint8_t>& bytes, const std::string& label = "mem.st") {
    try {
        rpf::parse_safetensors(bytes, label);
    } catch (const rpf::Error& e) {
        return e.what();
    }
    return "";
}

bool has(const std::string& s, const std::string& part) {
    return s.find(part) != std::string::npos;
}

std::map<std::string, StTensor> sample_tensors() {
    std::map<std::string, StTensor> t;
    t["weight"] = rpf::st_from_f32({2, 3}, {1.5f, -2.f, 0.f, 3.25f, 1e-7f, -1e30f});
    t["double"] = rpf::st_from_f64({3}, {M_PI, -1e-300, 7.0});
    t["index"] = rpf::st_from_i64({2, 2}, {-(int64_t(1) << 40), 0, 5, int64_t(1) << 62});
    t["count"] = rpf::st_from_i32({3}, {-7, 0, std::numeric_limits<int32_t>::max()});
    t["mask"] = rpf::st_from_bool({4}, {1, 0, 0, 1});
    t["scalar"] = rpf::st_from_f32({}, {42.f});
    t["empty"] = rpf::st_from_f32({0, 5}, {});
    StTensor h;
    h.dtype = "F16";
    h.shape = {2};
    h.data = {0x00, 0x3c, 0x00, 0xc0};  // 1.0, -2.0
    t["half"] = h;
    return t;
}

}  // namespace

TEST_CASE("safetensors: round trip of every dtype, shape and metadata") {
    TempDir dir;
    const auto tensors = sample_tensors();
    const std::map<std::string, std::string> meta = {
        {"config", R"({"in_dim":64,"embed_dim":512,"num_layers":6,"num_heads":8})"},
        {"format", "pt"}};
    const std::string path = dir / ("rt.safetensors");
    rpf::write_safetensors(path, tensors, meta);

    // Nothing but the file itself is left in the directory (the temp file was renamed).
    int n_files = 0;
    for (const auto& e : fs::directory_iterator(dir.path)) {
        (void)e;
        ++n_files;
    }
    CHECK(n_files == 1);

    // The header length is 8-byte aligned, as the reference writer does.
    std::ifstream in(path, std::ios::binary);
    uint64_t hl = 0;
    in.read(reinterpret_cast<char*>(&hl), 8);
    CHECK(hl % 8 == 0);

    const SafeTensors st = rpf::read_safetensors(path);
    CHECK(st.metadata == meta);
    REQUIRE(st.tensors.size() == tensors.size());
    for (const auto& kv : tensors) {
        const StTensor& got = st.get(kv.first);
        CHECK(got.dtype == kv.second.dtype);
        CHECK(got.shape == kv.second.shape);
        CHECK(got.data == kv.second.data);
    }
    CHECK(st.get_f32("weight") == std::vector<float>{1.5f, -2.f, 0.f, 3.25f, 1e-7f, -1e30f});
    CHECK(st.get_f64("double")[0] == M_PI);
    CHECK(st.get_i64("index")[3] == (int64_t(1) << 62));
    CHECK(st.get_i32("count")[2] == std::numeric_limits<int32_t>::max());
    CHECK(st.get_bool("mask") == std::vector<uint8_t>{1, 0, 0, 1});
    CHECK(st.get("scalar").numel() == 1);
    CHECK(st.get_f32("scalar")[0] == 42.f);
    CHECK(st.get("empty").numel() == 0);
    CHECK(st.get_f32("half") == std::vector<float>{1.f, -2.f});
    // Converting across kinds: integers widen, F32 reads as F64 exactly.
    CHECK(st.get_i64("count")[0] == -7);
    CHECK(st.get_f64("weight")[3] == 3.25);

    // Overwriting an existing file replaces it whole.
    std::map<std::string, StTensor> small;
    small["only"] = rpf::st_from_i32({1}, {9});
    rpf::write_safetensors(path, small);
    const SafeTensors st2 = rpf::read_safetensors(path);
    CHECK(st2.names() == std::vector<std::string>{"only"});
    CHECK(st2.metadata.empty());
}

TEST_CASE("safetensors: half-precision conversions match analytic values") {
    CHECK(rpf::st_half_to_float(0x3c00) == 1.0f);
    CHECK(rpf::st_half_to_float(0xc000) == -2.0f);
    CHECK(rpf::st_half_to_float(0x7bff) == 65504.0f);
    CHECK(rpf::st_half_to_float(0x0001) == std::ldexp(1.0f, -24));     // smallest subnormal
    CHECK(rpf::st_half_to_float(0x03ff) == std::ldexp(1023.0f, -24));  // largest subnormal
    CHECK(rpf::st_half_to_float(0x0400) == std::ldexp(1.0f, -14));     // smallest normal
    CHECK(rpf::st_half_to_float(0x3555) == 1365.0f / 4096.0f);         // 0.333251953125
    CHECK(std::isinf(rpf::st_half_to_float(0x7c00)));
    CHECK(rpf::st_half_to_float(0xfc00) < 0);
    CHECK(std::isnan(rpf::st_half_to_float(0x7e00)));
    const float neg_zero = rpf::st_half_to_float(0x8000);
    CHECK(neg_zero == 0.0f);
    CHECK(std::signbit(neg_zero));
    CHECK(rpf::st_bf16_to_float(0x3f80) == 1.0f);
    CHECK(rpf::st_bf16_to_float(0xc049) == -3.140625f);
    CHECK(rpf::st_bf16_to_float(0x4780) == 65536.0f);
}

TEST_CASE("safetensors: conversion errors name the tensor") {
    SafeTensors st;
    st.source = "x.safetensors";
    st.tensors["ids"] = rpf::st_from_i64({2}, {1, int64_t(1) << 40});
    st.tensors["flags"] = rpf::st_from_i64({3}, {0, 1, 2});
    st.tensors["w"] = rpf::st_from_f32({1}, {1.f});
    auto msg = [](auto&& fn) {
        try {
            fn();
        } catch (const rpf::Error& e) {
            return std::string(e.what());
        }
        return std::string();
    };
    std::string m = msg([&] { st.get_i32("ids"); });
    CHECK(has(m, "x.safetensors"));
    CHECK(has(m, "'ids'"));
    CHECK(has(m, "int32"));
    m = msg([&] { st.get_bool("flags"); });
    CHECK(has(m, "'flags'"));
    CHECK(has(m, "not a boolean"));
    m = msg([&] { st.get_f32("ids"); });
    CHECK(has(m, "not a floating-point"));
    m = msg([&] { st.get_i64("w"); });
    CHECK(has(m, "not an integer"));
    m = msg([&] { st.get("missing"); });
    CHECK(has(m, "x.safetensors"));
    CHECK(has(m, "'missing'"));
}

TEST_CASE("safetensors: every corruption is rejected with the file and tensor named") {
    // A valid two-tensor file to corrupt: a (2,) F32 at [0,8) and b (3,) I16 at [8,14).
    const std::vector<uint8_t> data(14, 0);
    const std::string good = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                             R"("b":{"dtype":"I16","shape":[3],"data_offsets":[8,14]}})";
    REQUIRE(parse_error(raw_file(good, data)) == "");

    SUBCASE("shorter than the 8-byte length") {
        std::string m = parse_error({1, 2, 3});
        CHECK(has(m, "mem.st"));
        CHECK(has(m, "truncated"));
    }
    SUBCASE("header length beyond the file") {
        std::string m = parse_error(raw_file(good, data, good.size() + data.size() + 1));
        CHECK(has(m, "beyond the end of the file"));
    }
    SUBCASE("absurd header length") {
        CHECK(has(parse_error(raw_file(good, data, uint64_t(1) << 60)), "exceeds the limit"));
    }
    SUBCASE("truncated data section") {
        std::vector<uint8_t> b = raw_file(good, data);
        b.resize(b.size() - 3);
        std::string m = parse_error(b);
        CHECK(has(m, "'b'"));
        CHECK(has(m, "beyond the data section"));
    }
    SUBCASE("bad JSON") {
        std::string bad = good;
        bad[bad.size() - 2] = ',';  // "...]},}"
        CHECK(has(parse_error(raw_file(bad, data)), "not valid JSON"));
        CHECK(has(parse_error(raw_file("{\"a\":", data)), "not valid JSON"));
    }
    SUBCASE("header is not an object") {
        CHECK(has(parse_error(raw_file("[1, 2]  ", {})), "does not start with '{'"));
    }
    SUBCASE("unknown dtype") {
        std::string h = good;
        h.replace(h.find("I16"), 3, "Q16");
        std::string m = parse_error(raw_file(h, data));
        CHECK(has(m, "'b'"));
        CHECK(has(m, "unknown dtype 'Q16'"));
    }
    SUBCASE("offsets out of range") {
        std::string h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                        R"("b":{"dtype":"I16","shape":[3],"data_offsets":[8,20]}})";
        std::string m = parse_error(raw_file(h, data));
        CHECK(has(m, "'b'"));
        CHECK(has(m, "beyond the data section"));
    }
    SUBCASE("reversed offsets") {
        std::string h = R"({"a":{"dtype":"F32","shape":[0],"data_offsets":[8,0]}})";
        CHECK(has(parse_error(raw_file(h, data)), "reversed"));
    }
    SUBCASE("overlapping tensors") {
        std::string h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                        R"("b":{"dtype":"I16","shape":[3],"data_offsets":[4,10]}})";
        std::string m = parse_error(raw_file(h, std::vector<uint8_t>(10)));
        CHECK(has(m, "overlaps"));
        CHECK(has(m, "'a'"));
        CHECK(has(m, "'b'"));
    }
    SUBCASE("hole between tensors") {
        std::string h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                        R"("b":{"dtype":"I16","shape":[3],"data_offsets":[10,16]}})";
        std::string m = parse_error(raw_file(h, std::vector<uint8_t>(16)));
        CHECK(has(m, "'b'"));
        CHECK(has(m, "hole"));
    }
    SUBCASE("trailing bytes") {
        std::vector<uint8_t> more = data;
        more.resize(20);
        CHECK(has(parse_error(raw_file(good, more)), "trailing bytes"));
    }
    SUBCASE("shape x dtype does not match the byte span") {
        std::string h = R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]},)"
                        R"("b":{"dtype":"I16","shape":[3],"data_offsets":[8,14]}})";
        std::string m = parse_error(raw_file(h, data));
        CHECK(has(m, "'a'"));
        CHECK(has(m, "needs 12 bytes"));
    }
    SUBCASE("negative or fractional shape") {
        std::string h = R"({"a":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})";
        CHECK(has(parse_error(raw_file(h, std::vector<uint8_t>(8))), "not a non-negative"));
        h = R"({"a":{"dtype":"F32","shape":[2.5],"data_offsets":[0,8]}})";
        CHECK(has(parse_error(raw_file(h, std::vector<uint8_t>(8))), "not a non-negative"));
    }
    SUBCASE("missing fields") {
        std::string h = R"({"a":{"shape":[2],"data_offsets":[0,8]}})";
        CHECK(has(parse_error(raw_file(h, std::vector<uint8_t>(8))), "'dtype'"));
        h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0]}})";
        CHECK(has(parse_error(raw_file(h, std::vector<uint8_t>(8))), "data_offsets"));
    }
    SUBCASE("duplicate tensor name") {
        std::string h = R"({"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
                        R"("a":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})";
        CHECK(has(parse_error(raw_file(h, std::vector<uint8_t>(16))), "names 'a' twice"));
    }
    SUBCASE("null metadata is accepted as none") {
        std::string h = R"({"__metadata__":null,)"
                        R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
        CHECK(parse_error(raw_file(h, std::vector<uint8_t>(8))) == "");
    }
    SUBCASE("metadata that is not a string map") {
        std::string h = R"({"__metadata__":{"epoch":3},)"
                        R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})";
        CHECK(has(parse_error(raw_file(h, std::vector<uint8_t>(8))), "'epoch'"));
    }
}

TEST_CASE("safetensors: reading names the file on disk; unreadable paths fail cleanly") {
    TempDir dir;
    const std::string path = dir / ("broken.safetensors");
    std::vector<uint8_t> good = rpf::serialize_safetensors(sample_tensors());
    good.resize(good.size() - 1);
    write_bytes(path, good);
    try {
        rpf::read_safetensors(path);
        FAIL("a truncated file was accepted");
    } catch (const rpf::Error& e) {
        CHECK(has(e.what(), path));
    }
    CHECK_THROWS_AS(rpf::read_safetensors(dir / ("does-not-exist.safetensors")), rpf::Error);
    CHECK_THROWS_AS(rpf::read_safetensors(dir.path), rpf::Error);  // a directory
    // Writing into a directory that does not exist fails and leaves nothing behind.
    CHECK_THROWS_AS(rpf::write_safetensors(dir / ("no/such/dir/x.safetensors"), sample_tensors()),
                    rpf::Error);
    // Inconsistent tensors are refused before anything is written.
    std::map<std::string, StTensor> bad;
    bad["w"] = rpf::st_from_f32({2}, {1.f, 2.f});
    bad["w"].shape = {3};
    CHECK_THROWS_AS(rpf::write_safetensors(dir / ("bad.safetensors"), bad), rpf::Error);
    CHECK(!fs::exists(dir / ("bad.safetensors")));
}

TEST_CASE("safetensors: reads the fixture written by numpy / torch") {
    const SafeTensors st = rpf::read_safetensors(RPF_TEST_DATA_DIR "/st_fixture.safetensors");
    CHECK(st.metadata.at("format") == "pt");
    CHECK(nlohmann::json::parse(st.metadata.at("config"))["in_dim"] == 16);

    // Half precisions against the float64 values numpy / torch converted them to.
    const std::vector<float> f16 = st.get_f32("f16");
    const std::vector<double> f16_ref = st.get_f64("f16_as_f64");
    REQUIRE(f16.size() == f16_ref.size());
    for (size_t i = 0; i < f16.size(); ++i) {
        CHECK(double(f16[i]) == f16_ref[i]);
        CHECK(std::signbit(f16[i]) == std::signbit(f16_ref[i]));
    }
    const std::vector<double> bf16 = st.get_f64("bf16");
    const std::vector<double> bf16_ref = st.get_f64("bf16_as_f64");
    REQUIRE(bf16.size() == bf16_ref.size());
    for (size_t i = 0; i < bf16.size(); ++i) CHECK(bf16[i] == bf16_ref[i]);

    CHECK(st.get("f32").shape == std::vector<int64_t>{2, 3});
    const std::vector<float> f32 = st.get_f32("f32");
    for (size_t i = 0; i < f32.size(); ++i) CHECK(f32[i] == 0.5f * float(i) - 1.0f);
    const std::vector<double> f64 = st.get_f64("f64");
    CHECK(f64 == std::vector<double>{1e-300, -2.5, 3.0, M_PI});
    CHECK(st.get_i64("i64") == std::vector<int64_t>{-(int64_t(1) << 40), 0, 7, int64_t(1) << 62});
    CHECK(st.get_i32("i32") == std::vector<int32_t>{-5, 6, std::numeric_limits<int32_t>::max(),
                                                    std::numeric_limits<int32_t>::min()});
    CHECK(st.get_i64("i16") == std::vector<int64_t>{-32768, 32767, 3});
    CHECK(st.get_i64("i8") == std::vector<int64_t>{-128, 127});
    CHECK(st.get_i64("u8") == std::vector<int64_t>{0, 255, 1});
    CHECK(st.get_bool("bool") == std::vector<uint8_t>{1, 0, 1, 1});
    CHECK(st.get("scalar").shape.empty());
    CHECK(st.get_f32("scalar") == std::vector<float>{2.5f});
    CHECK(st.get("empty").shape == std::vector<int64_t>{0, 4});
    CHECK(st.get_f32("empty").empty());
    CHECK(st.get_f32("torch_f32") == std::vector<float>{-1.f, -0.5f, 0.f, 0.5f, 1.f});
}

TEST_CASE("safetensors: the golden DiT files written by scripts/dit_reference.py parse") {
    const SafeTensors w = rpf::read_safetensors(RPF_TEST_DATA_DIR "/dit_tiny_weights.safetensors");
    const auto cfg = nlohmann::json::parse(w.metadata.at("config"));
    const int layers = cfg["num_layers"], heads = cfg["num_heads"], dim = cfg["embed_dim"];
    // 1 anchor + 2 input projection + 28 per layer + 5 head tensors, as in dit-state-dict.txt.
    CHECK(w.tensors.size() == size_t(1 + 2 + 28 * layers + 5));
    CHECK(w.get("transformer_layers.0.self_q_norm.gamma").shape ==
          std::vector<int64_t>{heads, dim / heads});
    const SafeTensors o = rpf::read_safetensors(RPF_TEST_DATA_DIR "/dit_tiny_out.safetensors");
    for (const auto& name : w.names()) {
        REQUIRE(o.contains("grad." + name));
        CHECK(o.get("grad." + name).shape == w.get(name).shape);
    }
}

TEST_CASE("float to half rounds to nearest even and round-trips every half") {
    for (uint32_t b = 0; b < 65536; ++b) {
        uint16_t h = static_cast<uint16_t>(b);
        bool nan = (h & 0x7c00u) == 0x7c00u && (h & 0x3ffu);
        float f = rpf::st_half_to_float(h);
        if (nan) {
            CHECK(std::isnan(rpf::st_half_to_float(rpf::st_float_to_half(f))));
            continue;
        }
        if (rpf::st_float_to_half(f) != h) {
            FAIL_CHECK("half " << b << " does not round-trip");
            break;
        }
    }
    // Ties: 1 + 2^-11 lies halfway between 1 and 1 + 2^-10 -> even (1); 1 + 3*2^-11 -> 1 + 2^-9.
    CHECK(rpf::st_float_to_half(1.0f + std::ldexp(1.0f, -11)) == 0x3c00u);
    CHECK(rpf::st_float_to_half(1.0f + 3 * std::ldexp(1.0f, -11)) == 0x3c02u);
    CHECK(rpf::st_float_to_half(70000.0f) == 0x7c00u);
    CHECK(rpf::st_float_to_half(-std::ldexp(1.0f, -25)) == 0x8000u);  // tie to even zero
    CHECK(rpf::st_float_to_half(std::ldexp(3.0f, -26)) == 0x0001u);   // 0.75 ulp -> 1 ulp
}

TEST_CASE("load_checked: a stored tensor into a device tensor, shape and values checked") {
    rpf::Device& dev = rpf::test::device();
    SafeTensors st;
    st.source = "w.safetensors";
    st.tensors["a"] = rpf::st_from_f32({2, 3}, {1, 2, 3, 4, 5, 6});
    st.tensors["bad"] = rpf::st_from_f32({2, 3}, {1, 2, std::nanf(""), 4, 5, 6});
    rpf::Tensor t = rpf::Tensor::zeros(dev, {2, 3});
    rpf::load_checked(st, "a", st.get("a"), t);
    CHECK(t.to_host() == std::vector<float>{1, 2, 3, 4, 5, 6});
    rpf::Tensor wrong = rpf::Tensor::zeros(dev, {3, 2});
    CHECK_THROWS_WITH_AS(rpf::load_checked(st, "a", st.get("a"), wrong, "the encoder"),
                         "w.safetensors: tensor 'a' has shape (2, 3), the encoder expects (3, 2)",
                         rpf::Error);
    CHECK_THROWS_WITH_AS(rpf::load_checked(st, "bad", st.get("bad"), t),
                         "w.safetensors: tensor 'bad' holds NaN or Inf", rpf::Error);
    CHECK(t.to_host() == std::vector<float>{1, 2, 3, 4, 5, 6});  // not written on an error
}
