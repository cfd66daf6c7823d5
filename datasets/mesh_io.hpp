// Part-file input/output: our own strict PLY reader (ASCII and binary, meshes and point-only
// parts, header-only probe) and binary PLY writer, OBJ/STL/OFF through OpenMesh, and the
// atomic write helper (temp file + rename) used by every writer in rpf::data.
#pragma once
#include <string>
#include <vector>

#include "datasets/common.hpp"

namespace rpf::data {

// Reads one part file by extension: .ply (own reader), .obj/.stl/.off (OpenMesh).
// Throws DataError naming the file on any problem (missing, truncated, malformed header, ...).
// Polygons are fan-triangulated. The part's name is the file stem.
PartMesh read_part_file(const std::string& path);

PartMesh read_ply(const std::string& path);
PartMesh parse_ply(const std::string& bytes, const std::string& path_for_errors);

struct PlyHeaderInfo {
    size_t vertices = 0, faces = 0;
    bool has_normals = false;
};
// Reads only the header (cheap; used by `rpf data info`).
PlyHeaderInfo read_ply_header(const std::string& path);

// Binary little-endian PLY: x y z [nx ny nz] float, faces as "list uchar int".
std::string encode_ply(const PartMesh& part);
void write_ply(const std::string& path, const PartMesh& part);

// Writes bytes to path whole or not at all (rpf::write_file_atomic: temp file + rename), creating
// its folder; throws DataError naming the path.
void atomic_write_file(const std::string& path, const std::string& bytes);
std::string read_file_bytes(const std::string& path);

// `rpf assemble` input: one part per file (.ply .obj .stl .off), in any placement and units.
// A single folder stands for its part files in sorted order. Validated (throws DataError
// naming the offending file).
ObjectData load_part_files(const std::vector<std::string>& paths);
std::vector<std::string> list_part_files(const std::string& dir);

}  // namespace rpf::data
