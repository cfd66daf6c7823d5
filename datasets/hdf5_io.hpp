// The official HDF5 layout through the HDF5 C library, read object by object (never the whole
// file): split key lists, part counts, one object's parts; and a streaming writer of the same
// layout (temp file + rename). HDF5 calls are serialised by one global mutex (serial build).
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "datasets/common.hpp"

namespace rpf::data {

class Hdf5Reader {
public:
    explicit Hdf5Reader(const std::string& path);  // throws DataError if not a readable HDF5 file
    ~Hdf5Reader();
    Hdf5Reader(const Hdf5Reader&) = delete;
    Hdf5Reader& operator=(const Hdf5Reader&) = delete;

    const std::string& path() const { return path_; }
    // Names under data_split/ (dataset names the file declares).
    std::vector<std::string> split_names() const;
    // Keys of data_split/<name>/<split>; `found` is false if that list does not exist.
    std::vector<std::string> split_keys(const std::string& name, const std::string& split,
                                        bool* found = nullptr) const;
    bool has_group(const std::string& key) const;
    // Part group names of an object, in the official sorted() (lexicographic) order.
    std::vector<std::string> part_names(const std::string& key) const;
    // Reads every part of the object (vertices, optional faces and normals). Throws DataError.
    ObjectData read_object(const std::string& key) const;
    // True if every part group has a non-empty 'faces' dataset (cheap: no data read).
    bool object_has_faces(const std::string& key) const;

private:
    std::string path_;
    long long file_;  // hid_t
};

class Hdf5Writer {
public:
    // Creates a temporary beside path (rpf::temp_path_beside); finish() writes the split lists and
    // renames it to path.
    Hdf5Writer(const std::string& path, const std::string& dataset_name);
    ~Hdf5Writer();  // without finish(): removes the temp file
    // Writes the object's parts under its key as part_000, part_001, ... (faces as int32).
    void add_object(const std::string& key, const ObjectData& obj);
    void finish(const std::vector<std::string>& train_keys,
                const std::vector<std::string>& val_keys);

private:
    std::string path_, tmp_, name_;
    long long file_ = -1;
};

}  // namespace rpf::data
