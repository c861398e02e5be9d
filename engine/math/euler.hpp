// Scene rotations are XYZ Euler angles in degrees (`rotation_deg = [rx, ry, rz]`): rotate
// about x, then y, then z, all about fixed world axes, so R = Rz·Ry·Rx.
#pragma once
#include <Eigen/Geometry>

#include "quilt/engine/math/types.hpp"

namespace quilt {

inline Mat3 euler_xyz_deg(const Vec3& deg) {
  const Vec3 r = deg * (EIGEN_PI / 180.0);
  return (Eigen::AngleAxisd(r.z(), Vec3::UnitZ()) * Eigen::AngleAxisd(r.y(), Vec3::UnitY()) *
          Eigen::AngleAxisd(r.x(), Vec3::UnitX()))
      .toRotationMatrix();
}

}  // namespace quilt
