// Dataset writers, HDF5 <-> PLY conversion and dataset summaries (see tools.hpp).
#include "datasets/tools.hpp"

#include <algorithm>
#include <filesystem>

#include "datasets/hdf5_io.hpp"
#include "datasets/mesh_io.hpp"
#include "host/file_io.hpp"

namespace fs = std::filesystem;

namespace rpf::data {

namespace {

class Hdf5DatasetWriter : public DatasetWriter {
public:
    Hdf5DatasetWriter(const std::string& path, const std::string& name) : w_(path, name) {}
    void add_object(const std::string& key, const ObjectData& obj) override {
        w_.add_object(key, obj);
    }
    void finish(const std::vector<std::string>& tr, const std::vector<std::string>& va) override {
        w_.finish(tr, va);
    }

private:
    Hdf5Writer w_;
};

class PlyDatasetWriter : public DatasetWriter {
public:
    PlyDatasetWriter(const std::string& final_dir, bool overwrite)
        : final_(final_dir), overwrite_(overwrite) {
        tmp_ = temp_path_beside(final_dir);
        fs::create_directories(tmp_);
    }
    ~PlyDatasetWriter() override {
        std::error_code ec;
        if (!finished_) fs::remove_all(tmp_, ec);
    }
    void add_object(const std::string& key, const ObjectData& obj) override {
        for (size_t i = 0; i < obj.parts.size(); ++i) {
            char nm[32];
            std::snprintf(nm, sizeof(nm), "part_%03zu.ply", i);
            write_ply((fs::path(tmp_) / key / nm).string(), obj.parts[i]);
        }
    }
    void finish(const std::vector<std::string>& tr, const std::vector<std::string>& va) override {
        for (const auto& [split, keys] : {std::pair{"train", &tr}, std::pair{"val", &va}}) {
            std::string txt;
            for (const auto& k : *keys) txt += k + "\n";
            atomic_write_file(
                (fs::path(tmp_) / "data_split" / (std::string(split) + ".txt")).string(), txt);
        }
        if (fs::exists(final_)) {
            if (!overwrite_) throw DataError(final_, "", "already exists (use --overwrite)");
            fs::remove_all(final_);
        }
        if (auto problem = try_rename_into_place(tmp_, final_))
            throw DataError(final_, "", *problem);
        finished_ = true;
    }

private:
    std::string final_, tmp_;
    bool overwrite_, finished_ = false;
};

}  // namespace

std::unique_ptr<DatasetWriter> make_dataset_writer(const std::string& out_dir,
                                                   const std::string& name,
                                                   const std::string& format, bool overwrite) {
    if (name.empty() || name.find('/') != std::string::npos || name.find('.') != std::string::npos)
        throw Error("dataset name must be non-empty, without '/' or '.': '" + name + "'");
    fs::create_directories(out_dir);
    if (format == "hdf5") {
        const std::string path = (fs::path(out_dir) / (name + ".hdf5")).string();
        if (fs::exists(path) && !overwrite)
            throw DataError(path, "", "already exists (use --overwrite)");
        return std::make_unique<Hdf5DatasetWriter>(path, name);
    }
    if (format == "ply") {
        const std::string dir = (fs::path(out_dir) / name).string();
        if (fs::exists(dir) && !overwrite)
            throw DataError(dir, "", "already exists (use --overwrite)");
        return std::make_unique<PlyDatasetWriter>(dir, overwrite);
    }
    throw Error("format must be hdf5 or ply, got '" + format + "'");
}

static size_t convert(const std::string& in, const std::string& out_dir, const std::string& format,
                      OnBad on_bad, bool overwrite, const Progress& progress) {
    auto tr = Dataset::open(in, {"train", on_bad});
    auto va = Dataset::open(in, {"val", on_bad});
    auto w = make_dataset_writer(out_dir, tr->name(), format, overwrite);
    std::vector<std::string> keys[2];
    const size_t total = tr->size() + va->size();
    size_t done = 0;
    for (int s = 0; s < 2; ++s) {
        const Dataset& d = s == 0 ? *tr : *va;
        for (size_t i = 0; i < d.size(); ++i) {
            ObjectData o;
            try {
                o = d.load(i);
            } catch (const DataError& e) {
                if (on_bad == OnBad::Fail) throw;
                warn(std::string(e.what()) + " (skipped)");
                continue;
            }
            // the same object may be in both splits (official files do this): write it once
            if (s == 1 && std::find(keys[0].begin(), keys[0].end(), d.key(i)) != keys[0].end()) {
                keys[1].push_back(d.key(i));
            } else {
                w->add_object(d.key(i), o);
                keys[s].push_back(d.key(i));
            }
            if (progress) progress(++done, total);
        }
    }
    w->finish(keys[0], keys[1]);
    return keys[0].size() + keys[1].size();
}

size_t export_ply(const std::string& h5, const std::string& out, OnBad on_bad, bool overwrite,
                  const Progress& p) {
    if (!fs::is_regular_file(h5)) throw DataError(h5, "", "export-ply needs an .hdf5 file");
    return convert(h5, out, "ply", on_bad, overwrite, p);
}

size_t import_ply(const std::string& dir, const std::string& out, OnBad on_bad, bool overwrite,
                  const Progress& p) {
    if (!fs::is_directory(dir)) throw DataError(dir, "", "import-ply needs a PLY dataset folder");
    return convert(dir, out, "hdf5", on_bad, overwrite, p);
}

std::vector<SplitSummary> summarize(const std::string& path, bool deep, const Progress& progress) {
    std::vector<SplitSummary> out;
    for (const char* split : {"train", "val"}) {
        std::vector<std::string> problems;
        set_warning_sink([&](const std::string& w) { problems.push_back(w); });
        std::vector<std::shared_ptr<Dataset>> all;
        try {
            all = open_data_root(path, {}, {split, OnBad::Skip});
        } catch (...) {
            set_warning_sink(nullptr);
            throw;
        }
        set_warning_sink(nullptr);
        for (auto& d : all) {
            if (!d->split_found()) continue;
            SplitSummary s;
            s.name = d->name();
            s.split = split;
            s.path = d->path();
            s.format = d->format() == Format::Hdf5 ? "hdf5" : "ply";
            for (const auto& pr : problems)
                if (pr.rfind(d->path(), 0) == 0) s.problems.push_back(pr);
            s.meshes = d->size() > 0;
            s.parts_min = d->size() ? kMaxParts + 1 : 0;
            size_t bad = 0;
            for (size_t i = 0; i < d->size(); ++i) {
                bool is_mesh = false;
                if (deep) {
                    try {
                        ObjectData o = d->load(i);
                        const size_t deg = validate_object(o);
                        if (deg)
                            s.problems.push_back(d->path() + ": object '" + d->key(i) +
                                                 "': " + std::to_string(deg) +
                                                 " degenerate faces (zero sampling weight)");
                        is_mesh = o.is_mesh();
                    } catch (const DataError& e) {
                        s.problems.push_back(e.what());
                        ++bad;
                        continue;
                    }
                } else {
                    try {
                        is_mesh = d->object_is_mesh(i);
                    } catch (const DataError& e) {
                        s.problems.push_back(e.what());
                        ++bad;
                        continue;
                    }
                }
                s.meshes = s.meshes && is_mesh;
                s.parts_min = std::min(s.parts_min, d->num_parts(i));
                s.parts_max = std::max(s.parts_max, d->num_parts(i));
                if (progress) progress(i + 1, d->size());
            }
            s.objects = d->size() - bad;
            if (s.objects == 0) {
                s.parts_min = s.parts_max = 0;
                s.meshes = false;
            }
            out.push_back(std::move(s));
        }
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const SplitSummary& a, const SplitSummary& b) { return a.name < b.name; });
    return out;
}

nlohmann::ordered_json summary_json(const std::vector<SplitSummary>& s) {
    nlohmann::ordered_json arr = nlohmann::ordered_json::array();
    for (const auto& x : s)
        arr.push_back({{"name", x.name},
                       {"split", x.split},
                       {"objects", x.objects},
                       {"parts_min", x.parts_min},
                       {"parts_max", x.parts_max},
                       {"meshes", x.meshes}});
    return {{"datasets", arr}};
}

}  // namespace rpf::data
