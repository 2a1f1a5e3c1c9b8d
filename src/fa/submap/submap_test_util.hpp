#pragma once
// Test helpers: submaps of the analytic floor-and-box scene with segment features.
#include <cstdint>
#include <cstring>

#include "fa/map/map_test_util.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::submap::test {

/// Two images with the same size, type and bytes.
inline bool sameBits(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int v = 0; v < a.rows; ++v)
    if (std::memcmp(a.ptr(v), b.ptr(v), a.cols * a.elemSize()) != 0) return false;
  return true;
}

/// A full-resolution "patch grid" (one cell per pixel, dimension 2): the floor's pixels get
/// (1, 0), the box's (0, 1), so a segment's fused feature names its surface.
inline features::PatchFeatures surfaceFeatures(const cv::Mat& ids, const map::test::AnalyticScene& s) {
  features::PatchFeatures F;
  F.rows = ids.rows, F.cols = ids.cols, F.dim = 2, F.image_width = ids.cols, F.image_height = ids.rows;
  F.data.assign(std::size_t(F.rows) * F.cols * 2, 0.f);
  for (int v = 0; v < ids.rows; ++v)
    for (int u = 0; u < ids.cols; ++u) {
      const auto id = std::uint32_t(ids.at<std::int32_t>(v, u));
      if (id == s.floor_id) F.cell(v, u)[0] = 1.f;
      if (id == s.box_id) F.cell(v, u)[1] = 1.f;
    }
  return F;
}

/// Integrates the scene seen from T_WC (in W) with keyframe kf at T_WK, its ids fused (with
/// surfaceFeatures) into the submap the frame goes into.
inline FrameResult feedWithFeatures(SubmapManager& m, const map::test::AnalyticScene& s, const Transform& T_WC, std::uint64_t kf,
                                    const Transform& T_WK, int frame) {
  const PinholeCamera cam = map::test::testCamera();
  cv::Mat depth, colour, ids;
  s.render(cam, T_WC, m.mapConfig().far_plane, depth, colour, ids);
  const auto in = SubmapInput::registered(depth, &colour, &ids, cam, T_WC, kf, T_WK);
  FrameResult r = m.select(in);
  m.fuseSegments(ids, surfaceFeatures(ids, s), frame);
  m.integrateSelected(in, r);
  return r;
}

/// Two submaps (keyframes 10 and 11, anchored at different poses), each with two frames of
/// the box scene and a segment table of dimension 2 (floor id 7, box id 9 in both).
inline SubmapManager twoSubmapsOfTheBox(const map::test::AnalyticScene& s) {
  SubmapConfig cfg;
  cfg.min_frames = 1;
  cfg.max_keyframes = 0;  // the second keyframe starts a submap
  map::MapConfig mc = map::test::testMapConfig();
  mc.map_size = 512;
  SubmapManager m(cfg, mc, 2);
  const auto poses = map::test::testPoses(s);
  Mat3 R;
  R << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  const Transform T_WK0 = makeTransform(Mat3::Identity(), Vec3(0.3, -0.2, 0.1));
  const Transform T_WK1 = makeTransform(R, Vec3(-1.0, 0.5, 0.2));
  feedWithFeatures(m, s, poses[0], 10, T_WK0, 0);
  feedWithFeatures(m, s, poses[1], 10, T_WK0, 1);
  feedWithFeatures(m, s, poses[2], 11, T_WK1, 2);
  feedWithFeatures(m, s, poses[3], 11, T_WK1, 3);
  m.updateSegmentGeometry(true);
  return m;
}

}  // namespace fa::submap::test
