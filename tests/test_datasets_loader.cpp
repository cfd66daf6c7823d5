// DataLoader and batch contract: shapes and padding, worker-count independence, seeded order,
// epochs, prefetch; bad-input handling end to end (--on-bad-object skip|fail) for every case of
// the issue, each with small files made here.
#include <doctest/doctest.h>
#include <hdf5.h>

#include <cmath>
#include <limits>
#include <numeric>
#include <set>

#include "datasets/hdf5_io.hpp"
#include "datasets/loader.hpp"
#include "datasets/mesh_io.hpp"
#include "tests/test_datasets_support.hpp"

using namespace rpf::data;
using namespace rpf::test_data;

namespace {

// A PLY-folder dataset "toy" with `n` good two-box objects, plus extra objects given as parts.
struct ToyFolder {
    TempDir dir;
    std::string root;
    std::vector<std::string> keys;
    explicit ToyFolder(int n, const std::string& name = "toy") {
        root = dir / name;
        for (int i = 0; i < n; ++i) {
            ObjectData o;
            o.parts.push_back(box_mesh({0, 0, 0}, {1, 1, 1 + 0.1 * i}));
            o.parts.push_back(box_mesh({1, 0, 0}, {2.5, 1, 1}));
            add(name + "/good" + std::to_string(i) + "/0", o.parts);
        }
    }
    void add(const std::string& key, const std::vector<PartMesh>& parts) {
        for (size_t p = 0; p < parts.size(); ++p) {
            char nm[32];
            std::snprintf(nm, sizeof(nm), "part_%03zu.ply", p);
            write_ply(root + "/" + key + "/" + nm, parts[p]);
        }
        keys.push_back(key);
    }
    void write_split(const std::string& split = "train") {
        std::string txt;
        for (auto& k : keys) txt += k + "\n";
        write_bytes(root + "/data_split/" + split + ".txt", txt);
    }
};

}  // namespace

TEST_CASE("batch contract on the demo data: shapes, padding, anchors") {
    auto ds = open_data_root(demo_root(), {"partnet"}, {"val"});
    const size_t objects = demo_set().get("partnet").objects;
    LoaderOptions lo;
    lo.batch_size = 4;
    lo.seed = 3;
    DataLoader loader(ds, lo);
    CHECK(loader.size() == objects);
    CHECK(loader.num_batches() == (objects + 3) / 4);
    Batch b;
    size_t seen = 0;
    while (loader.next(b)) {
        const size_t B = size_t(b.B), N = 5000;
        CHECK(b.N == 5000);
        CHECK(b.pointclouds.size() == B * N * 3);
        CHECK(b.normals_gt.size() == B * N * 3);
        CHECK(b.points_per_part.size() == B * 64);
        CHECK(b.rotations.size() == B * 64 * 9);
        CHECK(b.translations.size() == B * 64 * 3);
        CHECK(b.anchor_parts.size() == B * 64);
        CHECK(b.anchor_indices.size() == B * N);
        CHECK(b.scales.size() == B);
        for (size_t i = 0; i < B; ++i) {
            const int P = b.num_parts[i];
            int sum = 0, anchors = 0, anchor_pts = 0;
            for (int p = 0; p < 64; ++p) {
                const int n = b.points_per_part[i * 64 + p];
                sum += n;
                if (p >= P) {
                    CHECK(n == 0);
                    for (int k = 0; k < 9; ++k) CHECK(b.rotations[(i * 64 + p) * 9 + k] == 0.f);
                    CHECK(b.anchor_parts[i * 64 + p] == 0);
                }
                if (b.anchor_parts[i * 64 + p]) {
                    ++anchors;
                    anchor_pts = n;
                }
            }
            CHECK(sum == 5000);
            CHECK(anchors == 1);
            int flagged = 0;
            for (size_t j = 0; j < N; ++j) flagged += b.anchor_indices[i * N + j];
            CHECK(flagged == anchor_pts);
            CHECK(b.scales[i] > 0);
            CHECK(b.dataset_name[i] == "partnet");
        }
        seen += B;
    }
    CHECK(seen == objects);
}

TEST_CASE("loader results do not depend on the worker count; seeds, shuffle and epochs") {
    ToyFolder toy(7);
    toy.write_split();
    auto ds = Dataset::open(toy.root, {"train"});
    auto run = [&](int workers, uint64_t seed, uint64_t epoch, bool shuffle) {
        LoaderOptions lo;
        lo.batch_size = 3;
        lo.seed = seed;
        lo.num_workers = workers;
        lo.prefetch = 1;
        lo.shuffle = shuffle;
        lo.pipeline.num_points = 300;
        lo.pipeline.train = true;
        DataLoader loader({ds}, lo);
        loader.start_epoch(epoch);
        std::vector<Batch> out;
        Batch b;
        while (loader.next(b)) out.push_back(std::move(b));
        return out;
    };
    auto a = run(0, 1, 0, true), b = run(2, 1, 0, true), c = run(3, 1, 1, true),
         d = run(0, 2, 0, true);
    REQUIRE(a.size() == 3);
    REQUIRE(b.size() == 3);
    std::vector<int> order;
    for (size_t i = 0; i < a.size(); ++i) {
        CHECK(a[i].pointclouds == b[i].pointclouds);
        CHECK(a[i].rotations == b[i].rotations);
        CHECK(a[i].name == b[i].name);
        order.insert(order.end(), a[i].index.begin(), a[i].index.end());
    }
    CHECK(a[2].B == 1);
    std::vector<int> sorted = order;
    std::sort(sorted.begin(), sorted.end());
    CHECK(sorted == std::vector<int>{0, 1, 2, 3, 4, 5, 6});  // a permutation of all objects
    CHECK(order != sorted);                                  // seed 1 does shuffle 7 objects
    CHECK(a[0].pointclouds != c[0].pointclouds);             // another epoch, other draws
    CHECK(a[0].pointclouds != d[0].pointclouds);             // another seed
    auto e = run(2, 1, 0, false);
    for (size_t i = 0; i < e.size(); ++i)
        for (size_t j = 0; j < e[i].index.size(); ++j) CHECK(e[i].index[j] == int(3 * i + j));
    // make() reproduces what the loader put in the batch
    LoaderOptions lo;
    lo.seed = 1;
    lo.pipeline.num_points = 300;
    lo.pipeline.train = true;
    DataLoader single({ds}, lo);
    Sample s = single.make(4, 0);
    CHECK(s.pointclouds == e[1].samples[1].pointclouds);
}

TEST_CASE("bad objects in a PLY dataset: each case named, skip or fail") {
    ToyFolder toy(3);
    auto good = [&] { return box_mesh({0, 0, 0}, {1, 1, 1}); };
    PartMesh nan_part = good();
    nan_part.vertices[4] = std::numeric_limits<float>::quiet_NaN();
    PartMesh inf_part = good();
    inf_part.vertices[0] = std::numeric_limits<float>::infinity();
    PartMesh degenerate = good();
    for (size_t i = 0; i < degenerate.vertices.size(); i += 3)  // all on a line: zero area
        degenerate.vertices[i + 1] = degenerate.vertices[i + 2] = 0;
    PartMesh empty;
    PartMesh some_degenerate = good();
    some_degenerate.faces.insert(some_degenerate.faces.end(), {0, 0, 1});
    toy.add("toy/nan/0", {good(), nan_part});
    toy.add("toy/inf/0", {inf_part, good()});
    toy.add("toy/flat/0", {good(), degenerate});
    toy.add("toy/empty/0", {good(), empty});
    toy.add("toy/single/0", {good()});
    toy.add("toy/okdeg/0", {good(), some_degenerate});
    std::vector<PartMesh> many(65, good());
    toy.add("toy/many/0", many);
    write_bytes(toy.root + "/toy/trunc/0/part_000.ply", encode_ply(good()).substr(0, 200));
    write_bytes(toy.root + "/toy/trunc/0/part_001.ply", encode_ply(good()));
    toy.keys.push_back("toy/trunc/0");
    toy.keys.push_back("toy/ghost/0");
    toy.write_split();

    // open-time problems (missing folder, part counts) under fail
    CHECK_THROWS_WITH_AS(Dataset::open(toy.root, {"train", OnBad::Fail}),
                         doctest::Contains("toy/single/0"), DataError);
    std::vector<std::string> warnings;
    set_warning_sink([&](const std::string& w) { warnings.push_back(w); });
    auto ds = Dataset::open(toy.root, {"train", OnBad::Skip});
    auto joined = [&] {
        std::string s;
        for (auto& w : warnings) s += w + "\n";
        return s;
    };
    CHECK(joined().find("toy/single/0': has 1 part") != std::string::npos);
    CHECK(joined().find("toy/many/0': has 65 parts") != std::string::npos);
    CHECK(joined().find("toy/ghost/0': listed in the split but its folder is missing") !=
          std::string::npos);
    CHECK(ds->problems().size() == 3);
    // load-time problems, each with its own message
    const std::map<std::string, std::string> expect = {{"toy/nan/0", "NaN or Inf vertex"},
                                                       {"toy/inf/0", "NaN or Inf vertex"},
                                                       {"toy/flat/0", "only degenerate"},
                                                       {"toy/empty/0", "no vertices"},
                                                       {"toy/trunc/0", "truncated"}};
    size_t ok = 0;
    for (size_t i = 0; i < ds->size(); ++i) {
        CAPTURE(ds->key(i));
        auto it = expect.find(ds->key(i));
        if (it == expect.end()) {
            ObjectData o = ds->load(i);  // good ones and the partly degenerate one load fine
            CHECK(validate_object(o) == (ds->key(i) == "toy/okdeg/0" ? 1u : 0u));
            ++ok;
            continue;
        }
        try {
            ds->load(i);
            FAIL("no error");
        } catch (const DataError& e) {
            const std::string w = e.what();
            CHECK(w.find(it->second) != std::string::npos);
            CHECK(w.find(ds->key(i)) != std::string::npos);
            CHECK(w.find(toy.root) != std::string::npos);
        }
    }
    CHECK(ok == 4);
    // loader with skip: every batch is full, bad objects replaced, each warned about once
    warnings.clear();
    LoaderOptions lo;
    lo.batch_size = 3;
    lo.num_workers = 2;
    lo.pipeline.num_points = 200;
    DataLoader loader({ds}, lo);
    Batch b;
    std::set<std::string> names;
    int batches = 0;
    while (loader.next(b)) {
        ++batches;
        CHECK(b.B == 3);
        for (auto& n : b.name) names.insert(n);
        for (float v : b.pointclouds) REQUIRE(std::isfinite(v));
    }
    CHECK(batches == 3);
    for (auto& n : names) CHECK(expect.count(n) == 0);
    CHECK(warnings.size() == 5);
    set_warning_sink(nullptr);
    // loader with fail: the error reaches the consumer, naming the object
    // fail policy for load-time errors
    ToyFolder toy2(2);
    toy2.add("toy/nan/0", {good(), nan_part});
    toy2.write_split();
    auto ds2 = Dataset::open(toy2.root, {"train", OnBad::Fail});
    DataLoader fail_loader({ds2}, lo);
    bool threw = false;
    try {
        while (fail_loader.next(b)) {
        }
    } catch (const DataError& e) {
        threw = true;
        CHECK(std::string(e.what()).find("toy/nan/0") != std::string::npos);
    }
    CHECK(threw);
}

TEST_CASE("bad objects in an HDF5 dataset: 65 parts, empty part, NaN, skip or fail") {
    TempDir t;
    auto good = [] { return box_mesh({0, 0, 0}, {1, 1, 1}); };
    {
        Hdf5Writer w(t / "bad.hdf5", "bad");
        ObjectData ok, many, nanobj, one;
        ok.parts = {good(), box_mesh({1, 0, 0}, {2, 1, 1})};
        many.parts.assign(65, good());
        nanobj.parts = {good(), good()};
        nanobj.parts[1].vertices[2] = std::numeric_limits<float>::quiet_NaN();
        one.parts = {good()};
        w.add_object("bad/ok/0", ok);
        w.add_object("bad/many/0", many);
        w.add_object("bad/nan/0", nanobj);
        w.add_object("bad/one/0", one);
        w.finish({"bad/ok/0", "bad/many/0", "bad/nan/0", "bad/one/0", "bad/missing/0"}, {});
    }
    CHECK_THROWS_WITH_AS(Dataset::open(t / "bad.hdf5", {"train", OnBad::Fail}),
                         doctest::Contains("bad/many/0"), DataError);
    int nw = 0;
    set_warning_sink([&](const std::string&) { ++nw; });
    auto ds = Dataset::open(t / "bad.hdf5", {"train", OnBad::Skip});
    set_warning_sink(nullptr);
    CHECK(nw == 3);
    REQUIRE(ds->size() == 2);
    CHECK(ds->key(1) == "bad/nan/0");
    CHECK_THROWS_WITH_AS(ds->load(1), doctest::Contains("NaN"), DataError);
    CHECK(ds->load(0).parts.size() == 2);
    // an empty (0, 3) vertices array
    {
        hid_t f = H5Fcreate((t / "empty.hdf5").c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
        hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
        H5Pset_create_intermediate_group(lcpl, 1);
        hsize_t d[2] = {0, 3};
        hid_t s = H5Screate_simple(2, d, nullptr);
        for (const char* p : {"bad/empty/0/part_000/vertices", "bad/empty/0/part_001/vertices"}) {
            hid_t ds2 = H5Dcreate2(f, p, H5T_IEEE_F32LE, s, lcpl, H5P_DEFAULT, H5P_DEFAULT);
            H5Dclose(ds2);
        }
        H5Sclose(s);
        H5Pclose(lcpl);
        H5Fclose(f);
    }
    Hdf5Reader r(t / "empty.hdf5");
    ObjectData e = r.read_object("bad/empty/0");
    e.source = r.path();
    CHECK_THROWS_WITH_AS(validate_object(e), doctest::Contains("no vertices"), DataError);
}

TEST_CASE("loader over an HDF5 dataset: worker threads share the serial HDF5 library safely") {
    TempDir t;
    {
        Hdf5Writer w(t / "h.hdf5", "h");
        std::vector<std::string> keys;
        for (int i = 0; i < 10; ++i) {
            ObjectData o;
            o.parts = {box_mesh({0, 0, 0}, {1, 1, 1 + 0.2 * i}), box_mesh({1, 0, 0}, {1.5, 1, 1}),
                       box_mesh({0, 1, 0}, {1, 1.3, 1})};
            keys.push_back("h/o" + std::to_string(i) + "/0");
            w.add_object(keys.back(), o);
        }
        w.finish(keys, {});
    }
    auto ds = Dataset::open(t / "h.hdf5", {"train"});
    auto run = [&](int workers) {
        LoaderOptions lo;
        lo.batch_size = 2;
        lo.num_workers = workers;
        lo.seed = 5;
        lo.pipeline.num_points = 400;
        lo.pipeline.train = true;
        lo.pipeline.compute_overlap = true;
        DataLoader loader({ds}, lo);
        std::vector<float> all;
        std::vector<uint8_t> ov;
        Batch b;
        while (loader.next(b)) {
            all.insert(all.end(), b.pointclouds.begin(), b.pointclouds.end());
            ov.insert(ov.end(), b.overlap.begin(), b.overlap.end());
            CHECK(b.overlap.size() == size_t(b.B) * 400);
        }
        return std::make_pair(all, ov);
    };
    auto a = run(0), b = run(3);
    CHECK(a.first.size() == 10u * 400 * 3);
    CHECK(a.first == b.first);
    CHECK(a.second == b.second);
}

TEST_CASE("limit_per_dataset keeps the first objects of EACH dataset, then limit cuts the total") {
    ToyFolder a(5, "toya"), b(3, "toyb");
    a.write_split("val");
    b.write_split("val");
    auto da = Dataset::open(a.root, {"val"}), db = Dataset::open(b.root, {"val"});
    auto keys = [&](size_t per, size_t limit) {
        LoaderOptions lo;
        lo.batch_size = 3;
        lo.limit_per_dataset = per;
        lo.limit = limit;
        lo.pipeline.num_points = 64;
        DataLoader loader({da, db}, lo);
        std::vector<std::string> got;  // dataset/index of every object, in loader order
        Batch bt;
        while (loader.next(bt))
            for (int i = 0; i < bt.B; ++i)
                got.push_back(bt.dataset_name[size_t(i)] + "/" +
                              std::to_string(bt.index[size_t(i)]));
        CHECK(got.size() == loader.size());
        return got;
    };
    using V = std::vector<std::string>;
    CHECK(keys(0, 0).size() == 8u);
    CHECK(keys(2, 0) == V{"toya/0", "toya/1", "toyb/0", "toyb/1"});
    CHECK(keys(4, 0) == V{"toya/0", "toya/1", "toya/2", "toya/3", "toyb/0", "toyb/1", "toyb/2"});
    CHECK(keys(4, 5) == V{"toya/0", "toya/1", "toya/2", "toya/3", "toyb/0"});  // then the total
    CHECK(keys(10, 0).size() == 8u);
    CHECK(keys(0, 2) == V{"toya/0", "toya/1"});  // limit alone: the concatenation's first
}

TEST_CASE("a data root without a val split: the loader's error is an rpf::Error naming the split") {
    // `rpf train` and `rpf pretrain` catch rpf::Error around the validation loader and skip
    // validation; a std::invalid_argument here used to abort them instead.
    ToyFolder a(2, "toy");
    a.write_split("train");
    auto val = open_data_root(a.dir.path, {"toy"}, {"val"});
    REQUIRE(val.size() == 1);
    CHECK(val[0]->size() == 0);
    LoaderOptions lo;
    lo.pipeline.num_points = 64;
    CHECK_THROWS_WITH_AS(DataLoader(val, lo), doctest::Contains("toy val"), rpf::Error);
    CHECK_NOTHROW(DataLoader(open_data_root(a.dir.path, {"toy"}, {"train"}), lo));
    // Bad options are rpf::Errors too (never std::invalid_argument).
    lo.batch_size = 0;
    CHECK_THROWS_AS(DataLoader(val, lo), rpf::Error);
    CHECK_THROWS_AS(parse_on_bad("sometimes"), rpf::Error);
    // A data problem is a DataError and an rpf::Error at once.
    CHECK_THROWS_AS(open_data_root(a.dir.path, {"nope"}, {"val"}), rpf::Error);
}
