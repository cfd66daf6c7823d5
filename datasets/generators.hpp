// Generated assembly data: closed-mesh checks (watertight, manifold, oriented), capped plane
// cuts, the paper's cylinder toy set and random-plane fracture of any watertight mesh
// (registration pairs: pairs.hpp). Outputs are ObjectData in the
// assembled pose, written with the dataset writers of tools.hpp (make_dataset_writer).
#pragma once
#include <array>
#include <string>
#include <vector>

#include "datasets/common.hpp"

namespace rpf::data {

struct Plane {
    std::array<double, 3> n{0, 1, 0};  // unit normal; the positive side is n.x > d
    double d = 0;
};

// Welds exactly coincident vertices (STL/OBJ soups) and drops unreferenced ones.
PartMesh weld_vertices(const PartMesh& m);

// Empty string if the mesh is closed, edge- and vertex-manifold, consistently oriented and free
// of degenerate faces; otherwise a sentence naming the first problem found.
std::string closed_mesh_problem(const PartMesh& m);

// Signed volume (divergence theorem) and surface area.
double mesh_volume(const PartMesh& m);
double mesh_area(const PartMesh& m);

// Cuts a closed mesh by a plane into the parts above and below, each closed by a planar cap
// (polygons with holes supported). Throws DataError if the plane passes through a vertex
// (callers perturb the plane and retry) or if the cap cannot be formed.
std::pair<PartMesh, PartMesh> cut_closed_mesh(const PartMesh& m, const Plane& plane);

// Closed cylinder, axis along +y from y = 0 to y = height, `segments` around.
PartMesh make_cylinder(double height, double diameter, int segments = 48);

enum class CylinderCut { Horizontal, Axial, Random };
// The paper's toy object: height and diameter ~ U[0.2, 1.0] (metres), two capped parts.
// Horizontal: plane y = U(0.2, 0.8) h; Axial: a plane through the axis at a random angle;
// Random: a uniformly oriented plane through a point near the centre.
ObjectData make_cut_cylinder(double height, double diameter, CylinderCut cut, Rng& rng);

// Cuts a closed mesh into `parts` closed parts by random planes (the largest-volume part is cut
// each time). Throws DataError naming `source` if the mesh is not closed / manifold.
ObjectData fracture_mesh(const PartMesh& mesh, int parts, Rng& rng, const std::string& source = "");

}  // namespace rpf::data
