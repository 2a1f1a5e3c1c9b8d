#pragma once
// Pinhole camera model (no distortion; the datasets we read are rectified).
//
// Pixel convention: integer pixel (u, v) covers [u, u+1) x [v, v+1) and its centre is
// at continuous coordinate (u, v) (OpenCV convention), so cx = (width - 1) / 2 for a
// centred principal point. Points are in the camera frame C (x right, y down, z forward).
#include <optional>
#include <string>

#include "fa/core/transform.hpp"

namespace fa {

struct PinholeCamera {
  int width = 0;   ///< image width in pixels
  int height = 0;  ///< image height in pixels
  double fx = 0, fy = 0;  ///< focal lengths in pixels
  double cx = 0, cy = 0;  ///< principal point in pixels

  bool valid() const { return width > 0 && height > 0 && fx > 0 && fy > 0; }

  /// The same camera for an image resized to new_width x new_height. Pixel centres
  /// map as u' + 0.5 = (u + 0.5) * sx, so cx' = (cx + 0.5) * sx - 0.5.
  PinholeCamera resized(int new_width, int new_height) const {
    const double sx = double(new_width) / width, sy = double(new_height) / height;
    return {new_width, new_height, fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5};
  }
  /// Uniform scaling by factor s (e.g. 0.5 for half resolution); sizes are rounded.
  PinholeCamera scaled(double s) const {
    return resized(int(width * s + 0.5), int(height * s + 0.5));
  }

  /// Projects point_C to continuous pixel coordinates; nullopt behind the camera.
  std::optional<Eigen::Vector2d> project(const Vec3& point_C) const {
    if (point_C.z() <= 0) return std::nullopt;
    return Eigen::Vector2d(fx * point_C.x() / point_C.z() + cx, fy * point_C.y() / point_C.z() + cy);
  }
  bool inImage(const Eigen::Vector2d& uv) const {
    return uv.x() > -0.5 && uv.y() > -0.5 && uv.x() < width - 0.5 && uv.y() < height - 0.5;
  }
  /// Back-projects pixel (u, v) with depth z (metres along the optical axis) to point_C.
  Vec3 backProject(double u, double v, double z) const {
    return {(u - cx) / fx * z, (v - cy) / fy * z, z};
  }
  /// Unnormalised ray direction through pixel (u, v), with z = 1.
  Vec3 ray(double u, double v) const { return {(u - cx) / fx, (v - cy) / fy, 1.0}; }

  std::string toString() const;
};

}  // namespace fa
