// Dataset-level tools: writers for the official HDF5 and PLY-folder layouts (all-or-nothing:
// temp file / folder, then rename), HDF5 <-> PLY conversion, and the `rpf data info` summary.
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/common.hpp"
#include "datasets/dataset.hpp"

namespace rpf::data {

class DatasetWriter {
public:
    virtual ~DatasetWriter() = default;
    // key: "<name>/<object>/<fragmentation>"; parts written as part_000, part_001, ...
    virtual void add_object(const std::string& key, const ObjectData& obj) = 0;
    // Writes the split lists and moves the result into place. Without it nothing is left.
    virtual void finish(const std::vector<std::string>& train,
                        const std::vector<std::string>& val) = 0;
};

// format "hdf5": writes <out_dir>/<name>.hdf5; format "ply": writes <out_dir>/<name>/.
// Refuses to overwrite an existing dataset unless overwrite is set.
std::unique_ptr<DatasetWriter> make_dataset_writer(const std::string& out_dir,
                                                   const std::string& name,
                                                   const std::string& format,
                                                   bool overwrite = false);

using Progress = std::function<void(size_t done, size_t total)>;

// HDF5 file -> PLY folder layout under out_dir (both splits). Returns objects written.
size_t export_ply(const std::string& hdf5_path, const std::string& out_dir, OnBad on_bad,
                  bool overwrite = false, const Progress& progress = {});
// PLY dataset folder -> <out_dir>/<name>.hdf5 (both splits). Returns objects written.
size_t import_ply(const std::string& ply_folder, const std::string& out_dir, OnBad on_bad,
                  bool overwrite = false, const Progress& progress = {});

struct SplitSummary {
    std::string name, split, path, format;
    size_t objects = 0;
    int parts_min = 0, parts_max = 0;
    bool meshes = false;                // every object has faces in every part
    std::vector<std::string> problems;  // skipped objects and (with deep) unreadable ones
};

// Every dataset under path (a data root, an .hdf5 file or a PLY dataset folder), for each split
// that exists. deep: also load and validate every object (slow for big files).
std::vector<SplitSummary> summarize(const std::string& path, bool deep,
                                    const Progress& progress = {});
// {"datasets":[{"name":..,"split":..,"objects":..,"parts_min":..,"parts_max":..,"meshes":..}]}
nlohmann::ordered_json summary_json(const std::vector<SplitSummary>& s);

}  // namespace rpf::data
