#pragma once
// Helpers for the map tests (included by src/fa/map/*_test.cpp only): an analytic scene,
// a floor plane and a box on it, ray-cast exactly into depth, colour and segment images,
// and the camera poses that look at it.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/map/occupancy_map.hpp"

namespace fa::map::test {

/// Floor z_K = floor_z and an axis-aligned box standing on it, in frame K (z up), metres.
struct AnalyticScene {
  double floor_z = 0.013;  ///< m; off the voxel faces so no sample lies on the surface
  Eigen::AlignedBox3d box{Vec3(1.6, -0.35, 0.013), Vec3(2.2, 0.35, 0.57)};
  std::uint32_t floor_id = 7, box_id = 9;
  cv::Vec3b floor_bgr{40, 80, 120}, box_bgr{200, 100, 50};

  /// Distance (m) from point_K to the nearest surface of the scene.
  double distance(const Vec3& p_K) const { return std::min(floorDistance(p_K), boxDistance(p_K)); }
  double floorDistance(const Vec3& p_K) const { return std::abs(p_K.z() - floor_z); }
  double boxDistance(const Vec3& p_K) const {
    if (box.contains(p_K)) {
      const Vec3 lo = p_K - box.min(), hi = box.max() - p_K;
      return std::min(lo.minCoeff(), hi.minCoeff());
    }
    return (p_K - p_K.cwiseMax(box.min()).cwiseMin(box.max())).norm();
  }

  /// First hit along o_K + t dir_K (t > 0); infinity if none. `id` receives the surface's id.
  double cast(const Vec3& o_K, const Vec3& dir_K, std::uint32_t* id) const {
    double best = std::numeric_limits<double>::infinity();
    if (std::abs(dir_K.z()) > 1e-12) {
      const double t = (floor_z - o_K.z()) / dir_K.z();
      if (t > 0) best = t, *id = floor_id;
    }
    double t0 = 0, t1 = std::numeric_limits<double>::infinity();
    bool hit = true;
    for (int a = 0; a < 3 && hit; ++a) {
      if (std::abs(dir_K[a]) < 1e-12) {
        hit = o_K[a] >= box.min()[a] && o_K[a] <= box.max()[a];
        continue;
      }
      double ta = (box.min()[a] - o_K[a]) / dir_K[a], tb = (box.max()[a] - o_K[a]) / dir_K[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta), t1 = std::min(t1, tb);
      hit = t0 <= t1;
    }
    if (hit && t0 > 0 && t0 <= best) best = t0, *id = box_id;
    return best;
  }

  /// Exact depth (CV_32FC1 m along the optical axis, 0 where nothing is hit within
  /// max_range), colour (CV_8UC3 BGR) and segment ids (CV_32SC1, 0 = none) seen from T_KC.
  void render(const PinholeCamera& cam, const Transform& T_KC, double max_range, cv::Mat& depth, cv::Mat& colour,
              cv::Mat& ids) const {
    depth.create(cam.height, cam.width, CV_32FC1);
    colour.create(cam.height, cam.width, CV_8UC3);
    ids.create(cam.height, cam.width, CV_32SC1);
    for (int v = 0; v < cam.height; ++v)
      for (int u = 0; u < cam.width; ++u) {
        std::uint32_t id = 0;
        const double t = cast(T_KC.translation(), T_KC.linear() * cam.ray(u, v), &id);  // ray z_C = 1: t is depth
        const bool valid = t <= max_range;
        depth.at<float>(v, u) = valid ? float(t) : 0.f;
        ids.at<std::int32_t>(v, u) = valid ? std::int32_t(id) : 0;
        colour.at<cv::Vec3b>(v, u) = !valid ? cv::Vec3b(0, 0, 0) : id == floor_id ? floor_bgr : box_bgr;
      }
  }
};

/// T_KC of a camera at eye_K looking at target_K, image x axis horizontal (z_K up).
inline Transform lookAt(const Vec3& eye_K, const Vec3& target_K) {
  const Vec3 forward = (target_K - eye_K).normalized();
  const Vec3 right = forward.cross(Vec3::UnitZ()).normalized();
  const Vec3 down = forward.cross(right);
  Mat3 R_KC;
  R_KC << right, down, forward;
  return makeTransform(R_KC, eye_K);
}

/// A 160 x 120 camera with a 90 degree horizontal field of view.
inline PinholeCamera testCamera() {
  constexpr int kWidth = 160, kHeight = 120;
  const double f = 0.5 * kWidth;  // tan(45 deg) = 1
  return {kWidth, kHeight, f, f, (kWidth - 1) / 2.0, (kHeight - 1) / 2.0};
}

/// Poses looking at the box from the front, left, right and nearer, 1 to 1.3 m high.
inline std::vector<Transform> testPoses(const AnalyticScene& s) {
  const Vec3 target = s.box.center();
  return {lookAt(Vec3(0.0, 0.0, 1.2), target), lookAt(Vec3(0.1, -0.7, 1.3), target),
          lookAt(Vec3(0.1, 0.7, 1.1), target), lookAt(Vec3(0.5, 0.2, 1.0), target)};
}

/// Small map around the scene: 5 cm voxels, 256^3 voxels (+-6.4 m).
inline MapConfig testMapConfig() {
  MapConfig cfg;
  cfg.voxel_size = 0.05;
  cfg.map_size = 256;
  return cfg;
}

/// Integrates the scene seen from every test pose (depth, colour and ids) into `map`.
inline void integrateScene(OccupancyMap& map, const AnalyticScene& s) {
  const PinholeCamera cam = testCamera();
  cv::Mat depth, colour, ids;
  for (const Transform& T_KC : testPoses(s)) {
    s.render(cam, T_KC, map.config().far_plane, depth, colour, ids);
    map.integrate(IntegrationInput::registered(depth, &colour, &ids, cam, T_KC));
  }
}

}  // namespace fa::map::test
