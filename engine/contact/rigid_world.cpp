// RigidWorld (rigid_world.hpp): Bullet bodies built from RigidDesc, and the point queries the
// deformable contact stage needs.
//
// Point queries are exact signed distances written here rather than GJK/EPA: EPA's accuracy
// is far coarser than the 1e-9 the coupling needs, and GJK alone cannot report penetration.
// The formulas are checked against Bullet's own btGjkPairDetector in rigid_world_test.cpp.
// Meshes use Bullet's BVH (btBvhTriangleMeshShape::processAllTriangles) to find candidate
// triangles and exact point–triangle distances with angle-weighted pseudo-normals for the
// sign (Bærentzen & Aanæs 2005), which is correct at edges and vertices, not only on faces.
#include "quilt/engine/contact/rigid_world.hpp"

#include <btBulletDynamicsCommon.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <numbers>
#include <optional>
#include <tuple>
#include <utility>

#include "quilt/engine/io/surface_io.hpp"

namespace quilt {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// Bullet's default box margin (0.04 m) rounds the box's edges and corners by that radius in
// GJK-based contacts; a margin relative to the box keeps the rounding invisible while
// leaving GJK a non-degenerate core. Faces are exact whatever the margin.
constexpr double kBoxMarginFraction = 1e-3;  // of the smallest half-extent
// Bullet's quantized BVH keeps a triangle index in 21 bits.
constexpr int kMaxMeshTriangles = (1 << 21) - 1;
constexpr int kLatheSegments = 32;   // around the axis, for sphere and capsule rendering
constexpr int kSphereRings = 16;     // pole to pole
constexpr int kHemisphereRings = 8;  // pole to equator

Vec3 to_eigen(const btVector3& v) { return Vec3(v.x(), v.y(), v.z()); }
btVector3 to_bt(const Vec3& v) { return btVector3(v.x(), v.y(), v.z()); }
Mat3 to_eigen_mat(const btMatrix3x3& m) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r(i, j) = m[i][j];
  return r;
}
btMatrix3x3 to_bt_mat(const Mat3& m) {
  return btMatrix3x3(m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), m(2, 0), m(2, 1),
                     m(2, 2));
}

/// `q` as given when it is a unit quaternion to round-off (a recorded pose), else normalized.
Eigen::Quaterniond unit_quaternion(const Eigen::Quaterniond& q) {
  return std::abs(q.squaredNorm() - 1.0) <= 8 * std::numeric_limits<double>::epsilon() ? q : q.normalized();
}

Mat3 rotation_xyz_deg(const Vec3& deg) {
  const double k = std::numbers::pi / 180.0;
  return (Eigen::AngleAxisd(deg.z() * k, Vec3::UnitZ()) *
          Eigen::AngleAxisd(deg.y() * k, Vec3::UnitY()) *
          Eigen::AngleAxisd(deg.x() * k, Vec3::UnitX()))
      .toRotationMatrix();
}

std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// ---- triangle meshes ----------------------------------------------------------------------

// Which part of a triangle a closest point lies on; decides the pseudo-normal.
enum Feature { kFace, kVertex0, kVertex1, kVertex2, kEdge01, kEdge12, kEdge20 };

/// Closest point to p on triangle (a, b, c) (Ericson, Real-Time Collision Detection §5.1.5).
Vec3 closest_on_triangle(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c,
                         Feature& feature) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return feature = kVertex0, a;
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return feature = kVertex1, b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return feature = kEdge01, a + (d1 / (d1 - d3)) * ab;
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return feature = kVertex2, c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return feature = kEdge20, a + (d2 / (d2 - d6)) * ac;
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0)
    return feature = kEdge12, b + ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b);
  const double denom = 1.0 / (va + vb + vc);
  return feature = kFace, a + ab * (vb * denom) + ac * (vc * denom);
}

struct TriMesh {
  std::vector<Vec3> vertices;                     // body frame
  std::vector<std::array<int, 3>> triangles;      // outward winding when closed
  std::vector<Vec3> face_normals;                 // unit
  std::vector<std::array<Vec3, 3>> edge_normals;  // edge k = corners (k, k+1); unnormalised
  std::vector<Vec3> vertex_normals;               // angle-weighted; unnormalised
  Vec3 lo = Vec3::Zero(), hi = Vec3::Zero();
  double diagonal = 0.0;
  // Bullet reads these in place (btTriangleIndexVertexArray does not copy).
  std::vector<double> bt_vertices;
  std::vector<int> bt_indices;
  std::unique_ptr<btTriangleIndexVertexArray> bt_array;

  Vec3 pseudo_normal(int tri, Feature f) const {
    switch (f) {
      case kFace: return face_normals[tri];
      case kVertex0:
      case kVertex1:
      case kVertex2: return vertex_normals[triangles[tri][f - kVertex0]];
      default: return edge_normals[tri][f - kEdge01];
    }
  }
};

struct HalfEdge {
  int lo, hi, tri, slot;
  bool forward;  // lo → hi in the triangle's winding
  auto key() const { return std::tie(lo, hi, tri, slot); }
};

/// Half-edges sorted so the uses of one undirected edge are adjacent.
std::vector<HalfEdge> sorted_half_edges(const std::vector<std::array<int, 3>>& tris) {
  std::vector<HalfEdge> h;
  h.reserve(tris.size() * 3);
  for (int t = 0; t < static_cast<int>(tris.size()); ++t)
    for (int k = 0; k < 3; ++k) {
      const int a = tris[t][k], b = tris[t][(k + 1) % 3];
      h.push_back({std::min(a, b), std::max(a, b), t, k, a < b});
    }
  std::sort(h.begin(), h.end(),
            [](const HalfEdge& x, const HalfEdge& y) { return x.key() < y.key(); });
  return h;
}

Error mesh_error(const std::string& key, const std::string& path, const std::string& what) {
  return Error{"", 0, key, "triangle mesh '" + path + "': " + what};
}

/// Reads, welds and cleans a triangle surface, orients it outward when it is closed, and
/// computes the pseudo-normals. `key` is "rigid.<name>.mesh".
Result<std::unique_ptr<TriMesh>> load_tri_mesh(const std::string& path, const std::string& key,
                                               Warnings& warnings) {
  if (path.empty()) return Error{"", 0, key, "missing: a mesh needs a triangle surface file"};
  // The importer (quilt::io_assimp) reads the file, flattens its node transforms, welds by
  // exact position (assimp keeps vertices apart that differ only in normals or texture
  // coordinates, which would leave every hard edge open) and drops zero-area triangles.
  Warnings load_warnings;
  auto surface = load_surface_mesh(path, load_warnings);
  if (!surface.ok()) return mesh_error(key, path, surface.error().message);
  for (const std::string& w : load_warnings) warnings.push_back(key + ": " + w);
  auto m = std::make_unique<TriMesh>();
  m->vertices.reserve(static_cast<std::size_t>(surface->vertex_count()));
  for (int v = 0; v < surface->vertex_count(); ++v) m->vertices.emplace_back(surface->positions.col(v));
  m->triangles = std::move(surface->triangles);
  const int nt = static_cast<int>(m->triangles.size());
  if (nt == 0) return mesh_error(key, path, "has no triangles of non-zero area");
  if (nt > kMaxMeshTriangles)
    return mesh_error(key, path,
                      "has " + std::to_string(nt) + " triangles; at most " +
                          std::to_string(kMaxMeshTriangles) + " are supported");

  // Topology: inside/outside is only meaningful for a closed, consistently wound surface.
  int open = 0, non_manifold = 0, misoriented = 0;
  {
    const auto h = sorted_half_edges(m->triangles);
    for (size_t i = 0; i < h.size();) {
      size_t j = i;
      while (j < h.size() && h[j].lo == h[i].lo && h[j].hi == h[i].hi) ++j;
      if (j - i == 1)
        ++open;
      else if (j - i > 2)
        ++non_manifold;
      else if (h[i].forward == h[i + 1].forward)
        ++misoriented;
      i = j;
    }
  }
  const bool closed = open == 0 && non_manifold == 0 && misoriented == 0;
  if (!closed)
    warnings.push_back(key + ": '" + path + "' is not a closed, consistently wound surface (" +
                       std::to_string(open) + " open, " + std::to_string(non_manifold) +
                       " non-manifold, " + std::to_string(misoriented) +
                       " inconsistently wound edges); inside/outside of points may be wrong");
  double volume6 = 0.0;
  for (const auto& t : m->triangles)
    volume6 += m->vertices[t[0]].dot(m->vertices[t[1]].cross(m->vertices[t[2]]));
  if (closed && volume6 < 0) {
    for (auto& t : m->triangles) std::swap(t[1], t[2]);
    warnings.push_back(key + ": '" + path + "' is wound inward; its triangles were flipped");
  }

  // Pseudo-normals.
  m->face_normals.resize(nt);
  m->edge_normals.assign(nt, {Vec3::Zero(), Vec3::Zero(), Vec3::Zero()});
  m->vertex_normals.assign(m->vertices.size(), Vec3::Zero());
  for (int t = 0; t < nt; ++t) {
    const auto& tri = m->triangles[t];
    const Vec3 n = (m->vertices[tri[1]] - m->vertices[tri[0]])
                       .cross(m->vertices[tri[2]] - m->vertices[tri[0]])
                       .normalized();
    m->face_normals[t] = n;
    for (int k = 0; k < 3; ++k) {
      const Vec3 e1 = m->vertices[tri[(k + 1) % 3]] - m->vertices[tri[k]];
      const Vec3 e2 = m->vertices[tri[(k + 2) % 3]] - m->vertices[tri[k]];
      m->vertex_normals[tri[k]] += std::atan2(e1.cross(e2).norm(), e1.dot(e2)) * n;
    }
  }
  const auto h = sorted_half_edges(m->triangles);
  for (size_t i = 0; i < h.size();) {
    size_t j = i;
    Vec3 sum = Vec3::Zero();
    for (; j < h.size() && h[j].lo == h[i].lo && h[j].hi == h[i].hi; ++j)
      sum += m->face_normals[h[j].tri];
    for (size_t k = i; k < j; ++k) m->edge_normals[h[k].tri][h[k].slot] = sum;
    i = j;
  }

  m->lo = m->hi = m->vertices[0];
  for (const Vec3& v : m->vertices) m->lo = m->lo.cwiseMin(v), m->hi = m->hi.cwiseMax(v);
  m->diagonal = (m->hi - m->lo).norm();

  m->bt_vertices.reserve(m->vertices.size() * 3);
  for (const Vec3& v : m->vertices)
    m->bt_vertices.insert(m->bt_vertices.end(), {v.x(), v.y(), v.z()});
  m->bt_indices.reserve(static_cast<size_t>(nt) * 3);
  for (const auto& t : m->triangles) m->bt_indices.insert(m->bt_indices.end(), t.begin(), t.end());
  btIndexedMesh part;
  part.m_numTriangles = nt;
  part.m_triangleIndexBase = reinterpret_cast<const unsigned char*>(m->bt_indices.data());
  part.m_triangleIndexStride = 3 * sizeof(int);
  part.m_numVertices = static_cast<int>(m->vertices.size());
  part.m_vertexBase = reinterpret_cast<const unsigned char*>(m->bt_vertices.data());
  part.m_vertexStride = 3 * sizeof(double);
  part.m_vertexType = PHY_DOUBLE;
  m->bt_array = std::make_unique<btTriangleIndexVertexArray>();
  m->bt_array->addIndexedMesh(part, PHY_INTEGER);
  return m;
}

/// Keeps the nearest of the triangles Bullet's BVH reports; ties go to the lower index so the
/// answer does not depend on traversal order.
struct NearestTriangle final : btTriangleCallback {
  NearestTriangle(const TriMesh& m, const Vec3& q) : mesh(m), query(q) {}
  void processTriangle(btVector3*, int, int index) override {
    const auto& t = mesh.triangles[index];
    Feature f;
    const Vec3 c = closest_on_triangle(query, mesh.vertices[t[0]], mesh.vertices[t[1]],
                                       mesh.vertices[t[2]], f);
    const double d2 = (query - c).squaredNorm();
    if (d2 < best_d2 || (d2 == best_d2 && index < best)) {
      best_d2 = d2, best = index, feature = f, point = c;
    }
  }
  const TriMesh& mesh;
  Vec3 query;
  double best_d2 = kInf;
  int best = -1;
  Feature feature = kFace;
  Vec3 point = Vec3::Zero();
};

// ---- bodies -------------------------------------------------------------------------------

/// Deletes what quilt made and leaves alone what a game lent it (adopted bodies, its world).
template <class T>
struct MaybeDelete {
  bool owned = true;
  void operator()(T* p) const {
    if (owned) delete p;
  }
};
template <class T>
using Handle = std::unique_ptr<T, MaybeDelete<T>>;

struct Body {
  RigidDesc desc;
  bool dynamic = false;
  bool kinematic = false;  // moved by set_kinematic_motion; infinite mass to everything else
  bool removed = false;    // by RigidWorld::remove: the index stays, the body is gone
  Vec3 kinematic_velocity = Vec3::Zero(), kinematic_angular_velocity = Vec3::Zero();
  Vec3 inertia = Vec3::Zero();  // principal moments about the centre, body frame
  std::unique_ptr<TriMesh> mesh;
  bool adopted = false;     // the game's btRigidBody (RigidWorld::adopt): never removed or deleted
  // The orientation as a unit quaternion, authoritative while the basis is still the one made
  // from it (`canonical_basis`; the identity's matrix is exactly the identity): a pose() read
  // and set_pose() of that quaternion in another world give the same basis bit for bit, which a
  // basis → quaternion → basis trip does not.
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  btMatrix3x3 canonical_basis = btMatrix3x3::getIdentity();
  Handle<btCollisionShape> shape;
  Handle<btRigidBody> rigid;  // last: destroyed before the shape it uses
};

/// The unit quaternion of a basis, as pose() reports one it did not make.
Eigen::Quaterniond quaternion_of(const btMatrix3x3& basis) { return Eigen::Quaterniond(to_eigen_mat(basis)).normalized(); }

/// Makes `q` the body's authoritative orientation; returns the basis made from it.
const btMatrix3x3& set_orientation(Body& b, const Eigen::Quaterniond& q) {
  b.orientation = q;
  b.canonical_basis = to_bt_mat(q.toRotationMatrix());
  return b.canonical_basis;
}

/// Makes the body's basis the one of its (unit) quaternion, and that quaternion authoritative.
/// After every step: Bullet integrates a matrix, which a quaternion record cannot give back
/// exactly; from here on the record can.
void canonicalize(Body& b) {
  if (b.removed || !b.rigid) return;
  btTransform t = b.rigid->getWorldTransform();
  if (t.getBasis() == b.canonical_basis) return;
  t.setBasis(set_orientation(b, quaternion_of(t.getBasis())));
  if (b.dynamic) {
    b.rigid->setCenterOfMassTransform(t);  // also refreshes the world inertia tensor
  } else {
    b.rigid->setWorldTransform(t);
    b.rigid->setInterpolationWorldTransform(t);
  }
}

/// Signed distance of a body-frame point to an analytic or mesh shape, with the closest
/// surface point and outward normal, all in the body frame.
struct LocalHit {
  double distance = 0.0;
  Vec3 point = Vec3::Zero();
  Vec3 normal = Vec3::UnitZ();
};

void round_hit(const Vec3& q, const Vec3& centre, double r, LocalHit& h) {
  const Vec3 d = q - centre;
  const double len = d.norm();
  h.normal = len > 0 ? Vec3(d / len) : Vec3::UnitZ();  // the centre itself: any direction
  h.distance = len - r;
  h.point = centre + r * h.normal;
}

void box_hit(const Vec3& q, const Vec3& half, LocalHit& h) {
  const Vec3 d = q.cwiseAbs() - half;
  if (d.maxCoeff() > 0) {  // outside: the clamped point is the closest
    h.point = q.cwiseMax(-half).cwiseMin(half);
    const Vec3 e = q - h.point;
    h.distance = e.norm();
    h.normal = e / h.distance;
    return;
  }
  int k = 0;
  h.distance = d.maxCoeff(&k);  // inside: the nearest face, the first on ties
  const double s = q[k] >= 0 ? 1.0 : -1.0;
  h.normal = s * Vec3::Unit(k);
  h.point = q;
  h.point[k] = s * half[k];
}

/// False when the point is at least `margin` outside. `reach` = max(margin, 0).
bool mesh_hit(const TriMesh& m, const btBvhTriangleMeshShape& shape, const Vec3& q, double margin,
              double reach, LocalHit& h) {
  NearestTriangle near(m, q);
  const auto search = [&](double s) {
    shape.processAllTriangles(&near, to_bt(q - Vec3::Constant(s)), to_bt(q + Vec3::Constant(s)));
  };
  search(reach);
  if (!(near.best_d2 <= reach * reach)) {
    // Nothing within reach: outside (no contact) unless the point is deep inside. Grow the
    // box until it holds a triangle no farther than its half-size — then it is the nearest.
    if ((q.array() < m.lo.array()).any() || (q.array() > m.hi.array()).any()) return false;
    const double first = std::max(reach, 1e-3 * m.diagonal);
    double s = reach;  // half-size of the box searched so far
    for (int i = 0; i < 64 && !(near.best_d2 <= s * s); ++i) {
      s = std::max(2 * s, first);
      search(s);
    }
    if (near.best < 0) return false;
  }
  const Vec3 pn = m.pseudo_normal(near.best, near.feature);
  const Vec3 dir = q - near.point;
  const double dist = std::sqrt(near.best_d2);
  const bool inside = dir.dot(pn) < 0;
  h.distance = inside ? -dist : dist;
  if (!(h.distance < margin)) return false;
  h.point = near.point;
  // On (or within rounding of) the surface the direction to the point means nothing.
  if (dist > 1e-9 * m.diagonal)
    h.normal = (inside ? -dir : dir) / dist;
  else
    h.normal = pn.norm() > 0 ? Vec3(pn.normalized()) : m.face_normals[near.best];
  return true;
}

Mat3 inertia_matrix(const Body& b, const Mat3& r) {
  return r * b.inertia.asDiagonal() * r.transpose();
}

// ---- validation ---------------------------------------------------------------------------

std::string label(const RigidDesc& d, int index) {
  return d.name.empty() ? "rigid[" + std::to_string(index) + "]" : "rigid." + d.name;
}

std::optional<Error> validate(const RigidDesc& d, const std::string& at) {
  const auto err = [&](const char* key, const std::string& what) {
    return Error{"", 0, at + "." + key, what};
  };
  const bool fixed = d.shape == RigidShape::Plane || d.shape == RigidShape::Mesh;
  if (!std::isfinite(d.mass) || d.mass < 0)
    return err("mass", "must be a finite number ≥ 0 (kg), got " + num(d.mass));
  if (d.kinematic && d.mass != 0)
    return err("mass", "a kinematic body is moved by the program: mass must be 0, got " + num(d.mass));
  if (d.kinematic && d.shape == RigidShape::Plane) return err("kinematic", "a plane cannot be kinematic");
  if (fixed && d.mass != 0)
    return err("mass", std::string("a ") + (d.shape == RigidShape::Plane ? "plane" : "mesh") +
                           " is always static: mass must be 0, got " + num(d.mass));
  if (!std::isfinite(d.friction) || d.friction < 0)
    return err("friction", "must be a finite number ≥ 0, got " + num(d.friction));
  if (!std::isfinite(d.restitution) || d.restitution < 0)
    return err("restitution", "must be a finite number ≥ 0, got " + num(d.restitution));
  if (!d.position.allFinite()) return err("position", "must be finite");
  if (!d.rotation_deg.allFinite()) return err("rotation_deg", "must be finite");
  if (!d.velocity.allFinite()) return err("velocity", "must be finite");
  if (!d.angular_velocity.allFinite()) return err("angular_velocity", "must be finite");
  switch (d.shape) {
    case RigidShape::Plane:
      if (!d.normal.allFinite() || !(d.normal.norm() > 0))
        return err("normal", "must be a finite, non-zero vector");
      if (!std::isfinite(d.offset)) return err("offset", "must be finite");
      break;
    case RigidShape::Box:
      if (!d.half_extents.allFinite() || !(d.half_extents.minCoeff() > 0))
        return err("half_extents", "must be finite and positive (m)");
      break;
    case RigidShape::Capsule:
      if (!std::isfinite(d.height) || d.height < 0)
        return err("height", "must be a finite number ≥ 0 (m), got " + num(d.height));
      [[fallthrough]];
    case RigidShape::Sphere:
      if (!std::isfinite(d.radius) || !(d.radius > 0))
        return err("radius", "must be a finite positive number (m), got " + num(d.radius));
      break;
    case RigidShape::Mesh: break;  // the file is checked when it is loaded
    default: return err("shape", "unknown shape");
  }
  return std::nullopt;
}

/// Principal moments of inertia of the solid shape about its centre (the capsule's exactly:
/// Bullet's own capsule inertia is that of its bounding box).
Vec3 principal_inertia(const RigidDesc& d) {
  const double m = d.mass;
  switch (d.shape) {
    case RigidShape::Box: {
      const Vec3 s = d.half_extents.cwiseAbs2();
      return m / 3.0 * Vec3(s.y() + s.z(), s.x() + s.z(), s.x() + s.y());
    }
    case RigidShape::Sphere: return Vec3::Constant(0.4 * m * d.radius * d.radius);
    case RigidShape::Capsule: {
      const double r = d.radius, h = d.height, r2 = r * r;
      const double vc = h, vs = 4.0 / 3.0 * r;  // volumes / (π r²)
      const double mc = m * vc / (vc + vs), ms = m * vs / (vc + vs);
      const double axial = mc * r2 / 2 + ms * 0.4 * r2;
      const double across =
          mc * (r2 / 4 + h * h / 12) + ms * (0.4 * r2 + h * h / 4 + 3 * h * r / 8);
      return Vec3(across, across, axial);
    }
    default: return Vec3::Zero();
  }
}

// ---- rendering helpers --------------------------------------------------------------------

/// Surface of revolution about z through `rings` (radius, z) from top to bottom, capped by
/// poles at `top` and `bottom`; outward winding.
void lathe(const std::vector<std::pair<double, double>>& rings, double top, double bottom,
           Mat3X& pos, std::vector<std::array<int, 3>>& tris) {
  const int s = kLatheSegments, nr = static_cast<int>(rings.size());
  pos.resize(3, 2 + nr * s);
  pos.col(0) = Vec3(0, 0, top);
  for (int i = 0; i < nr; ++i)
    for (int j = 0; j < s; ++j) {
      const double phi = 2 * std::numbers::pi * j / s;
      pos.col(1 + i * s + j) =
          Vec3(rings[i].first * std::cos(phi), rings[i].first * std::sin(phi), rings[i].second);
    }
  const int last = 1 + nr * s;
  pos.col(last) = Vec3(0, 0, bottom);
  const auto at = [&](int i, int j) { return 1 + i * s + (j % s); };
  tris.clear();
  for (int j = 0; j < s; ++j) tris.push_back({0, at(0, j), at(0, j + 1)});
  for (int i = 0; i + 1 < nr; ++i)
    for (int j = 0; j < s; ++j) {
      tris.push_back({at(i, j), at(i + 1, j), at(i + 1, j + 1)});
      tris.push_back({at(i, j), at(i + 1, j + 1), at(i, j + 1)});
    }
  for (int j = 0; j < s; ++j) tris.push_back({last, at(nr - 1, j + 1), at(nr - 1, j)});
}

void box_surface(const Vec3& h, Mat3X& pos, std::vector<std::array<int, 3>>& tris) {
  pos.resize(3, 24);  // four corners per face so each face renders flat
  tris.clear();
  int v = 0;
  for (int k = 0; k < 3; ++k)
    for (double s : {1.0, -1.0}) {
      const int a = (k + 1) % 3, b = (k + 2) % 3;  // e_a × e_b = e_k
      const double ua[4] = {-1, 1, 1, -1}, ub[4] = {-1, -1, 1, 1};
      for (int c = 0; c < 4; ++c) {
        Vec3 p;
        p[k] = s * h[k];
        p[a] = ua[c] * h[a];
        p[b] = ub[c] * h[b];
        pos.col(v + c) = p;
      }
      if (s > 0)
        tris.push_back({v, v + 1, v + 2}), tris.push_back({v, v + 2, v + 3});
      else
        tris.push_back({v, v + 2, v + 1}), tris.push_back({v, v + 3, v + 2});
      v += 4;
    }
}

}  // namespace

// ---- RigidWorld ---------------------------------------------------------------------------

/// One body from its description (validated here), not yet in the dynamics world.
static Result<Body> make_body(const RigidDesc& desc, const std::string& at, Warnings& warnings) {
  Body b;
  b.desc = desc;
  RigidDesc& d = b.desc;
  if (auto e = validate(d, at)) return *e;
  b.dynamic = d.mass > 0;
  if (!b.dynamic && !d.kinematic && (d.velocity.squaredNorm() > 0 || d.angular_velocity.squaredNorm() > 0))
    warnings.push_back(
        at + ": a static body does not move; velocity and angular_velocity are ignored");

  switch (d.shape) {
    case RigidShape::Plane:
      d.normal.normalize();
      b.shape.reset(new btStaticPlaneShape(to_bt(d.normal), d.offset));
      break;
    case RigidShape::Box:
      b.shape.reset(new btBoxShape(to_bt(d.half_extents)));
      b.shape->setMargin(kBoxMarginFraction * d.half_extents.minCoeff());
      break;
    case RigidShape::Sphere: b.shape.reset(new btSphereShape(d.radius)); break;
    case RigidShape::Capsule:
      b.shape.reset(new btCapsuleShapeZ(d.radius, d.height));
      break;
    case RigidShape::Mesh: {
      auto m = load_tri_mesh(d.mesh, at + ".mesh", warnings);
      if (!m.ok()) return m.error();
      b.mesh = std::move(m).value();
      b.shape.reset(new btBvhTriangleMeshShape(b.mesh->bt_array.get(), true));
      break;
    }
  }
  b.inertia = principal_inertia(d);

  btTransform start;
  start.setIdentity();  // planes are placed by normal and offset alone
  if (d.shape != RigidShape::Plane) {
    start.setOrigin(to_bt(d.position));
    start.setBasis(to_bt_mat(rotation_xyz_deg(d.rotation_deg)));
  }
  btRigidBody::btRigidBodyConstructionInfo info(d.mass, nullptr, b.shape.get(), to_bt(b.inertia));
  info.m_startWorldTransform = start;
  info.m_friction = d.friction;
  info.m_restitution = d.restitution;
  b.rigid.reset(new btRigidBody(info));
  // What Bullet integrates with (its inverse mass and inertia) is what the coupling uses, for
  // quilt's bodies as for a game's adopted ones.
  if (b.dynamic) {
    b.desc.mass = 1.0 / b.rigid->getInvMass();
    b.inertia = to_eigen(b.rigid->getInvInertiaDiagLocal()).cwiseInverse();
  }
  // Sleeping bodies ignore applied forces; coupling forces must always act.
  b.rigid->setActivationState(DISABLE_DEACTIVATION);
  b.kinematic = d.kinematic;
  if (b.kinematic) {
    b.rigid->setCollisionFlags(b.rigid->getCollisionFlags() | btCollisionObject::CF_KINEMATIC_OBJECT);
    b.kinematic_velocity = d.velocity;
    b.kinematic_angular_velocity = d.angular_velocity;
  }
  if (b.dynamic) {
    b.rigid->setLinearVelocity(to_bt(d.velocity));
    b.rigid->setAngularVelocity(to_bt(d.angular_velocity));
  }
  canonicalize(b);
  return b;
}

struct RigidWorld::Impl {
  // Declaration order is construction order; the world is destroyed before its parts.
  // Empty when the world is a game's (attach): then only `world` is set, and not owned.
  std::unique_ptr<btDefaultCollisionConfiguration> config;
  std::unique_ptr<btCollisionDispatcher> dispatcher;
  std::unique_ptr<btDbvtBroadphase> broadphase;
  std::unique_ptr<btSequentialImpulseConstraintSolver> solver;
  Handle<btDiscreteDynamicsWorld> world;
  bool steps = true;  ///< step() advances the Bullet world (false: the game steps it)
  std::vector<Body> bodies;                 // by slot
  std::vector<std::uint32_t> generations;   // by slot: bumped when its body is removed
  std::vector<int> free_slots;              // removed bodies' slots, reused LIFO

  // Where the next body goes: the most recently freed slot (so a game that spawns and removes
  // projectiles keeps its arrays and loops the size of what lives), or a new one.
  int next_slot() const { return free_slots.empty() ? static_cast<int>(bodies.size()) : free_slots.back(); }
  int place(Body&& b) {
    const int slot = next_slot();
    if (!free_slots.empty()) {
      free_slots.pop_back();
      bodies[static_cast<std::size_t>(slot)] = std::move(b);
    } else {
      bodies.push_back(std::move(b));
      generations.push_back(0);
    }
    return slot;
  }

  ~Impl() {
    for (auto& b : bodies)
      if (!b.removed && !b.adopted && b.rigid && b.rigid->isInWorld()) world->removeRigidBody(b.rigid.get());
  }
  const btTransform& xf(int i) const { return bodies[i].rigid->getWorldTransform(); }
  bool valid(int i) const { return i >= 0 && i < static_cast<int>(bodies.size()) && !bodies[i].removed; }
};

RigidWorld::RigidWorld(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
RigidWorld::RigidWorld(RigidWorld&&) noexcept = default;
RigidWorld& RigidWorld::operator=(RigidWorld&&) noexcept = default;
RigidWorld::~RigidWorld() = default;

Result<RigidWorld> RigidWorld::create(const std::vector<RigidDesc>& descs, const Vec3& gravity,
                                      Warnings& warnings) {
  if (!gravity.allFinite()) return Error{"", 0, "simulation.gravity", "must be finite"};
  auto w = std::make_unique<Impl>();
  w->config = std::make_unique<btDefaultCollisionConfiguration>();
  w->dispatcher = std::make_unique<btCollisionDispatcher>(w->config.get());
  w->broadphase = std::make_unique<btDbvtBroadphase>();
  w->solver = std::make_unique<btSequentialImpulseConstraintSolver>();
  w->world.reset(new btDiscreteDynamicsWorld(w->dispatcher.get(), w->broadphase.get(), w->solver.get(),
                                             w->config.get()));
  w->world->setGravity(to_bt(gravity));
  w->bodies.reserve(descs.size());

  for (int i = 0; i < static_cast<int>(descs.size()); ++i) {
    for (int j = 0; j < i; ++j)
      if (!descs[i].name.empty() && descs[j].name == descs[i].name)
        return Error{"", 0, label(descs[i], i) + ".name", "names a second rigid body; names must be unique"};
    auto body = make_body(descs[i], label(descs[i], i), warnings);
    if (!body.ok()) return body.error();
    w->world->addRigidBody(body->rigid.get());
    w->place(std::move(body.value()));
  }
  return RigidWorld(std::move(w));
}

int RigidWorld::body_count() const { return static_cast<int>(impl_->bodies.size()); }

int RigidWorld::live_count() const { return body_count() - static_cast<int>(impl_->free_slots.size()); }

int RigidWorld::handle(int slot) const {
  if (!impl_->valid(slot)) return -1;
  return slot | static_cast<int>(impl_->generations[static_cast<std::size_t>(slot)] << kSlotBits);
}

int RigidWorld::slot(int handle) const {
  if (handle < 0) return -1;
  const int s = handle & kSlotMask;
  if (!impl_->valid(s) || impl_->generations[static_cast<std::size_t>(s)] != static_cast<std::uint32_t>(handle >> kSlotBits))
    return -1;
  return s;
}

int RigidWorld::find(const std::string& name) const {
  for (int i = 0; i < body_count(); ++i)
    if (!impl_->bodies[i].removed && impl_->bodies[i].desc.name == name) return i;
  return -1;
}

const RigidDesc& RigidWorld::desc(int body) const {
  QUILT_ASSERT(impl_->valid(body), "rigid body index out of range");
  static const RigidDesc none;
  return impl_->valid(body) ? impl_->bodies[body].desc : none;
}

bool RigidWorld::is_dynamic(int body) const {
  return impl_->valid(body) && impl_->bodies[body].dynamic;
}

double RigidWorld::mass(int body) const {
  return impl_->valid(body) && impl_->bodies[body].dynamic ? impl_->bodies[body].desc.mass : 0.0;
}

Mat3 RigidWorld::world_inertia(int body) const {
  if (!impl_->valid(body) || !impl_->bodies[body].dynamic) return Mat3::Zero();
  const RigidPose p = pose(body);
  return inertia_matrix(impl_->bodies[body], p.orientation.toRotationMatrix());
}

RigidPose RigidWorld::pose(int body) const {
  QUILT_ASSERT(impl_->valid(body), "rigid body index out of range");
  RigidPose p;
  if (!impl_->valid(body)) return p;
  const btRigidBody& rb = *impl_->bodies[body].rigid;
  const btTransform& t = rb.getWorldTransform();
  p.position = to_eigen(t.getOrigin());
  const Body& b = impl_->bodies[body];
  // Otherwise as canonicalize() would make it (a game moved the body, or stepped its world).
  p.orientation = t.getBasis() == b.canonical_basis ? b.orientation : quaternion_of(t.getBasis());
  if (impl_->bodies[body].dynamic) {
    p.velocity = to_eigen(rb.getLinearVelocity());
    p.angular_velocity = to_eigen(rb.getAngularVelocity());
  } else if (impl_->bodies[body].kinematic) {
    p.velocity = impl_->bodies[body].kinematic_velocity;
    p.angular_velocity = impl_->bodies[body].kinematic_angular_velocity;
  }
  return p;
}

void RigidWorld::set_pose(int body, const RigidPose& p) {
  QUILT_ASSERT(impl_->valid(body), "rigid body index out of range");
  if (!impl_->valid(body)) return;
  const double qn = p.orientation.norm();
  if (!p.position.allFinite() || !p.velocity.allFinite() || !p.angular_velocity.allFinite() ||
      !std::isfinite(qn) || !(qn > 0))
    return;
  Body& b = impl_->bodies[body];
  btRigidBody& rb = *b.rigid;
  btTransform t;
  t.setOrigin(to_bt(p.position));
  t.setBasis(set_orientation(b, unit_quaternion(p.orientation)));
  if (b.dynamic) {
    rb.setCenterOfMassTransform(t);  // also refreshes the world inertia tensor
    rb.setLinearVelocity(to_bt(p.velocity));
    rb.setAngularVelocity(to_bt(p.angular_velocity));
    rb.setInterpolationLinearVelocity(to_bt(p.velocity));
    rb.setInterpolationAngularVelocity(to_bt(p.angular_velocity));
  } else {
    rb.setWorldTransform(t);
    rb.setInterpolationWorldTransform(t);
    if (b.kinematic) {
      b.kinematic_velocity = p.velocity;
      b.kinematic_angular_velocity = p.angular_velocity;
    }
  }
  impl_->world->updateSingleAabb(&rb);
  impl_->world->getBroadphase()->getOverlappingPairCache()->cleanProxyFromPairs(rb.getBroadphaseHandle(),
                                                                                impl_->world->getDispatcher());
}

void RigidWorld::set_asleep(int body, bool asleep) {
  if (!impl_->valid(body) || !impl_->bodies[body].dynamic) return;
  btRigidBody& rb = *impl_->bodies[body].rigid;
  if (asleep) {
    rb.setLinearVelocity(btVector3(0, 0, 0));
    rb.setAngularVelocity(btVector3(0, 0, 0));
    rb.setInterpolationLinearVelocity(btVector3(0, 0, 0));
    rb.setInterpolationAngularVelocity(btVector3(0, 0, 0));
    rb.clearForces();
    rb.forceActivationState(ISLAND_SLEEPING);
  } else {
    // Back to what make_body and adopt set: Bullet never puts it to sleep on its own.
    rb.forceActivationState(DISABLE_DEACTIVATION);
  }
}

bool RigidWorld::asleep(int body) const {
  return impl_->valid(body) && impl_->bodies[body].dynamic &&
         impl_->bodies[body].rigid->getActivationState() == ISLAND_SLEEPING;
}

void RigidWorld::bounds(int body, Vec3& lo, Vec3& hi) const {
  if (!impl_->valid(body)) {
    lo = Vec3::Constant(kInf), hi = Vec3::Constant(-kInf);  // empty
    return;
  }
  const Body& b = impl_->bodies[body];
  if (b.desc.shape == RigidShape::Plane) {
    lo = Vec3::Constant(-kInf), hi = Vec3::Constant(kInf);
    return;
  }
  btVector3 mn, mx;
  b.shape->getAabb(impl_->xf(body), mn, mx);
  lo = to_eigen(mn);
  hi = to_eigen(mx);
}

void RigidWorld::apply_force(int body, const Vec3& force, const Vec3& world_point) {
  QUILT_ASSERT(impl_->valid(body), "rigid body index out of range");
  if (!impl_->valid(body) || !impl_->bodies[body].dynamic) return;
  if (!force.allFinite() || !world_point.allFinite()) return;
  btRigidBody& rb = *impl_->bodies[body].rigid;
  rb.applyForce(to_bt(force), to_bt(world_point) - rb.getCenterOfMassPosition());
}

void RigidWorld::step(double dt) {
  if (!(dt > 0) || !std::isfinite(dt)) return;
  // Kinematic bodies move by their scripted velocity: the pose at the step end is set before
  // Bullet's step, which derives their velocity from the change for its own rigid contacts.
  for (Body& b : impl_->bodies) {
    if (b.removed || !b.kinematic) continue;
    btTransform t = b.rigid->getWorldTransform();
    t.setOrigin(t.getOrigin() + to_bt(b.kinematic_velocity) * dt);
    const Vec3 w = b.kinematic_angular_velocity;
    if (w.norm() > 0.0) {
      const Eigen::Quaterniond dq(Eigen::AngleAxisd(w.norm() * dt, w.normalized()));
      t.setBasis(to_bt_mat(Mat3(dq.toRotationMatrix() * to_eigen_mat(t.getBasis()))));
    }
    b.rigid->setWorldTransform(t);
    impl_->world->updateSingleAabb(b.rigid.get());
  }
  // maxSubSteps = 0: one step of exactly dt, no interpolation; clears the forces after. A game
  // that stepping its own world (BulletStepping::Game) makes this call itself, right after.
  if (!impl_->steps) return;
  impl_->world->stepSimulation(dt, 0, dt);
  canonicalize_orientations();
}

void RigidWorld::canonicalize_orientations() {
  for (Body& b : impl_->bodies)
    if (b.dynamic || b.kinematic) canonicalize(b);
}

void RigidWorld::query_points(const Eigen::Ref<const Mat3X>& points, double margin,
                              std::vector<PointContact>& out) const {
  out.clear();
  if (!std::isfinite(margin) || points.cols() == 0) return;
  const Eigen::Index n = points.cols();
  Vec3 plo = Vec3::Constant(kInf), phi = Vec3::Constant(-kInf);
  for (Eigen::Index i = 0; i < n; ++i)
    if (points.col(i).allFinite())
      plo = plo.cwiseMin(points.col(i)), phi = phi.cwiseMax(points.col(i));
  if (!(plo.x() <= phi.x())) return;  // no finite point
  const double reach = std::max(margin, 0.0);

  for (int bi = 0; bi < body_count(); ++bi) {
    const Body& b = impl_->bodies[bi];
    if (b.removed) continue;
    const btTransform& t = impl_->xf(bi);
    const bool plane = b.desc.shape == RigidShape::Plane;
    Vec3 lo = Vec3::Constant(-kInf), hi = Vec3::Constant(kInf);
    if (!plane) {  // a plane's box is unbounded; testing it would only cost time
      btVector3 mn, mx;
      b.shape->getAabb(t, mn, mx);
      lo = to_eigen(mn) - Vec3::Constant(reach);
      hi = to_eigen(mx) + Vec3::Constant(reach);
      if ((hi.array() < plo.array()).any() || (lo.array() > phi.array()).any()) continue;
    }
    const Mat3 r = to_eigen_mat(t.getBasis());
    const Vec3 origin = to_eigen(t.getOrigin());
    const Vec3 v = b.kinematic ? b.kinematic_velocity : to_eigen(b.rigid->getLinearVelocity());
    const Vec3 w = b.kinematic ? b.kinematic_angular_velocity : to_eigen(b.rigid->getAngularVelocity());

    for (Eigen::Index i = 0; i < n; ++i) {
      const Vec3 p = points.col(i);
      // Written so that NaN coordinates fail the test.
      if (!((p.array() >= lo.array()).all() && (p.array() <= hi.array()).all())) continue;
      if (plane && !p.allFinite()) continue;
      const Vec3 q = r.transpose() * (p - origin);
      LocalHit h;
      switch (b.desc.shape) {
        case RigidShape::Plane:
          h.normal = b.desc.normal;
          h.distance = b.desc.normal.dot(q) - b.desc.offset;
          h.point = q - h.distance * h.normal;
          break;
        case RigidShape::Box: box_hit(q, b.desc.half_extents, h); break;
        case RigidShape::Sphere: round_hit(q, Vec3::Zero(), b.desc.radius, h); break;
        case RigidShape::Capsule: {
          const double hh = 0.5 * b.desc.height;
          round_hit(q, Vec3(0, 0, std::clamp(q.z(), -hh, hh)), b.desc.radius, h);
          break;
        }
        case RigidShape::Mesh:
          if (!mesh_hit(*b.mesh, static_cast<const btBvhTriangleMeshShape&>(*b.shape), q, margin,
                        reach, h))
            continue;
          break;
      }
      if (!(h.distance < margin)) continue;
      PointContact c;
      c.point = static_cast<int>(i);
      c.rigid = bi;
      c.normal = r * h.normal;
      c.depth = -h.distance;
      c.rigid_point = r * h.point + origin;
      c.rigid_velocity = b.dynamic || b.kinematic ? Vec3(v + w.cross(c.rigid_point - origin)) : Vec3::Zero();
      out.push_back(c);
    }
  }
}

void RigidWorld::surface_triangles(int body, Mat3X& positions,
                                   std::vector<std::array<int, 3>>& triangles, double plane_extent,
                                   const Vec3& plane_center) const {
  QUILT_ASSERT(impl_->valid(body), "rigid body index out of range");
  positions.resize(3, 0);
  triangles.clear();
  if (!impl_->valid(body)) return;
  const Body& b = impl_->bodies[body];
  const RigidDesc& d = b.desc;
  switch (d.shape) {
    case RigidShape::Plane: {
      const Vec3& nrm = d.normal;
      int k = 0;
      nrm.cwiseAbs().minCoeff(&k);  // the axis least aligned with the normal
      const Vec3 u = nrm.cross(Vec3::Unit(k)).normalized(), v = nrm.cross(u);  // u × v = n
      const double s = 0.5 * plane_extent;
      // Work in the body frame (the pose is applied below), centred on the plane point
      // nearest plane_center.
      const btTransform& t = impl_->xf(body);
      const Vec3 pc =
          to_eigen_mat(t.getBasis()).transpose() * (plane_center - to_eigen(t.getOrigin()));
      const Vec3 centre = pc - (nrm.dot(pc) - d.offset) * nrm;
      positions.resize(3, 4);
      positions.col(0) = centre - s * u - s * v;
      positions.col(1) = centre + s * u - s * v;
      positions.col(2) = centre + s * u + s * v;
      positions.col(3) = centre - s * u + s * v;
      triangles = {{0, 1, 2}, {0, 2, 3}};
      break;
    }
    case RigidShape::Box: box_surface(d.half_extents, positions, triangles); break;
    case RigidShape::Sphere: {
      std::vector<std::pair<double, double>> rings;
      for (int i = 1; i < kSphereRings; ++i) {
        const double th = std::numbers::pi * i / kSphereRings;
        rings.emplace_back(d.radius * std::sin(th), d.radius * std::cos(th));
      }
      lathe(rings, d.radius, -d.radius, positions, triangles);
      break;
    }
    case RigidShape::Capsule: {
      const double hh = 0.5 * d.height;
      std::vector<std::pair<double, double>> rings;
      for (int i = 1; i <= kHemisphereRings; ++i) {
        const double th = 0.5 * std::numbers::pi * i / kHemisphereRings;
        rings.emplace_back(d.radius * std::sin(th), hh + d.radius * std::cos(th));
      }
      for (int i = 0; i < kHemisphereRings; ++i) {
        const double th =
            0.5 * std::numbers::pi * (1.0 + static_cast<double>(i) / kHemisphereRings);
        rings.emplace_back(d.radius * std::sin(th), -hh + d.radius * std::cos(th));
      }
      lathe(rings, hh + d.radius, -hh - d.radius, positions, triangles);
      break;
    }
    case RigidShape::Mesh:
      positions.resize(3, static_cast<Eigen::Index>(b.mesh->vertices.size()));
      for (size_t i = 0; i < b.mesh->vertices.size(); ++i)
        positions.col(static_cast<Eigen::Index>(i)) = b.mesh->vertices[i];
      triangles = b.mesh->triangles;
      break;
  }
  const btTransform& t = impl_->xf(body);
  const Mat3 r = to_eigen_mat(t.getBasis());
  positions = (r * positions).colwise() + to_eigen(t.getOrigin());
}

double RigidWorld::kinetic_energy() const {
  double e = 0.0;
  for (const Body& b : impl_->bodies) {
    if (!b.dynamic || b.removed) continue;
    const Vec3 v = to_eigen(b.rigid->getLinearVelocity()),
               w = to_eigen(b.rigid->getAngularVelocity());
    e += 0.5 * b.desc.mass * v.squaredNorm() +
         0.5 * w.dot(inertia_matrix(b, to_eigen_mat(b.rigid->getWorldTransform().getBasis())) * w);
  }
  return e;
}

Vec3 RigidWorld::linear_momentum() const {
  Vec3 p = Vec3::Zero();
  for (const Body& b : impl_->bodies)
    if (b.dynamic && !b.removed) p += b.desc.mass * to_eigen(b.rigid->getLinearVelocity());
  return p;
}

Vec3 RigidWorld::angular_momentum() const {
  Vec3 l = Vec3::Zero();
  for (const Body& b : impl_->bodies) {
    if (!b.dynamic || b.removed) continue;
    const btTransform& t = b.rigid->getWorldTransform();
    const Vec3 x = to_eigen(t.getOrigin()), v = to_eigen(b.rigid->getLinearVelocity());
    l += b.desc.mass * x.cross(v) +
         inertia_matrix(b, to_eigen_mat(t.getBasis())) * to_eigen(b.rigid->getAngularVelocity());
  }
  return l;
}

Result<int> RigidWorld::add(const RigidDesc& desc, Warnings& warnings) {
  const int i = impl_->next_slot();
  if (!desc.name.empty() && find(desc.name) >= 0)
    return Error{"", 0, label(desc, i) + ".name", "names a second rigid body; names must be unique"};
  auto body = make_body(desc, label(desc, i), warnings);
  if (!body.ok()) return body.error();
  impl_->world->addRigidBody(body->rigid.get());
  return impl_->place(std::move(body.value()));
}

Status RigidWorld::remove(int body) {
  if (!impl_->valid(body)) return Error{"", 0, "", "no rigid body " + std::to_string(body)};
  Body& b = impl_->bodies[body];
  if (!b.adopted) impl_->world->removeRigidBody(b.rigid.get());  // an adopted body stays the game's
  b.removed = true;
  b.rigid.reset();
  b.shape.reset();
  b.mesh.reset();
  // Every handle of the old body goes stale; the slot waits for the next add.
  impl_->generations[static_cast<std::size_t>(body)] = (impl_->generations[static_cast<std::size_t>(body)] + 1) & kGenerationMask;
  impl_->free_slots.push_back(body);
  return Ok{};
}

bool RigidWorld::alive(int body) const { return impl_->valid(body); }

bool RigidWorld::is_kinematic(int body) const { return impl_->valid(body) && impl_->bodies[body].kinematic; }

Status RigidWorld::set_kinematic_motion(int body, const Vec3& velocity, const Vec3& angular_velocity) {
  if (!impl_->valid(body) || !impl_->bodies[body].kinematic)
    return Error{"", 0, "", "rigid body " + std::to_string(body) + " is not a kinematic body"};
  if (!velocity.allFinite() || !angular_velocity.allFinite()) return Error{"", 0, "", "the motion is not finite"};
  impl_->bodies[body].kinematic_velocity = velocity;
  impl_->bodies[body].kinematic_angular_velocity = angular_velocity;
  return Ok{};
}

void RigidWorld::set_gravity(const Vec3& g) {
  if (g.allFinite()) impl_->world->setGravity(to_bt(g));
}

Result<RigidWorld> RigidWorld::attach(btDiscreteDynamicsWorld* world, bool quilt_steps) {
  if (!world) return Error{"", 0, "", "attach: no Bullet world"};
  auto w = std::make_unique<Impl>();
  w->world = Handle<btDiscreteDynamicsWorld>(world, MaybeDelete<btDiscreteDynamicsWorld>{false});
  w->steps = quilt_steps;
  return RigidWorld(std::move(w));
}

Result<int> RigidWorld::adopt(btRigidBody* rb, const std::string& name) {
  if (!rb) return Error{"", 0, "", "adopt: no body"};
  for (const Body& other : impl_->bodies)
    if (!other.removed && other.rigid.get() == rb) return Error{"", 0, "", "adopt: the body is quilt's already"};
  if (!name.empty() && find(name) >= 0) return Error{"", 0, "", "adopt: a rigid body is named '" + name + "' already"};
  if (impl_->world->getCollisionObjectArray().findLinearSearch(rb) == impl_->world->getNumCollisionObjects())
    return Error{"", 0, "", "adopt: the body is not in this Bullet world (attach the game's world first)"};
  Body b;
  RigidDesc& d = b.desc;
  d.name = name;
  const btCollisionShape* shape = rb->getCollisionShape();
  const btTransform& t = rb->getWorldTransform();
  switch (shape->getShapeType()) {
    case BOX_SHAPE_PROXYTYPE:
      d.shape = RigidShape::Box;
      d.half_extents = to_eigen(static_cast<const btBoxShape*>(shape)->getHalfExtentsWithMargin());
      break;
    case SPHERE_SHAPE_PROXYTYPE:
      d.shape = RigidShape::Sphere;
      d.radius = static_cast<const btSphereShape*>(shape)->getRadius();
      break;
    case CAPSULE_SHAPE_PROXYTYPE: {
      const auto* c = static_cast<const btCapsuleShape*>(shape);
      if (c->getUpAxis() != 2) return Error{"", 0, "", "adopt: a capsule must lie along its local z (btCapsuleShapeZ)"};
      d.shape = RigidShape::Capsule;
      d.radius = c->getRadius();
      d.height = 2.0 * c->getHalfHeight();
      break;
    }
    case STATIC_PLANE_PROXYTYPE: {
      const auto* p = static_cast<const btStaticPlaneShape*>(shape);
      if (!(t.getOrigin().length2() == 0.0) || !(t.getBasis() == btMatrix3x3::getIdentity()))
        return Error{"", 0, "", "adopt: a plane body must sit at the identity transform (its normal and constant place it)"};
      d.shape = RigidShape::Plane;
      d.normal = to_eigen(p->getPlaneNormal());
      d.offset = p->getPlaneConstant();
      break;
    }
    default:
      return Error{"", 0, "", "adopt: Bullet shape type " + std::to_string(shape->getShapeType()) +
                                  " is not supported (box, sphere, capsule along z, static plane)"};
  }
  d.position = to_eigen(t.getOrigin());
  d.friction = rb->getFriction();
  d.restitution = rb->getRestitution();
  b.kinematic = d.kinematic = rb->isKinematicObject();
  b.dynamic = rb->getInvMass() > 0.0 && !b.kinematic;
  if (b.dynamic) {
    d.mass = 1.0 / rb->getInvMass();
    b.inertia = to_eigen(rb->getInvInertiaDiagLocal()).cwiseInverse();
  }
  b.adopted = true;
  // A sleeping Bullet body ignores applied forces, and quilt's contact reactions must act.
  rb->setActivationState(DISABLE_DEACTIVATION);
  b.shape = Handle<btCollisionShape>(const_cast<btCollisionShape*>(shape), MaybeDelete<btCollisionShape>{false});
  b.rigid = Handle<btRigidBody>(rb, MaybeDelete<btRigidBody>{false});
  return impl_->place(std::move(b));
}

Vec3 RigidWorld::gravity() const { return to_eigen(impl_->world->getGravity()); }

}  // namespace quilt
