// Part-file readers and writers: strict PLY parser (all PLY scalar types, list properties,
// ascii / binary little / big endian), OpenMesh for OBJ/STL/OFF, atomic file writes.
#include "datasets/mesh_io.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/System/omstream.hh>

#include "host/file_io.hpp"

namespace fs = std::filesystem;

namespace rpf::data {

std::string read_file_bytes(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw DataError(path, "", std::string("cannot open: ") + std::strerror(errno));
    std::ostringstream os;
    os << in.rdbuf();
    if (in.bad()) throw DataError(path, "", "read error");
    return os.str();
}

void atomic_write_file(const std::string& path, const std::string& bytes) {
    const fs::path p(path);
    if (p.has_parent_path()) fs::create_directories(p.parent_path());
    if (auto problem = try_write_file_atomic(path, bytes.data(), bytes.size()))
        throw DataError(path, "", *problem);
}

// ------------------------------------------------------------------------------------------
// PLY
namespace {

enum class PType { I8, U8, I16, U16, I32, U32, F32, F64, None };

PType ply_type(const std::string& t) {
    if (t == "char" || t == "int8") return PType::I8;
    if (t == "uchar" || t == "uint8") return PType::U8;
    if (t == "short" || t == "int16") return PType::I16;
    if (t == "ushort" || t == "uint16") return PType::U16;
    if (t == "int" || t == "int32") return PType::I32;
    if (t == "uint" || t == "uint32") return PType::U32;
    if (t == "float" || t == "float32") return PType::F32;
    if (t == "double" || t == "float64") return PType::F64;
    return PType::None;
}
size_t type_size(PType t) {
    switch (t) {
        case PType::I8:
        case PType::U8: return 1;
        case PType::I16:
        case PType::U16: return 2;
        case PType::I32:
        case PType::U32:
        case PType::F32: return 4;
        case PType::F64: return 8;
        default: return 0;
    }
}

struct Property {
    std::string name;
    PType type = PType::None;        // scalar type, or list item type
    PType count_type = PType::None;  // != None for list properties
};
struct Element {
    std::string name;
    size_t count = 0;
    std::vector<Property> props;
};
enum class Format { Ascii, BinLE, BinBE };

struct Header {
    Format format = Format::Ascii;
    std::vector<Element> elements;
    size_t data_offset = 0;
};

Header parse_header(const std::string& b, const std::string& path) {
    auto bad = [&](const std::string& m) { throw DataError(path, "", "invalid PLY header: " + m); };
    if (b.size() < 4 || b.compare(0, 3, "ply") != 0 || (b[3] != '\n' && b[3] != '\r'))
        bad("file does not start with 'ply'");
    Header h;
    size_t pos = 0;
    bool have_format = false;
    for (int lineno = 0;; ++lineno) {
        size_t eol = b.find('\n', pos);
        if (eol == std::string::npos) bad("no 'end_header' line (truncated file?)");
        std::string line = b.substr(pos, eol - pos);
        pos = eol + 1;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        std::istringstream ls(line);
        std::string kw;
        ls >> kw;
        if (lineno == 0) continue;  // "ply"
        if (kw.empty() || kw == "comment" || kw == "obj_info") continue;
        if (kw == "format") {
            std::string f;
            ls >> f;
            if (f == "ascii") h.format = Format::Ascii;
            else if (f == "binary_little_endian") h.format = Format::BinLE;
            else if (f == "binary_big_endian") h.format = Format::BinBE;
            else bad("unknown format '" + f + "'");
            have_format = true;
        } else if (kw == "element") {
            Element e;
            long long c = -1;
            ls >> e.name >> c;
            if (!ls || c < 0) bad("malformed line '" + line + "'");
            e.count = size_t(c);
            h.elements.push_back(e);
        } else if (kw == "property") {
            if (h.elements.empty()) bad("property before any element");
            Property p;
            std::string t;
            ls >> t;
            if (t == "list") {
                std::string ct, it;
                ls >> ct >> it >> p.name;
                p.count_type = ply_type(ct);
                p.type = ply_type(it);
                if (p.count_type == PType::None || p.type == PType::None ||
                    p.count_type == PType::F32 || p.count_type == PType::F64)
                    bad("bad list property '" + line + "'");
            } else {
                p.type = ply_type(t);
                ls >> p.name;
                if (p.type == PType::None) bad("unknown property type in '" + line + "'");
            }
            if (!ls) bad("malformed line '" + line + "'");
            h.elements.back().props.push_back(p);
        } else if (kw == "end_header") {
            h.data_offset = pos;
            break;
        } else {
            bad("unknown keyword '" + kw + "'");
        }
    }
    if (!have_format) bad("no format line");
    return h;
}

template <typename T>
T load_raw(const char* p, bool swap) {
    char tmp[sizeof(T)];
    std::memcpy(tmp, p, sizeof(T));
    if (swap) std::reverse(tmp, tmp + sizeof(T));
    T v;
    std::memcpy(&v, tmp, sizeof(T));
    return v;
}

double load_binary(const char* p, PType t, bool swap) {
    switch (t) {
        case PType::I8: return double(*reinterpret_cast<const int8_t*>(p));
        case PType::U8: return double(*reinterpret_cast<const uint8_t*>(p));
        case PType::I16: return double(load_raw<int16_t>(p, swap));
        case PType::U16: return double(load_raw<uint16_t>(p, swap));
        case PType::I32: return double(load_raw<int32_t>(p, swap));
        case PType::U32: return double(load_raw<uint32_t>(p, swap));
        case PType::F32: return double(load_raw<float>(p, swap));
        case PType::F64: return load_raw<double>(p, swap);
        default: return 0;
    }
}

// Sequential reader over the body, for both ascii and binary encodings.
class BodyReader {
public:
    BodyReader(const std::string& b, size_t off, Format f, const std::string& path)
        : b_(b), pos_(off), fmt_(f), path_(path) {
        swap_ = (f == Format::BinBE);  // host is little endian (x86-64 / arm64)
    }
    double next(PType t, const char* what) {
        if (fmt_ == Format::Ascii) {
            while (pos_ < b_.size() && std::isspace(static_cast<unsigned char>(b_[pos_]))) ++pos_;
            if (pos_ >= b_.size()) truncated(what);
            const char* s = b_.c_str() + pos_;
            char* end = nullptr;
            double v = std::strtod(s, &end);
            if (end == s)
                throw DataError(path_, "",
                                std::string("malformed ASCII value while reading ") + what);
            pos_ += size_t(end - s);
            return v;
        }
        const size_t n = type_size(t);
        if (pos_ + n > b_.size()) truncated(what);
        double v = load_binary(b_.data() + pos_, t, swap_);
        pos_ += n;
        return v;
    }
    // Guards allocations against corrupt counts: every element needs at least `min_bytes`
    // (binary) or 2 characters per value (ascii) of the remaining data.
    void require(size_t count, size_t min_bytes, const char* what) {
        const size_t left = b_.size() > pos_ ? b_.size() - pos_ : 0;
        const size_t per =
            fmt_ == Format::Ascii ? 2 * std::max<size_t>(1, min_bytes / 4) : min_bytes;
        if (per && count > left / per) truncated(what);
    }
    [[noreturn]] void truncated(const char* what) {
        throw DataError(path_, "",
                        std::string("truncated PLY file: data ends while reading ") + what);
    }

private:
    const std::string& b_;
    size_t pos_;
    Format fmt_;
    const std::string& path_;
    bool swap_ = false;
};

}  // namespace

PartMesh parse_ply(const std::string& b, const std::string& path) {
    const Header h = parse_header(b, path);
    PartMesh part;
    part.name = fs::path(path).stem().string();
    BodyReader rd(b, h.data_offset, h.format, path);
    bool seen_vertex = false;
    for (const Element& e : h.elements) {
        if (e.name == "vertex") {
            seen_vertex = true;
            int ix = -1, iy = -1, iz = -1, inx = -1, iny = -1, inz = -1;
            for (size_t k = 0; k < e.props.size(); ++k) {
                const auto& n = e.props[k].name;
                if (e.props[k].count_type != PType::None) continue;
                if (n == "x") ix = int(k);
                else if (n == "y") iy = int(k);
                else if (n == "z") iz = int(k);
                else if (n == "nx") inx = int(k);
                else if (n == "ny") iny = int(k);
                else if (n == "nz") inz = int(k);
            }
            if (ix < 0 || iy < 0 || iz < 0)
                throw DataError(path, "", "PLY vertex element lacks x, y or z");
            const bool normals = inx >= 0 && iny >= 0 && inz >= 0;
            size_t min_bytes = 0;
            for (const auto& p : e.props)
                min_bytes += type_size(p.count_type != PType::None ? p.count_type : p.type);
            rd.require(e.count, min_bytes, "vertices");
            part.vertices.resize(3 * e.count);
            if (normals) part.normals.resize(3 * e.count);
            std::vector<double> vals(e.props.size());
            for (size_t i = 0; i < e.count; ++i) {
                for (size_t k = 0; k < e.props.size(); ++k) {
                    const auto& p = e.props[k];
                    if (p.count_type != PType::None) {
                        const size_t c = size_t(rd.next(p.count_type, "vertex list"));
                        for (size_t j = 0; j < c; ++j) rd.next(p.type, "vertex list");
                        vals[k] = 0;
                    } else {
                        vals[k] = rd.next(p.type, "vertices");
                    }
                }
                part.vertices[3 * i] = float(vals[ix]);
                part.vertices[3 * i + 1] = float(vals[iy]);
                part.vertices[3 * i + 2] = float(vals[iz]);
                if (normals) {
                    part.normals[3 * i] = float(vals[inx]);
                    part.normals[3 * i + 1] = float(vals[iny]);
                    part.normals[3 * i + 2] = float(vals[inz]);
                }
            }
        } else if (e.name == "face") {
            int il = -1;
            for (size_t k = 0; k < e.props.size(); ++k)
                if (e.props[k].count_type != PType::None &&
                    (e.props[k].name == "vertex_indices" || e.props[k].name == "vertex_index" ||
                     il < 0))
                    il = int(k);
            if (il < 0 && e.count > 0)
                throw DataError(path, "", "PLY face element has no index list");
            size_t min_bytes = 0;
            for (const auto& p : e.props)
                min_bytes += type_size(p.count_type != PType::None ? p.count_type : p.type);
            rd.require(e.count, min_bytes, "faces");
            part.faces.reserve(3 * e.count);
            std::vector<int64_t> poly;
            for (size_t i = 0; i < e.count; ++i) {
                for (size_t k = 0; k < e.props.size(); ++k) {
                    const auto& p = e.props[k];
                    if (p.count_type == PType::None) {
                        rd.next(p.type, "faces");
                        continue;
                    }
                    const double cd = rd.next(p.count_type, "faces");
                    const size_t c = size_t(cd);
                    if (int(k) != il) {
                        for (size_t j = 0; j < c; ++j) rd.next(p.type, "faces");
                        continue;
                    }
                    poly.resize(c);
                    for (size_t j = 0; j < c; ++j) poly[j] = int64_t(rd.next(p.type, "faces"));
                    if (c < 3)
                        throw DataError(path, "",
                                        "face " + std::to_string(i) + " has " + std::to_string(c) +
                                            " vertices (need >= 3)");
                    for (size_t j = 1; j + 1 < c; ++j) {
                        for (int64_t v : {poly[0], poly[j], poly[j + 1]}) {
                            if (v < 0 || v > INT32_MAX)
                                throw DataError(path, "",
                                                "face " + std::to_string(i) + " has vertex index " +
                                                    std::to_string(v));
                            part.faces.push_back(int32_t(v));
                        }
                    }
                }
            }
        } else {
            // Skip unknown elements (edges, materials, ...).
            for (size_t i = 0; i < e.count; ++i)
                for (const auto& p : e.props) {
                    if (p.count_type != PType::None) {
                        const size_t c = size_t(rd.next(p.count_type, e.name.c_str()));
                        for (size_t j = 0; j < c; ++j) rd.next(p.type, e.name.c_str());
                    } else {
                        rd.next(p.type, e.name.c_str());
                    }
                }
        }
    }
    if (!seen_vertex) throw DataError(path, "", "PLY file has no vertex element");
    return part;
}

PartMesh read_ply(const std::string& path) { return parse_ply(read_file_bytes(path), path); }

PlyHeaderInfo read_ply_header(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw DataError(path, "", std::string("cannot open: ") + std::strerror(errno));
    std::string buf;
    char chunk[4096];
    while (buf.find("end_header") == std::string::npos && buf.size() < (1u << 20)) {
        in.read(chunk, sizeof(chunk));
        if (in.gcount() <= 0) break;
        buf.append(chunk, size_t(in.gcount()));
    }
    const size_t e = buf.find("end_header");
    if (e != std::string::npos) {
        const size_t nl = buf.find('\n', e);
        if (nl != std::string::npos) buf.resize(nl + 1);
    }
    const Header h = parse_header(buf, path);
    PlyHeaderInfo info;
    for (const auto& el : h.elements) {
        if (el.name == "vertex") {
            info.vertices = el.count;
            int n = 0;
            for (const auto& p : el.props)
                n += (p.name == "nx" || p.name == "ny" || p.name == "nz");
            info.has_normals = (n == 3);
        } else if (el.name == "face") {
            info.faces = el.count;
        }
    }
    return info;
}

std::string encode_ply(const PartMesh& part) {
    const size_t n = part.num_vertices(), m = part.num_faces();
    const bool normals = !part.normals.empty();
    std::ostringstream hs;
    hs << "ply\nformat binary_little_endian 1.0\ncomment written by rpf-cl\n"
       << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n";
    if (normals) hs << "property float nx\nproperty float ny\nproperty float nz\n";
    if (m) hs << "element face " << m << "\nproperty list uchar int vertex_indices\n";
    hs << "end_header\n";
    std::string out = hs.str();
    const size_t stride = normals ? 6 : 3;
    out.reserve(out.size() + n * stride * 4 + m * 13);
    for (size_t i = 0; i < n; ++i) {
        out.append(reinterpret_cast<const char*>(&part.vertices[3 * i]), 12);
        if (normals) out.append(reinterpret_cast<const char*>(&part.normals[3 * i]), 12);
    }
    for (size_t f = 0; f < m; ++f) {
        out.push_back(char(3));
        out.append(reinterpret_cast<const char*>(&part.faces[3 * f]), 12);
    }
    return out;
}

void write_ply(const std::string& path, const PartMesh& part) {
    atomic_write_file(path, encode_ply(part));
}

// ------------------------------------------------------------------------------------------
// OBJ / STL / OFF through OpenMesh

static PartMesh read_with_openmesh(const std::string& path) {
    if (!fs::exists(path)) throw DataError(path, "", "file not found");
    using Mesh = OpenMesh::TriMesh_ArrayKernelT<>;
    Mesh mesh;
    mesh.request_vertex_normals();
    OpenMesh::IO::Options opt = OpenMesh::IO::Options::VertexNormal;
    omerr().disable();
    omlog().disable();
    const bool ok = OpenMesh::IO::read_mesh(mesh, path, opt);
    if (!ok) throw DataError(path, "", "OpenMesh could not read the file (corrupt or unsupported)");
    std::string ext = fs::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    if (ext == ".off") {
        // OpenMesh accepts a truncated OFF file silently: compare with the declared counts.
        std::ifstream in(path);
        std::string tag;
        long long nv = -1, nf = -1;
        in >> tag >> nv >> nf;
        if (tag.find("OFF") != std::string::npos && nv >= 0 && nf >= 0 &&
            (mesh.n_vertices() < size_t(nv) || mesh.n_faces() < size_t(nf)))
            throw DataError(path, "",
                            "OFF file declares " + std::to_string(nv) + " vertices and " +
                                std::to_string(nf) + " faces but only " +
                                std::to_string(mesh.n_vertices()) + " and " +
                                std::to_string(mesh.n_faces()) +
                                " could be read (truncated file, or faces OpenMesh rejects "
                                "as non-manifold)");
    }
    PartMesh part;
    part.name = fs::path(path).stem().string();
    part.vertices.reserve(3 * mesh.n_vertices());
    for (auto vh : mesh.vertices()) {
        const auto& p = mesh.point(vh);
        part.vertices.insert(part.vertices.end(), {p[0], p[1], p[2]});
    }
    // STL has facet normals only, so no vertex normals are taken from it. A test failed once
    // with "NaN or Inf normals" on an STL part under ctest -j2; the likely cause (not verified
    // in OpenMesh's source) is its STL reader keeping the requested VertexNormal option without
    // writing vertex normals, i.e. uninitialised memory. The sampler uses face normals.
    if (opt.check(OpenMesh::IO::Options::VertexNormal) && ext != ".stl") {
        for (auto vh : mesh.vertices()) {
            const auto& n = mesh.normal(vh);
            part.normals.insert(part.normals.end(), {n[0], n[1], n[2]});
        }
    }
    for (auto fh : mesh.faces()) {
        for (auto vh : mesh.fv_range(fh)) part.faces.push_back(int32_t(vh.idx()));
    }
    return part;
}

PartMesh read_part_file(const std::string& path) {
    std::string ext = fs::path(path).extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return std::tolower(c); });
    if (ext == ".ply") return read_ply(path);
    if (ext == ".obj" || ext == ".stl" || ext == ".off") return read_with_openmesh(path);
    throw DataError(path, "", "unsupported part file type '" + ext + "' (use .ply .obj .stl .off)");
}

// ---- `rpf assemble` input ---------------------------------------------------------------

std::vector<std::string> list_part_files(const std::string& dir) {
    std::vector<std::string> files;
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec)) throw DataError(dir, "", "not a folder");
    for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
        if (!e.is_regular_file()) continue;
        std::string ext = e.path().extension().string();
        std::transform(ext.begin(), ext.end(), ext.begin(),
                       [](unsigned char c) { return std::tolower(c); });
        if (ext == ".ply" || ext == ".obj" || ext == ".stl" || ext == ".off")
            files.push_back(e.path().string());
    }
    std::sort(files.begin(), files.end());
    if (files.empty())
        throw DataError(dir, "", "no part files (.ply .obj .stl .off) in the folder");
    return files;
}

ObjectData load_part_files(const std::vector<std::string>& paths_in) {
    std::vector<std::string> paths = paths_in;
    if (paths.size() == 1 && std::filesystem::is_directory(paths[0]))
        paths = list_part_files(paths[0]);
    ObjectData obj;
    obj.dataset = "assemble";
    obj.key = "assemble";
    if (!paths.empty()) obj.source = std::filesystem::path(paths[0]).parent_path().string();
    for (const auto& p : paths) {
        PartMesh part = read_part_file(p);
        part.name = std::filesystem::path(p).filename().string();
        obj.parts.push_back(std::move(part));
    }
    try {
        validate_object(obj);
    } catch (const DataError& e) {
        // name the offending file when the problem is in one part
        for (const auto& p : paths)
            if (e.problem.find("'" + std::filesystem::path(p).filename().string() + "'") !=
                std::string::npos)
                throw DataError(p, "", e.problem);
        throw;
    }
    return obj;
}

}  // namespace rpf::data
