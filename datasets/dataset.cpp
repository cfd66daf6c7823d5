// Dataset discovery and per-object loading for the HDF5 and PLY-folder layouts.
#include "datasets/dataset.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "datasets/hdf5_io.hpp"
#include "datasets/mesh_io.hpp"

namespace fs = std::filesystem;

namespace rpf::data {

UpAxis default_up_axis(const std::string& n) {
    if (n.find("everyday") != std::string::npos || n.find("breaking_bad") != std::string::npos ||
        n.find("tudl") != std::string::npos)
        return UpAxis::Z;
    return UpAxis::Y;
}

std::string hdf5_dataset_name(const std::string& file_path) {
    std::string f = fs::path(file_path).filename().string();
    const size_t dot = f.find('.');
    return dot == std::string::npos ? f : f.substr(0, dot);
}

Dataset::~Dataset() = default;

static std::vector<std::string> read_split_txt(const std::string& path, bool* found) {
    std::vector<std::string> keys;
    std::ifstream in(path);
    *found = bool(in);
    std::string line;
    while (std::getline(in, line)) {
        while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t'))
            line.pop_back();
        size_t s = line.find_first_not_of(" \t");
        if (s == std::string::npos) continue;
        keys.push_back(line.substr(s));
    }
    return keys;
}

std::vector<std::string> Dataset::part_files(const std::string& key) const {
    std::vector<std::string> files;
    const fs::path dir = fs::path(path_) / key;
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) return files;
    for (const auto& e : fs::directory_iterator(dir, ec)) {
        if (!e.is_regular_file()) continue;
        std::string ext = e.path().extension().string();
        std::transform(ext.begin(), ext.end(), ext.begin(),
                       [](unsigned char c) { return std::tolower(c); });
        if (ext == ".ply") files.push_back(e.path().string());
    }
    std::sort(files.begin(), files.end());
    return files;
}

std::shared_ptr<Dataset> Dataset::open(const std::string& path_in, const DatasetOptions& opt) {
    std::shared_ptr<Dataset> ds(new Dataset());
    ds->opt_ = opt;
    ds->split_ = (opt.split == "test") ? "val" : opt.split;
    if (ds->split_ != "train" && ds->split_ != "val")
        throw Error("split must be train, val or test, got '" + opt.split + "'");
    std::string path = path_in;
    while (path.size() > 1 && path.back() == '/') path.pop_back();
    ds->path_ = path;
    std::vector<std::string> keys;
    if (fs::is_regular_file(path)) {
        ds->format_ = Format::Hdf5;
        ds->h5_ = std::make_shared<Hdf5Reader>(path);
        ds->name_ = hdf5_dataset_name(path);
        const auto names = ds->h5_->split_names();
        if (std::find(names.begin(), names.end(), ds->name_) == names.end()) {
            if (names.size() == 1) {
                warn(path + ": file stem '" + ds->name_ + "' differs from its data_split key '" +
                     names[0] + "'; using '" + names[0] +
                     "' (the official loader would find no split)");
                ds->name_ = names[0];
            } else {
                throw DataError(path, "",
                                "no data_split/" + ds->name_ + " in the file (it declares " +
                                    std::to_string(names.size()) + " split groups)");
            }
        }
        keys = ds->h5_->split_keys(ds->name_, ds->split_, &ds->split_found_);
    } else if (fs::is_directory(path)) {
        ds->format_ = Format::PlyFolder;
        ds->name_ = fs::path(path).filename().string();
        if (!fs::is_directory(fs::path(path) / "data_split"))
            throw DataError(path, "", "not a PLY dataset folder (no data_split/ inside)");
        keys = read_split_txt((fs::path(path) / "data_split" / (ds->split_ + ".txt")).string(),
                              &ds->split_found_);
    } else {
        throw DataError(path, "", "no such file or folder");
    }
    ds->up_axis_ = default_up_axis(ds->name_);

    // Open-time checks: listed-but-missing objects and part counts (cheap: listings only).
    for (const auto& key : keys) {
        std::string problem;
        int P = 0;
        try {
            if (ds->format_ == Format::Hdf5) {
                if (!ds->h5_->has_group(key))
                    problem = "listed in the split but missing from the file";
                else P = int(ds->h5_->part_names(key).size());
            } else {
                if (!fs::is_directory(fs::path(path) / key))
                    problem = "listed in the split but its folder is missing";
                else P = int(ds->part_files(key).size());
            }
        } catch (const DataError& e) {
            problem = e.problem;
        }
        if (problem.empty() && P < 2)
            problem = "has " + std::to_string(P) + " part(s); at least 2 are needed";
        if (problem.empty() && P > opt.max_parts)
            problem = "has " + std::to_string(P) + " parts; at most " +
                      std::to_string(opt.max_parts) + " are supported";
        if (!problem.empty()) {
            DataError err(path, key, problem);
            if (opt.on_bad == OnBad::Fail) throw err;
            warn(std::string(err.what()) + " (skipped)");
            ds->problems_.push_back(err.what());
            continue;
        }
        ds->keys_.push_back(key);
        ds->parts_.push_back(P);
    }
    return ds;
}

ObjectData Dataset::load(size_t i) const {
    const std::string& key = keys_.at(i);
    ObjectData obj;
    if (format_ == Format::Hdf5) {
        obj = h5_->read_object(key);
    } else {
        obj.key = key;
        obj.source = (fs::path(path_) / key).string();
        for (const auto& f : part_files(key)) {
            try {
                obj.parts.push_back(read_ply(f));
            } catch (const DataError& e) {
                throw DataError(e.file, key, e.problem);
            }
        }
    }
    obj.dataset = name_;
    obj.key = key;
    validate_object(obj, opt_.max_parts);
    return obj;
}

bool Dataset::object_is_mesh(size_t i) const {
    const std::string& key = keys_.at(i);
    if (format_ == Format::Hdf5) return h5_->object_has_faces(key);
    for (const auto& f : part_files(key))
        if (read_ply_header(f).faces == 0) return false;
    return true;
}

std::vector<std::shared_ptr<Dataset>> open_data_root(const std::string& root,
                                                     const std::vector<std::string>& names,
                                                     const DatasetOptions& opt) {
    std::vector<std::string> candidates;
    if (fs::is_regular_file(root) || fs::is_directory(fs::path(root) / "data_split")) {
        candidates.push_back(root);
    } else if (fs::is_directory(root)) {
        for (const auto& e : fs::directory_iterator(root)) {
            if (e.is_regular_file() && e.path().extension() == ".hdf5")
                candidates.push_back(e.path().string());
            else if (e.is_directory() && fs::is_directory(e.path() / "data_split"))
                candidates.push_back(e.path().string());
        }
        std::sort(candidates.begin(), candidates.end());
    } else {
        throw DataError(root, "", "data root does not exist");
    }
    std::vector<std::shared_ptr<Dataset>> out;
    for (const auto& c : candidates) {
        const std::string nm =
            fs::is_regular_file(c) ? hdf5_dataset_name(c) : fs::path(c).filename().string();
        if (!names.empty() && std::find(names.begin(), names.end(), nm) == names.end()) continue;
        out.push_back(Dataset::open(c, opt));
    }
    for (size_t i = 0; i < out.size(); ++i)
        for (size_t j = i + 1; j < out.size(); ++j)
            if (out[i]->name() == out[j]->name())
                warn(root + ": dataset '" + out[i]->name() + "' found twice (" + out[i]->path() +
                     " and " + out[j]->path() + "); both are used");
    if (!names.empty())
        for (const auto& n : names) {
            bool got = false;
            for (const auto& d : out) got |= (d->name() == n);
            if (!got)
                throw DataError(root, "",
                                "dataset '" + n + "' not found (no " + n + ".hdf5 or " + n + "/)");
        }
    if (out.empty())
        throw DataError(root, "", "no datasets found (no .hdf5 files or folders with data_split/)");
    return out;
}

}  // namespace rpf::data
