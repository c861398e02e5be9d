// Surface import through assimp (target quilt::io_assimp). assimp does the format work (triangulating
// polygons, splitting points/lines from triangles); quilt then flattens the node hierarchy,
// welds by exact position and drops degenerate triangles, so every format gives the same
// watertight index buffer for the same geometry.
#include "quilt/io_assimp.hpp"

#include <atomic>

#include "quilt/engine/io/surface_io.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <numeric>
#include <utility>
#include <vector>

#include <Eigen/Geometry>  // cross()
#include <assimp/Importer.hpp>
#include <assimp/config.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>


namespace quilt {
namespace {

using Mat4 = Eigen::Matrix4d;

Mat4 to_eigen(const aiMatrix4x4& m) {
  Mat4 r;
  r << m.a1, m.a2, m.a3, m.a4, m.b1, m.b2, m.b3, m.b4, m.c1, m.c2, m.c3, m.c4, m.d1, m.d2, m.d3,
      m.d4;
  return r;
}

/// Triangles of the flattened scene, before welding; vertex indices into `positions`.
struct Soup {
  std::vector<Vec3> positions;
  std::vector<std::array<int, 3>> triangles;
  long long points = 0, lines = 0;  ///< non-triangle primitives skipped
};

/// Appends one placed instance of `mesh`. Returns false if an index is out of range (assimp's
/// validation should already have caught it; checked again because this is file input).
bool append_instance(const aiMesh& mesh, const Mat4& transform, Soup& soup) {
  const bool mirrored = transform.topLeftCorner<3, 3>().determinant() < 0.0;
  const int base = static_cast<int>(soup.positions.size());
  for (unsigned v = 0; v < mesh.mNumVertices; ++v) {
    const aiVector3D& p = mesh.mVertices[v];
    const Eigen::Vector4d q = transform * Eigen::Vector4d(p.x, p.y, p.z, 1.0);
    soup.positions.emplace_back(q.head<3>());
  }
  for (unsigned f = 0; f < mesh.mNumFaces; ++f) {
    const aiFace& face = mesh.mFaces[f];
    if (face.mNumIndices == 1) ++soup.points;
    if (face.mNumIndices == 2) ++soup.lines;
    if (face.mNumIndices != 3) continue;  // Triangulate leaves only points and lines otherwise
    std::array<int, 3> t{};
    for (int k = 0; k < 3; ++k) {
      if (face.mIndices[k] >= mesh.mNumVertices) return false;
      t[static_cast<size_t>(k)] = base + static_cast<int>(face.mIndices[k]);
    }
    if (mirrored) std::swap(t[1], t[2]);  // a reflection turns outward winding inward
    soup.triangles.push_back(t);
  }
  return true;
}

/// Walks the node tree (iteratively: a hostile file may nest deeply) placing every mesh.
bool flatten_scene(const aiScene& scene, Soup& soup) {
  if (!scene.mRootNode) {  // no hierarchy: take the meshes as they are
    for (unsigned i = 0; i < scene.mNumMeshes; ++i)
      if (!append_instance(*scene.mMeshes[i], Mat4::Identity(), soup)) return false;
    return true;
  }
  std::vector<std::pair<const aiNode*, Mat4>> stack{{scene.mRootNode, Mat4::Identity()}};
  while (!stack.empty()) {
    auto [node, parent] = stack.back();
    stack.pop_back();
    const Mat4 world = parent * to_eigen(node->mTransformation);
    for (unsigned i = 0; i < node->mNumMeshes; ++i) {
      const unsigned m = node->mMeshes[i];
      if (m >= scene.mNumMeshes || !append_instance(*scene.mMeshes[m], world, soup)) return false;
    }
    // Children pushed in reverse so they are visited in file order (stable vertex order).
    for (unsigned c = node->mNumChildren; c-- > 0;) stack.emplace_back(node->mChildren[c], world);
  }
  return true;
}

/// For each vertex, the smallest index of a vertex at exactly the same position (−0 == +0).
/// Precondition: all coordinates finite (the sort needs a strict weak order).
std::vector<int> weld_exact(const std::vector<Vec3>& p) {
  std::vector<int> order(p.size());
  std::iota(order.begin(), order.end(), 0);
  auto less = [&](int a, int b) {
    for (int k = 0; k < 3; ++k)
      if (p[static_cast<size_t>(a)][k] != p[static_cast<size_t>(b)][k])
        return p[static_cast<size_t>(a)][k] < p[static_cast<size_t>(b)][k];
    return a < b;
  };
  std::sort(order.begin(), order.end(), less);
  std::vector<int> rep(p.size());
  for (size_t i = 0; i < order.size(); ++i) {
    const auto o = static_cast<size_t>(order[i]);
    const bool same = i > 0 && p[o] == p[static_cast<size_t>(order[i - 1])];
    rep[o] = same ? rep[static_cast<size_t>(order[i - 1])] : order[i];
  }
  return rep;
}

}  // namespace

static Result<SurfaceMesh> import_with_assimp(const std::string& path, Warnings& warnings) {
  // Checked first so a missing file gets a plain message rather than assimp's.
  if (!std::ifstream(path, std::ios::binary)) return Error{path, 0, "", "cannot open"};

  Assimp::Importer importer;
  // Without normals, texture coordinates and colours, JoinIdenticalVertices welds by position
  // alone; the rest is dropped because quilt reads only geometry.
  importer.SetPropertyInteger(
      AI_CONFIG_PP_RVC_FLAGS,
      aiComponent_NORMALS | aiComponent_TANGENTS_AND_BITANGENTS | aiComponent_COLORS |
          aiComponent_TEXCOORDS | aiComponent_BONEWEIGHTS | aiComponent_ANIMATIONS |
          aiComponent_TEXTURES | aiComponent_LIGHTS | aiComponent_CAMERAS | aiComponent_MATERIALS);
  // A file with bones but no meshes would otherwise come back as a made-up skeleton mesh.
  importer.SetPropertyBool(AI_CONFIG_IMPORT_NO_SKELETON_MESHES, true);
  const unsigned flags = aiProcess_ValidateDataStructure | aiProcess_RemoveComponent |
                         aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                         aiProcess_SortByPType;
  const aiScene* scene = nullptr;
  try {
    scene = importer.ReadFile(path, flags);
  } catch (const std::exception& e) {  // assimp catches its own; bad_alloc may still escape
    return Error{path, 0, "", std::string("assimp could not read the file: ") + e.what()};
  }
  if (!scene) {
    std::string why = importer.GetErrorString();
    if (why.empty()) why = "unknown error";
    return Error{path, 0, "", "assimp could not read the file: " + why};
  }

  Soup soup;
  if (!flatten_scene(*scene, soup))
    return Error{path, 0, "", "a face refers to a vertex that does not exist"};
  for (size_t i = 0; i < soup.positions.size(); ++i)
    if (!soup.positions[i].allFinite())
      return Error{path, 0, "",
                   "vertex " + std::to_string(i) +
                       " has a non-finite coordinate (after its "
                       "node transform)"};
  if (soup.points + soup.lines > 0)
    warnings.push_back(path + ": ignored " + std::to_string(soup.points) + " points and " +
                       std::to_string(soup.lines) + " lines (only triangles are kept)");

  // Weld, then drop triangles that collapsed or have (near) zero area.
  const std::vector<int> rep = weld_exact(soup.positions);
  Vec3 lo = Vec3::Constant(INFINITY), hi = Vec3::Constant(-INFINITY);
  for (const auto& t : soup.triangles)
    for (int v : t) {
      lo = lo.cwiseMin(soup.positions[static_cast<size_t>(v)]);
      hi = hi.cwiseMax(soup.positions[static_cast<size_t>(v)]);
    }
  const double diag = soup.triangles.empty() ? 0.0 : (hi - lo).norm();
  const double min_double_area = 2.0 * 1e-12 * diag * diag;
  std::vector<std::array<int, 3>> kept;
  kept.reserve(soup.triangles.size());
  long long degenerate = 0;
  for (auto t : soup.triangles) {
    for (int& v : t) v = rep[static_cast<size_t>(v)];
    const Vec3& a = soup.positions[static_cast<size_t>(t[0])];
    const Vec3& b = soup.positions[static_cast<size_t>(t[1])];
    const Vec3& c = soup.positions[static_cast<size_t>(t[2])];
    const bool collapsed = t[0] == t[1] || t[1] == t[2] || t[0] == t[2];
    if (collapsed || (b - a).cross(c - a).norm() <= min_double_area) {
      ++degenerate;
      continue;
    }
    kept.push_back(t);
  }
  if (degenerate > 0)
    warnings.push_back(path + ": dropped " + std::to_string(degenerate) + " zero-area triangles");
  if (kept.empty())
    return Error{path, 0, "",
                 degenerate > 0
                     ? "no triangles (all " + std::to_string(degenerate) + " have zero area)"
                     : std::string("no triangles")};

  // Renumber the referenced vertices, keeping their file order.
  std::vector<int> index(soup.positions.size(), -1);
  for (const auto& t : kept)
    for (int v : t) index[static_cast<size_t>(v)] = 0;
  int n = 0;
  for (int& i : index)
    if (i == 0) i = n++;
  SurfaceMesh mesh;
  mesh.source = path;
  mesh.positions.resize(3, n);
  for (size_t v = 0; v < index.size(); ++v)
    if (index[v] >= 0) mesh.positions.col(index[v]) = soup.positions[v];
  mesh.triangles.reserve(kept.size());
  for (const auto& t : kept)
    mesh.triangles.push_back({index[static_cast<size_t>(t[0])], index[static_cast<size_t>(t[1])],
                              index[static_cast<size_t>(t[2])]});
  return mesh;
}

void enable_assimp_import() { set_surface_importer(&import_with_assimp); }

}  // namespace quilt
