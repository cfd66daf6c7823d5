// Datasets in the two official on-disk layouts (HDF5 file, PLY folder), one split each, with
// discovery of every dataset under a data root (as the official loader does), the cheap
// open-time checks (listed-but-missing keys, part counts) and the --on-bad-object policy.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "datasets/common.hpp"

namespace rpf::data {

class Hdf5Reader;

enum class Format { Hdf5, PlyFolder };
enum class UpAxis { Y, Z };

// Official up-axis per released dataset: z for BreakingBad-Everyday and TUD-L, y otherwise.
UpAxis default_up_axis(const std::string& dataset_name);

struct DatasetOptions {
    std::string split = "train";  // "train" | "val" ("test" reads val, as the official code)
    OnBad on_bad = OnBad::Fail;
    int max_parts = kMaxParts;
};

class Dataset {
public:
    // path: an .hdf5 file, or a PLY dataset folder (the one holding data_split/).
    static std::shared_ptr<Dataset> open(const std::string& path, const DatasetOptions& opt = {});
    ~Dataset();

    const std::string& name() const { return name_; }
    const std::string& path() const { return path_; }
    const std::string& split() const { return split_; }
    Format format() const { return format_; }
    UpAxis up_axis() const { return up_axis_; }
    void set_up_axis(UpAxis u) { up_axis_ = u; }
    OnBad on_bad() const { return opt_.on_bad; }
    bool split_found() const { return split_found_; }  // false: the split list does not exist

    size_t size() const { return keys_.size(); }
    const std::string& key(size_t i) const { return keys_.at(i); }
    int num_parts(size_t i) const { return parts_.at(i); }
    // Reads and validates object i (thread-safe). Throws DataError naming file and object.
    ObjectData load(size_t i) const;
    // True if the object has faces in every part (cheap: headers / dataset shapes only).
    bool object_is_mesh(size_t i) const;
    // Problems found at open time (skipped objects, with --on-bad-object skip).
    const std::vector<std::string>& problems() const { return problems_; }

private:
    Dataset() = default;
    std::vector<std::string> part_files(const std::string& key) const;  // PLY layout
    std::string name_, path_, split_;
    Format format_ = Format::PlyFolder;
    UpAxis up_axis_ = UpAxis::Y;
    DatasetOptions opt_;
    bool split_found_ = false;
    std::vector<std::string> keys_;
    std::vector<int> parts_;
    std::vector<std::string> problems_;
    std::shared_ptr<Hdf5Reader> h5_;
};

// Every dataset under data_root for one split, filtered by names (empty = all), sorted by name.
// data_root may also be a single .hdf5 file or a single PLY dataset folder.
std::vector<std::shared_ptr<Dataset>> open_data_root(const std::string& data_root,
                                                     const std::vector<std::string>& names,
                                                     const DatasetOptions& opt = {});

// Dataset name from an HDF5 file name: stem cut at the first dot ("big.v1.hdf5" -> "big").
std::string hdf5_dataset_name(const std::string& file_path);

}  // namespace rpf::data
