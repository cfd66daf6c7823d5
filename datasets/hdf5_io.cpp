// HDF5 reader/writer for the official layout (see hdf5_io.hpp): variable- or fixed-length
// string key lists, part groups of any name, faces of any integer width, float or double data.
#include "datasets/hdf5_io.hpp"

#include <hdf5.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>

#include "host/file_io.hpp"

namespace fs = std::filesystem;

namespace rpf::data {
namespace {

std::recursive_mutex& h5_mutex() {
    static std::recursive_mutex m;
    return m;
}

void h5_init() {
    static std::once_flag once;
    std::call_once(once, [] { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); });
}

struct H {  // RAII hid_t
    hid_t id;
    herr_t (*close)(hid_t);
    H(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
    ~H() {
        if (id >= 0) close(id);
    }
    H(const H&) = delete;
    operator hid_t() const { return id; }
    bool ok() const { return id >= 0; }
};

bool link_exists(hid_t loc, const std::string& path) {
    // Check each component (H5Lexists fails if an intermediate link is missing).
    size_t pos = 0;
    while (true) {
        size_t next = path.find('/', pos);
        std::string prefix = path.substr(0, next);
        if (!prefix.empty() && H5Lexists(loc, prefix.c_str(), H5P_DEFAULT) <= 0) return false;
        if (next == std::string::npos) return true;
        pos = next + 1;
    }
}

std::vector<std::string> child_names(hid_t group) {
    std::vector<std::string> names;
    H5G_info_t info;
    if (H5Gget_info(group, &info) < 0) return names;
    for (hsize_t i = 0; i < info.nlinks; ++i) {
        ssize_t len =
            H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
        if (len < 0) continue;
        std::string s(size_t(len) + 1, '\0');
        H5Lget_name_by_idx(group, ".", H5_INDEX_NAME, H5_ITER_INC, i, s.data(), s.size(),
                           H5P_DEFAULT);
        s.resize(size_t(len));
        names.push_back(s);
    }
    std::sort(names.begin(), names.end());
    return names;
}

// Reads an (n, 3) numeric dataset into T via HDF5's type conversion.
template <typename T>
std::vector<T> read_n3(hid_t group, const char* name, hid_t memtype, const std::string& file,
                       const std::string& object) {
    H ds(H5Dopen2(group, name, H5P_DEFAULT), H5Dclose);
    if (!ds.ok()) throw DataError(file, object, std::string("cannot open dataset '") + name + "'");
    H sp(H5Dget_space(ds), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(sp);
    hsize_t dims[2] = {0, 0};
    if (rank == 2) H5Sget_simple_extent_dims(sp, dims, nullptr);
    if (rank == 1) {  // an empty 1-D array is accepted as "none"
        H5Sget_simple_extent_dims(sp, dims, nullptr);
        if (dims[0] == 0) return {};
    }
    if (rank != 2 || dims[1] != 3)
        throw DataError(file, object, std::string("dataset '") + name + "' is not an (n, 3) array");
    // corrupt headers can claim absurd sizes: compare with the bytes actually stored
    const hsize_t stored = H5Dget_storage_size(ds);
    H dt(H5Dget_type(ds), H5Tclose);
    const size_t elem = H5Tget_size(dt);
    if (dims[0] > (hsize_t(1) << 31) || (stored > 0 && stored < dims[0] * 3 * elem / 64))
        throw DataError(file, object,
                        std::string("dataset '") + name + "' claims " + std::to_string(dims[0]) +
                            " rows but stores " + std::to_string(stored) +
                            " bytes (corrupt file?)");
    std::vector<T> out(size_t(dims[0]) * 3);
    if (!out.empty() && H5Dread(ds, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
        throw DataError(file, object,
                        std::string("cannot read dataset '") + name +
                            "' (corrupt or truncated file, or non-numeric data)");
    return out;
}

}  // namespace

Hdf5Reader::Hdf5Reader(const std::string& path) : path_(path), file_(-1) {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    h5_init();
    if (!fs::exists(path)) throw DataError(path, "", "file not found");
    if (H5Fis_hdf5(path.c_str()) <= 0)
        throw DataError(path, "", "not an HDF5 file (corrupt or truncated?)");
    file_ = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    if (file_ < 0) throw DataError(path, "", "cannot open HDF5 file (corrupt or truncated?)");
}

Hdf5Reader::~Hdf5Reader() {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    if (file_ >= 0) H5Fclose(hid_t(file_));
}

std::vector<std::string> Hdf5Reader::split_names() const {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    if (!link_exists(file_, "data_split")) return {};
    H g(H5Gopen2(file_, "data_split", H5P_DEFAULT), H5Gclose);
    if (!g.ok()) return {};
    return child_names(g);
}

std::vector<std::string> Hdf5Reader::split_keys(const std::string& name, const std::string& split,
                                                bool* found) const {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    const std::string p = "data_split/" + name + "/" + split;
    if (found) *found = false;
    if (!link_exists(file_, p)) return {};
    H ds(H5Dopen2(file_, p.c_str(), H5P_DEFAULT), H5Dclose);
    if (!ds.ok()) throw DataError(path_, "", "cannot open split list '" + p + "'");
    H ft(H5Dget_type(ds), H5Tclose);
    if (H5Tget_class(ft) != H5T_STRING)
        throw DataError(path_, "", "split list '" + p + "' is not strings");
    H sp(H5Dget_space(ds), H5Sclose);
    const hssize_t n = H5Sget_simple_extent_npoints(sp);
    std::vector<std::string> keys;
    if (n <= 0) {
        if (found) *found = true;
        return keys;
    }
    if (H5Tis_variable_str(ft) > 0) {
        H mt(H5Tcopy(H5T_C_S1), H5Tclose);
        H5Tset_size(mt, H5T_VARIABLE);
        H5Tset_cset(mt, H5Tget_cset(ft));
        std::vector<char*> buf(size_t(n), nullptr);
        if (H5Dread(ds, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) < 0)
            throw DataError(path_, "", "cannot read split list '" + p + "' (corrupt file?)");
        for (char* s : buf) keys.emplace_back(s ? s : "");
        H5Dvlen_reclaim(mt, sp, H5P_DEFAULT, buf.data());
    } else {
        // memory type one byte longer: HDF5 null-terminates, and a NULLPAD/SPACEPAD string of
        // exactly `len` characters (numpy 'S' arrays) must not lose its last character
        const size_t len = H5Tget_size(ft) + 1;
        H mt(H5Tcopy(H5T_C_S1), H5Tclose);
        H5Tset_size(mt, len);
        H5Tset_strpad(mt, H5T_STR_NULLTERM);
        std::vector<char> buf(size_t(n) * len);
        if (H5Dread(ds, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) < 0)
            throw DataError(path_, "", "cannot read split list '" + p + "' (corrupt file?)");
        for (hssize_t i = 0; i < n; ++i) {
            std::string s(buf.data() + size_t(i) * len, len);
            s.resize(std::strlen(s.c_str()));
            keys.push_back(s);
        }
    }
    for (auto& k : keys)  // tolerate stray whitespace / leading slash
        while (!k.empty() && (k.back() == ' ' || k.back() == '\n' || k.back() == '\r'))
            k.pop_back();
    if (found) *found = true;
    return keys;
}

bool Hdf5Reader::has_group(const std::string& key) const {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    if (key.empty() || !link_exists(file_, key)) return false;
    H5O_info_t info;
    if (H5Oget_info_by_name(file_, key.c_str(), &info, H5P_DEFAULT) < 0) return false;
    return info.type == H5O_TYPE_GROUP;
}

std::vector<std::string> Hdf5Reader::part_names(const std::string& key) const {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    if (!has_group(key))
        throw DataError(path_, key, "listed in the split but missing from the file");
    H g(H5Gopen2(file_, key.c_str(), H5P_DEFAULT), H5Gclose);
    if (!g.ok()) throw DataError(path_, key, "cannot open object group");
    return child_names(g);
}

bool Hdf5Reader::object_has_faces(const std::string& key) const {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    for (const auto& pn : part_names(key)) {
        const std::string f = key + "/" + pn + "/faces";
        if (H5Lexists(file_, (key + "/" + pn).c_str(), H5P_DEFAULT) <= 0 ||
            H5Lexists(file_, f.c_str(), H5P_DEFAULT) <= 0)
            return false;
        H ds(H5Dopen2(file_, f.c_str(), H5P_DEFAULT), H5Dclose);
        if (!ds.ok()) return false;
        H sp(H5Dget_space(ds), H5Sclose);
        if (H5Sget_simple_extent_npoints(sp) <= 0) return false;
    }
    return true;
}

ObjectData Hdf5Reader::read_object(const std::string& key) const {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    ObjectData obj;
    obj.key = key;
    obj.source = path_;
    const auto names = part_names(key);
    for (const auto& pn : names) {
        const std::string gp = key + "/" + pn;
        H5O_info_t info;
        if (H5Oget_info_by_name(file_, gp.c_str(), &info, H5P_DEFAULT) < 0 ||
            info.type != H5O_TYPE_GROUP)
            continue;  // stray datasets next to part groups are ignored
        H g(H5Gopen2(file_, gp.c_str(), H5P_DEFAULT), H5Gclose);
        if (!g.ok()) throw DataError(path_, key, "cannot open part group '" + pn + "'");
        PartMesh part;
        part.name = pn;
        if (H5Lexists(g, "vertices", H5P_DEFAULT) <= 0)
            throw DataError(path_, key, "part '" + pn + "' has no 'vertices' dataset");
        part.vertices = read_n3<float>(g, "vertices", H5T_NATIVE_FLOAT, path_, key);
        if (H5Lexists(g, "normals", H5P_DEFAULT) > 0)
            part.normals = read_n3<float>(g, "normals", H5T_NATIVE_FLOAT, path_, key);
        if (H5Lexists(g, "faces", H5P_DEFAULT) > 0) {
            auto f64 = read_n3<int64_t>(g, "faces", H5T_NATIVE_INT64, path_, key);
            part.faces.resize(f64.size());
            for (size_t i = 0; i < f64.size(); ++i) {
                if (f64[i] < 0 || f64[i] > INT32_MAX)
                    throw DataError(path_, key,
                                    "part '" + pn + "' has face index " + std::to_string(f64[i]));
                part.faces[i] = int32_t(f64[i]);
            }
        }
        obj.parts.push_back(std::move(part));
    }
    return obj;
}

// ------------------------------------------------------------------------------------------

Hdf5Writer::Hdf5Writer(const std::string& path, const std::string& name)
    : path_(path), name_(name) {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    h5_init();
    const fs::path p(path);
    if (p.has_parent_path()) fs::create_directories(p.parent_path());
    tmp_ = temp_path_beside(path);
    file_ = H5Fcreate(tmp_.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    if (file_ < 0) throw DataError(path, "", "cannot create HDF5 file " + tmp_);
}

Hdf5Writer::~Hdf5Writer() {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    if (file_ >= 0) {
        H5Fclose(hid_t(file_));
        std::remove(tmp_.c_str());
    }
}

static void write_array(hid_t group, const char* name, hid_t filetype, hid_t memtype,
                        const void* data, hsize_t rows, const std::string& file) {
    hsize_t dims[2] = {rows, 3};
    H sp(H5Screate_simple(2, dims, nullptr), H5Sclose);
    H ds(H5Dcreate2(group, name, filetype, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
    if (!ds.ok() || (rows && H5Dwrite(ds, memtype, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0))
        throw DataError(file, "", std::string("cannot write dataset '") + name + "'");
}

void Hdf5Writer::add_object(const std::string& key, const ObjectData& obj) {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    H lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
    H5Pset_create_intermediate_group(lcpl, 1);
    H g(H5Gcreate2(file_, key.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
    if (!g.ok()) throw DataError(path_, key, "cannot create object group (duplicate key?)");
    for (size_t i = 0; i < obj.parts.size(); ++i) {
        const auto& part = obj.parts[i];
        char pn[32];
        std::snprintf(pn, sizeof(pn), "part_%03zu", i);
        H pg(H5Gcreate2(g, pn, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
        if (!pg.ok()) throw DataError(path_, key, std::string("cannot create part group ") + pn);
        write_array(pg, "vertices", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, part.vertices.data(),
                    part.num_vertices(), path_);
        if (!part.normals.empty())
            write_array(pg, "normals", H5T_IEEE_F32LE, H5T_NATIVE_FLOAT, part.normals.data(),
                        part.num_vertices(), path_);
        if (!part.faces.empty())
            write_array(pg, "faces", H5T_STD_I32LE, H5T_NATIVE_INT32, part.faces.data(),
                        part.num_faces(), path_);
    }
}

void Hdf5Writer::finish(const std::vector<std::string>& train,
                        const std::vector<std::string>& val) {
    std::lock_guard<std::recursive_mutex> lock(h5_mutex());
    H lcpl(H5Pcreate(H5P_LINK_CREATE), H5Pclose);
    H5Pset_create_intermediate_group(lcpl, 1);
    H st(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(st, H5T_VARIABLE);
    H5Tset_cset(st, H5T_CSET_UTF8);
    for (const auto& [split, keys] : {std::pair{"train", &train}, std::pair{"val", &val}}) {
        const std::string p = "data_split/" + name_ + "/" + split;
        hsize_t n = keys->size();
        H sp(H5Screate_simple(1, &n, nullptr), H5Sclose);
        H ds(H5Dcreate2(file_, p.c_str(), st, sp, lcpl, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
        std::vector<const char*> ptrs;
        for (const auto& k : *keys) ptrs.push_back(k.c_str());
        if (!ds.ok() || (n && H5Dwrite(ds, st, H5S_ALL, H5S_ALL, H5P_DEFAULT, ptrs.data()) < 0))
            throw DataError(path_, "", "cannot write split list " + p);
    }
    if (H5Fclose(hid_t(file_)) < 0) {
        file_ = -1;
        std::remove(tmp_.c_str());
        throw DataError(path_, "", "closing the HDF5 file failed");
    }
    file_ = -1;
    if (auto problem = try_rename_into_place(tmp_, path_)) throw DataError(path_, "", *problem);
}

}  // namespace rpf::data
