// The submap manager: rigid motion with the anchor keyframe, the new-submap rule, queries over
// several submaps, and the monolithic mode against a single OccupancyMap.
#include "fa/submap/submap_manager.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "fa/sim/test_scene.hpp"

#include "fa/core/config.hpp"
#include "fa/map/map_test_util.hpp"
#include "fa/submap/submap_test_util.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace fa::submap {
namespace {

using map::Occupancy;
using map::test::AnalyticScene;
using map::test::lookAt;
using map::test::testCamera;

using test::sameBits;

bool sameRender(const map::RenderOutput& a, const map::RenderOutput& b) {
  return sameBits(a.depth, b.depth) && sameBits(a.normals, b.normals) && sameBits(a.colour, b.colour) &&
         sameBits(a.segments, b.segments);
}

// Views of the analytic scene (floor and box, z up) from eyes with dyadic coordinates, so that
// the exactly representable motion below moves them without rounding.
std::vector<Transform> dyadicPoses() {
  const Vec3 target(1.875, 0.0, 0.25);
  return {lookAt(Vec3(0.0, 0.0, 1.25), target), lookAt(Vec3(0.125, -0.75, 1.375), target),
          lookAt(Vec3(0.125, 0.75, 1.125), target), lookAt(Vec3(0.5, 0.25, 1.0), target)};
}

map::MapConfig smallMap() {
  map::MapConfig cfg = map::test::testMapConfig();  // 5 cm, +-6.4 m
  cfg.map_size = 512;                              // +-12.8 m: room to walk away from the box
  return cfg;
}

// Renders the scene from T_WC and integrates it with the given keyframe.
FrameResult feed(SubmapManager& m, const AnalyticScene& s, const Transform& T_WC, std::uint64_t kf,
                 const Transform& T_WK) {
  const PinholeCamera cam = testCamera();
  cv::Mat depth, colour, ids;
  s.render(cam, T_WC, m.mapConfig().far_plane, depth, colour, ids);
  return m.integrate(depth, &colour, &ids, cam, T_WC, kf, T_WK);
}

std::vector<Vec3> dyadicGrid() {
  std::vector<Vec3> points;
  for (double x = -0.5; x <= 3.5; x += 0.125)
    for (double y = -1.5; y <= 1.5; y += 0.125)
      for (double z = -0.25; z <= 1.0; z += 0.0625) points.emplace_back(x + 1.0 / 64, y + 1.0 / 64, z + 1.0 / 64);
  return points;
}

// ---- 1. a submap moves exactly with its keyframe --------------------------------------------

// Two submaps; both keyframes then move by dT, a yaw of 90 degrees and a dyadic translation:
// every product of these transforms is exact in binary floating point, so T_KC of a camera
// moved by dT is bit-identical to T_KC before, and so must be every answer.
TEST(SubmapManager, MovesExactlyWithItsKeyframe) {
  const AnalyticScene scene;
  SubmapConfig cfg;
  cfg.min_frames = 1;
  cfg.max_keyframes = 0;  // every new keyframe after 2 frames starts a submap
  SubmapManager m(cfg, smallMap());
  Mat3 R_yaw90;
  R_yaw90 << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  const Transform T_WK0 = makeTransform(Mat3::Identity(), Vec3(0.25, -0.5, 0.125));
  const Transform T_WK1 = makeTransform(R_yaw90, Vec3(-1.5, 0.75, 0.5));
  const auto poses = dyadicPoses();
  feed(m, scene, poses[0], 10, T_WK0);
  feed(m, scene, poses[1], 10, T_WK0);
  EXPECT_TRUE(feed(m, scene, poses[2], 11, T_WK1).started);
  feed(m, scene, poses[3], 11, T_WK1);
  ASSERT_EQ(m.size(), 2u);

  const Transform T_WC = lookAt(Vec3(-0.25, 0.5, 1.5), Vec3(2.0, -0.25, 0.25));
  map::RenderOutput before;
  m.render(testCamera(), T_WC, before);
  const auto points = dyadicGrid();
  std::vector<Occupancy> states;
  for (const Vec3& p_W : points) states.push_back(m.state(p_W));
  const std::size_t blocks0 = m.submap(0).map.blockCount(), blocks1 = m.submap(1).map.blockCount();
  const std::size_t nodes0 = m.submap(0).map.nodeCount(), nodes1 = m.submap(1).map.nodeCount();

  const Transform dT = makeTransform(R_yaw90, Vec3(3.5, -1.25, 0.5));
  const std::map<std::uint64_t, Transform> published = {
      {10, dT * T_WK0}, {11, dT * T_WK1}, {12, Transform::Identity()}};
  EXPECT_EQ(m.updateKeyframePoses(published), 2u);  // keyframe 12 anchors nothing
  EXPECT_TRUE(m.submap(0).T_WK.isApprox(dT * T_WK0));
  EXPECT_TRUE(m.submap(1).T_WK.isApprox(dT * T_WK1));

  map::RenderOutput after;
  m.render(testCamera(), dT * T_WC, after);
  EXPECT_TRUE(sameRender(before, after));
  EXPECT_GT(cv::countNonZero(after.depth), 1000);
  std::size_t occupied = 0, free = 0;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Occupancy o = m.state(dT * points[i]);
    EXPECT_EQ(o, states[i]) << "at " << points[i].transpose();
    occupied += o == Occupancy::Occupied, free += o == Occupancy::Free;
  }
  EXPECT_GT(occupied, 50u);
  EXPECT_GT(free, 1000u);
  // Nothing was re-integrated.
  EXPECT_EQ(m.submap(0).map.blockCount(), blocks0);
  EXPECT_EQ(m.submap(1).map.blockCount(), blocks1);
  EXPECT_EQ(m.submap(0).map.nodeCount(), nodes0);
  EXPECT_EQ(m.submap(1).map.nodeCount(), nodes1);
  EXPECT_EQ(m.submap(0).frames + m.submap(1).frames, 4u);
}

// Any rigid motion: the same answers up to rounding.
TEST(SubmapManager, MovesWithItsKeyframeUnderAnyRigidMotion) {
  const AnalyticScene scene;
  SubmapManager m(SubmapConfig{}, smallMap());
  const Transform T_WK = makeTransform(Eigen::AngleAxisd(0.4, Vec3(0.2, -0.3, 1).normalized()).toRotationMatrix(),
                                       Vec3(0.3, -0.2, 1.1));
  for (const Transform& T_WC : map::test::testPoses(scene)) feed(m, scene, T_WC, 3, T_WK);
  ASSERT_EQ(m.size(), 1u);
  const Transform T_WC = lookAt(Vec3(-0.2, 0.4, 1.4), Vec3(2.0, -0.2, 0.3));
  map::RenderOutput before, after;
  m.render(testCamera(), T_WC, before);
  const auto points = dyadicGrid();
  std::vector<Occupancy> states;
  for (const Vec3& p_W : points) states.push_back(m.state(p_W));
  const std::size_t blocks = m.submap(0).map.blockCount();

  const Transform dT = makeTransform(Eigen::AngleAxisd(1.1, Vec3(0.5, 1, -0.4).normalized()).toRotationMatrix(),
                                     Vec3(-4.3, 2.7, 0.9));
  const std::map<std::uint64_t, Transform> published = {{3, dT * T_WK}};
  EXPECT_EQ(m.updateKeyframePoses(published), 1u);
  m.render(testCamera(), dT * T_WC, after);
  std::size_t hits = 0, differ = 0;
  for (int v = 0; v < before.depth.rows; ++v)
    for (int u = 0; u < before.depth.cols; ++u) {
      const float a = before.depth.at<float>(v, u), b = after.depth.at<float>(v, u);
      hits += a > 0;
      differ += (a > 0) != (b > 0) || std::abs(a - b) > 1e-4f;
    }
  std::size_t state_differ = 0;
  for (std::size_t i = 0; i < points.size(); ++i) state_differ += m.state(dT * points[i]) != states[i];
  std::printf("any rigid motion: %zu / %zu pixels differ, %zu / %zu states differ\n", differ, hits, state_differ,
              points.size());
  EXPECT_GT(hits, 1000u);
  EXPECT_LE(differ, hits / 1000);
  EXPECT_LE(state_differ, points.size() / 1000);
  EXPECT_EQ(m.submap(0).map.blockCount(), blocks);
}

// ---- 2. the new-submap rule -----------------------------------------------------------------

// Walking away from the box into unseen space: every frame has a new keyframe, the keyframe
// rule is out of reach, and the frame that sees unseen floor starts a submap for its overlap.
TEST(SubmapRule, StartsANewSubmapOnLowOverlap) {
  const AnalyticScene scene;
  SubmapConfig cfg;
  cfg.min_frames = 2;
  cfg.max_keyframes = 1000;
  SubmapManager m(cfg, smallMap());
  std::uint64_t kf = 0;
  for (const Transform& T_WC : dyadicPoses()) {
    const FrameResult r = feed(m, scene, T_WC, kf, T_WC);
    if (kf > 0) {
      std::printf("looking at the box: overlap %.3f\n", r.overlap);
      EXPECT_GE(r.overlap, cfg.overlap_ratio);
    }
    EXPECT_EQ(r.started, kf == 0);
    ++kf;
  }
  ASSERT_EQ(m.size(), 1u);
  // Five metres to the left, looking at floor no frame has seen.
  const Transform T_away = lookAt(Vec3(0.0, 5.0, 1.25), Vec3(1.875, 5.0, 0.25));
  cv::Mat depth, colour, ids;
  scene.render(testCamera(), T_away, m.mapConfig().far_plane, depth, colour, ids);
  const double predicted = m.overlap(depth, testCamera(), T_away);
  const FrameResult r = feed(m, scene, T_away, kf, T_away);
  std::printf("unseen floor: overlap %.3f\n", r.overlap);
  EXPECT_TRUE(r.started);
  EXPECT_EQ(r.reason, StartReason::Overlap);
  EXPECT_LT(r.overlap, cfg.overlap_ratio);
  EXPECT_EQ(r.overlap, predicted);
  ASSERT_EQ(m.size(), 2u);
  const Submap& s = m.submap(1);
  EXPECT_EQ(s.id, 1u);
  EXPECT_EQ(s.keyframe_id, kf);
  EXPECT_EQ(m.active(), &s);
  EXPECT_EQ(m.findByKeyframe(kf), &s);
  EXPECT_EQ(m.findByKeyframe(0), &m.submap(0));
  EXPECT_EQ(m.findByKeyframe(1), nullptr);
  EXPECT_TRUE(s.T_WK.isApprox(T_away));
  EXPECT_EQ(s.reason, StartReason::Overlap);
  EXPECT_EQ(s.start_overlap, r.overlap);
  EXPECT_EQ(s.frames, 1u);
  EXPECT_EQ(m.submap(0).frames, 4u);
  EXPECT_EQ(m.submap(0).reason, StartReason::First);
  EXPECT_TRUE(std::isnan(m.submap(0).start_overlap));
  // Staying there: the new submap has seen it, no further submap.
  const FrameResult again = feed(m, scene, T_away, kf + 1, T_away);
  EXPECT_FALSE(again.started);
  EXPECT_GT(again.overlap, 0.8);
  EXPECT_EQ(m.size(), 2u);
}

// A static camera with keyframe ids increasing (each id on two frames): a new submap starts
// when more than max_keyframes keyframes were seen since the active one started; frames with
// the anchor's or the last keyframe's id do not count.
TEST(SubmapRule, StartsANewSubmapAfterMaxKeyframes) {
  const AnalyticScene scene;
  SubmapConfig cfg;
  cfg.min_frames = 2;
  cfg.max_keyframes = 3;
  SubmapManager m(cfg, smallMap());
  const Transform T_WC = dyadicPoses()[0];
  std::vector<std::uint64_t> starts;
  for (int i = 0; i < 18; ++i) {
    const std::uint64_t kf = std::uint64_t(i / 2);
    const FrameResult r = feed(m, scene, T_WC, kf, T_WC);
    if (r.started) {
      starts.push_back(kf);
      EXPECT_EQ(r.reason, i == 0 ? StartReason::First : StartReason::Keyframes);
      if (i > 0) {
        EXPECT_EQ(r.keyframes, 4u);
        EXPECT_GE(r.overlap, 0.9);  // the view is the same: only the keyframe count fires
      }
    }
    EXPECT_EQ(r.anchor_id, m.active()->keyframe_id);
  }
  EXPECT_EQ(starts, (std::vector<std::uint64_t>{0, 4, 8}));
  ASSERT_EQ(m.size(), 3u);
  EXPECT_EQ(m.submap(0).frames, 8u);
  EXPECT_EQ(m.submap(0).keyframes, 4u);
  EXPECT_EQ(m.submap(1).frames, 8u);
  EXPECT_EQ(m.submap(2).frames, 2u);
  EXPECT_EQ(m.submap(1).reason, StartReason::Keyframes);
}

// Neither rule starts a submap until the active one has integrated more than min_frames frames
// (the reference's strict comparison).
TEST(SubmapRule, NoNewSubmapBeforeMinFrames) {
  const AnalyticScene scene;
  SubmapConfig cfg;
  cfg.min_frames = 5;
  cfg.max_keyframes = 0;  // any new keyframe would do
  SubmapManager m(cfg, smallMap());
  const Transform T_box = dyadicPoses()[0];
  const Transform T_away = lookAt(Vec3(0.0, 5.0, 1.25), Vec3(1.875, 5.0, 0.25));
  feed(m, scene, T_box, 0, T_box);
  const FrameResult r = feed(m, scene, T_away, 1, T_away);  // low overlap and a new keyframe: too early
  EXPECT_FALSE(r.started);
  EXPECT_LT(r.overlap, cfg.overlap_ratio);
  std::vector<std::size_t> start_frames;
  for (int i = 2; i < 20; ++i)
    if (feed(m, scene, T_box, std::uint64_t(i), T_box).started) start_frames.push_back(std::size_t(i));
  EXPECT_EQ(start_frames, (std::vector<std::size_t>{6, 12, 18}));
  for (std::size_t i = 0; i + 1 < m.size(); ++i) EXPECT_EQ(m.submap(i).frames, 6u);
}

// The first frame tracked after a loss starts a submap at its keyframe, whatever the overlap
// and the frame count (what was mapped after a loss never shares a submap with what came
// before); a keyframe that anchors a submap already is not taken again.
TEST(SubmapRule, TheFirstFrameTrackedAfterALossStartsASubmap) {
  const AnalyticScene scene;
  SubmapConfig cfg;
  cfg.min_frames = 100;
  cfg.max_keyframes = 1000;
  SubmapManager m(cfg, smallMap());
  const Transform T_WC = dyadicPoses()[0];
  for (int i = 0; i < 3; ++i) EXPECT_EQ(feed(m, scene, T_WC, 0, T_WC).started, i == 0);
  const PinholeCamera cam = testCamera();
  cv::Mat depth, colour, ids;
  scene.render(cam, T_WC, m.mapConfig().far_plane, depth, colour, ids);
  auto in = SubmapInput::registered(depth, &colour, &ids, cam, T_WC, 5, T_WC);
  in.after_loss = true;
  const FrameResult r = m.integrate(in);
  EXPECT_TRUE(r.started);
  EXPECT_EQ(r.reason, StartReason::Loss);
  EXPECT_EQ(r.anchor_id, 5u);
  EXPECT_STREQ(toString(m.submap(1).reason), "loss");
  in.keyframe_id = 0;  // anchors submap 0 already: into the active one
  const FrameResult again = m.integrate(in);
  EXPECT_FALSE(again.started);
  EXPECT_EQ(again.submap_id, 1u);
  EXPECT_EQ(m.size(), 2u);
}

// enabled = false: one submap, whatever the overlap and the keyframes.
TEST(SubmapRule, MonolithicKeepsOneSubmap) {
  const AnalyticScene scene;
  SubmapConfig cfg;
  cfg.enabled = false;
  cfg.min_frames = 0;
  cfg.max_keyframes = 0;
  SubmapManager m(cfg, smallMap());
  const Transform T_box = dyadicPoses()[0];
  const Transform T_away = lookAt(Vec3(0.0, 5.0, 1.25), Vec3(1.875, 5.0, 0.25));
  for (int i = 0; i < 12; ++i) {
    const Transform& T_WC = i % 3 == 2 ? T_away : T_box;
    const FrameResult r = feed(m, scene, T_WC, std::uint64_t(i), T_WC);
    EXPECT_EQ(r.started, i == 0);
    EXPECT_EQ(r.submap_id, 0u);
    EXPECT_TRUE(std::isnan(r.overlap));
  }
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m.submap(0).frames, 12u);
  EXPECT_EQ(m.submap(0).keyframes, 11u);
  EXPECT_TRUE(m.submap(0).T_WK.isApprox(T_box));
}

TEST(SubmapRule, RejectsBadConfigAndInput) {
  const auto rejects = [](auto edit) {
    SubmapConfig cfg;
    edit(cfg);
    EXPECT_THROW(SubmapManager{cfg}, std::invalid_argument);
  };
  rejects([](SubmapConfig& c) { c.overlap_ratio = -0.1; });
  rejects([](SubmapConfig& c) { c.overlap_ratio = 1.5; });
  rejects([](SubmapConfig& c) { c.overlap_ratio = std::nan(""); });
  rejects([](SubmapConfig& c) { c.max_keyframes = -1; });
  rejects([](SubmapConfig& c) { c.min_frames = -1; });
  rejects([](SubmapConfig& c) { c.overlap_stride = 0; });
  map::MapConfig bad_map;
  bad_map.voxel_size = 0;
  EXPECT_THROW(SubmapManager(SubmapConfig{}, bad_map), std::invalid_argument);
  try {
    SubmapConfig c;
    c.overlap_stride = 0;
    const SubmapManager m(c);
    ADD_FAILURE() << "overlap_stride = 0 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("submap.overlap_stride"), std::string::npos) << e.what();
  }

  SubmapManager m(SubmapConfig{}, smallMap());
  const PinholeCamera cam = testCamera();
  SubmapInput in;
  EXPECT_THROW(m.integrate(in), std::invalid_argument);  // no depth
  const cv::Mat wrong_type(cam.height, cam.width, CV_16UC1, cv::Scalar(0));
  const cv::Mat wrong_size(cam.height + 1, cam.width, CV_32FC1, cv::Scalar(0));
  EXPECT_THROW(m.integrate(wrong_type, nullptr, nullptr, cam, Transform::Identity(), 0, Transform::Identity()),
               std::invalid_argument);
  EXPECT_THROW(m.integrate(wrong_size, nullptr, nullptr, cam, Transform::Identity(), 0, Transform::Identity()),
               std::invalid_argument);
  const cv::Mat depth(cam.height, cam.width, CV_32FC1, cv::Scalar(1.0));
  const cv::Mat small_colour(cam.height / 2, cam.width / 2, CV_8UC3, cv::Scalar::all(0));
  EXPECT_THROW(m.integrate(depth, &small_colour, nullptr, cam, Transform::Identity(), 0, Transform::Identity()),
               std::invalid_argument);
  EXPECT_TRUE(m.empty());
  const std::map<std::uint64_t, Transform> published = {{0, Transform::Identity()}};
  EXPECT_EQ(m.updateKeyframePoses(published), 0u);
}

TEST(SubmapRule, ConfigBindsToTheSchema) {
  SubmapConfig cfg;
  ConfigSchema schema;
  schema.section("submap", cfg);
  EXPECT_EQ(schema.fields().size(), 5u);
  schema.applyOverride("submap.enabled=false");
  schema.applyOverride("submap.overlap_ratio=0.35");
  schema.applyOverride("submap.min_frames=7");
  EXPECT_FALSE(cfg.enabled);
  EXPECT_DOUBLE_EQ(cfg.overlap_ratio, 0.35);
  EXPECT_EQ(cfg.min_frames, 7);
  EXPECT_EQ(cfg.max_keyframes, 10);
  EXPECT_EQ(cfg.overlap_stride, 8);
  EXPECT_NO_THROW(cfg.validate());
}

// ---- 3. queries over two submaps ------------------------------------------------------------

// Submap 0 saw the box; submap 1 saw the same floor from the same poses with the box moved
// 1.5 m to the left, so where the box stood submap 1 holds free space. Both keyframes have
// generic poses.
struct TwoSubmaps {
  AnalyticScene a, b;
  SubmapManager m;
  TwoSubmaps() : m(config(), smallMap()) {
    b.box = Eigen::AlignedBox3d(Vec3(1.6, 1.15, 0.013), Vec3(2.2, 1.85, 0.57));
    b.box_id = 11;
    const Transform T_WK0 = makeTransform(Eigen::AngleAxisd(0.5, Vec3(0.1, 0.2, 1).normalized()).toRotationMatrix(),
                                          Vec3(0.4, -0.3, 1.2));
    const Transform T_WK1 = makeTransform(Eigen::AngleAxisd(-0.8, Vec3(-0.3, 0.1, 1).normalized()).toRotationMatrix(),
                                          Vec3(-0.7, 1.1, 0.9));
    for (const Transform& T_WC : map::test::testPoses(a)) feed(m, a, T_WC, 100, T_WK0);
    for (const Transform& T_WC : map::test::testPoses(a)) feed(m, b, T_WC, 200, T_WK1);
  }
  static SubmapConfig config() {
    SubmapConfig c;
    c.min_frames = 3;
    c.max_keyframes = 0;
    return c;
  }
};

TEST(SubmapQueries, StateOccupiedBeatsFreeBeatsUnknown) {
  TwoSubmaps t;
  const SubmapManager& m = t.m;
  ASSERT_EQ(m.size(), 2u);
  const Submap &s0 = m.submap(0), &s1 = m.submap(1);
  std::size_t occ_free = 0, free_unknown = 0, unknown_both = 0, checked = 0;
  for (double x = -1.0; x <= 4.5; x += 0.1)
    for (double y = -3.0; y <= 4.0; y += 0.1)
      for (double z = -0.3; z <= 1.6; z += 0.1) {
        const Vec3 p_W(x + 0.0137, y + 0.0091, z + 0.0063);
        const Occupancy o0 = s0.map.state(s0.T_KW * p_W), o1 = s1.map.state(s1.T_KW * p_W);
        const Occupancy expected = (o0 == Occupancy::Occupied || o1 == Occupancy::Occupied) ? Occupancy::Occupied
                                   : (o0 == Occupancy::Free || o1 == Occupancy::Free)       ? Occupancy::Free
                                                                                            : Occupancy::Unknown;
        ASSERT_EQ(m.state(p_W), expected) << "at " << p_W.transpose();
        ++checked;
        const auto pair = [&](Occupancy x, Occupancy y) { return (o0 == x && o1 == y) || (o0 == y && o1 == x); };
        occ_free += pair(Occupancy::Occupied, Occupancy::Free);
        free_unknown += pair(Occupancy::Free, Occupancy::Unknown);
        unknown_both += o0 == Occupancy::Unknown && o1 == Occupancy::Unknown;
      }
  std::printf("state over two submaps: %zu points, %zu occupied in one and free in the other, %zu free in one only, "
              "%zu unknown in both\n", checked, occ_free, free_unknown, unknown_both);
  EXPECT_GT(occ_free, 10u);
  EXPECT_GT(free_unknown, 100u);
  EXPECT_GT(unknown_both, 100u);
  // The front of box A: occupied in submap 0, carved free by submap 1, occupied for the manager.
  const Vec3 in_box_a(1.7, 0.0, 0.3);
  EXPECT_EQ(s0.map.state(s0.T_KW * in_box_a), Occupancy::Occupied);
  EXPECT_EQ(s1.map.state(s1.T_KW * in_box_a), Occupancy::Free);
  EXPECT_EQ(m.state(in_box_a), Occupancy::Occupied);
  EXPECT_EQ(m.state(Vec3(0, 0, 30)), Occupancy::Unknown);  // outside both submaps
}

TEST(SubmapQueries, MergedMeshIsInTheWorldFrame) {
  TwoSubmaps t;
  const SubmapManager& m = t.m;
  const map::Mesh merged = m.mesh();
  const map::Mesh m0 = map::extractMesh(m.submap(0).map), m1 = map::extractMesh(m.submap(1).map);
  ASSERT_GT(m0.vertices_K.size(), 100u);
  ASSERT_GT(m1.vertices_K.size(), 100u);
  ASSERT_EQ(merged.vertices_K.size(), m0.vertices_K.size() + m1.vertices_K.size());
  ASSERT_EQ(merged.triangles.size(), m0.triangles.size() + m1.triangles.size());
  ASSERT_EQ(merged.colours.size(), merged.vertices_K.size());
  ASSERT_EQ(merged.segments.size(), merged.vertices_K.size());
  const std::size_t n0 = m0.vertices_K.size();
  for (std::size_t i = 0; i < m1.triangles.size(); ++i)
    ASSERT_EQ(merged.triangles[m0.triangles.size() + i], (m1.triangles[i] + Eigen::Vector3i::Constant(int(n0))).eval());
  // Each vertex is its submap's vertex moved by T_WK and lies on that submap's scene in W.
  std::size_t near_surface = 0;
  for (std::size_t i = 0; i < merged.vertices_K.size(); ++i) {
    const bool first = i < n0;
    const Submap& s = m.submap(first ? 0 : 1);
    const Eigen::Vector3f& v_K = first ? m0.vertices_K[i] : m1.vertices_K[i - n0];
    const Vec3 v_W = merged.vertices_K[i].cast<double>();
    ASSERT_LT((v_W - s.T_WK * v_K.cast<double>()).norm(), 1e-5);
    near_surface += (first ? t.a : t.b).distance(v_W) < 2 * m.mapConfig().voxel_size;
  }
  std::printf("merged mesh: %zu vertices, %.4f within 2 voxels of the scene\n", merged.vertices_K.size(),
              double(near_surface) / double(merged.vertices_K.size()));
  EXPECT_GT(double(near_surface) / double(merged.vertices_K.size()), 0.98);
  EXPECT_TRUE(SubmapManager().mesh().vertices_K.empty());
}

// The merged render equals ray-casting every submap (no culling) and keeping the nearest
// surface, and it shows both boxes where the union of the two scenes has them.
TEST(SubmapQueries, RenderKeepsTheNearestSurfaceOfAllSubmaps) {
  TwoSubmaps t;
  const SubmapManager& m = t.m;
  const PinholeCamera cam = testCamera();
  const std::vector<Transform> views = {lookAt(Vec3(-0.5, 0.75, 1.4), Vec3(1.9, 0.75, 0.3)),
                                        lookAt(Vec3(0.0, -1.0, 1.2), Vec3(1.9, 1.0, 0.3)),
                                        lookAt(Vec3(4.0, 0.5, 1.0), Vec3(1.9, 0.75, 0.3)),
                                        lookAt(Vec3(0.0, 9.0, 1.2), Vec3(0.0, 12.0, 0.0))};  // nothing mapped there
  for (std::size_t k = 0; k < views.size(); ++k) {
    const Transform& T_WC = views[k];
    map::RenderOutput merged, expected, one;
    m.render(cam, T_WC, merged);
    for (std::size_t i = 0; i < m.size(); ++i) {
      const Submap& s = m.submap(i);
      s.map.render(cam, s.T_KW * T_WC, i == 0 ? expected : one);
      if (i == 0) continue;
      for (int v = 0; v < cam.height; ++v)
        for (int u = 0; u < cam.width; ++u) {
          const float z = one.depth.at<float>(v, u), ze = expected.depth.at<float>(v, u);
          if (!(z > 0)) continue;
          if (ze > 0) {
            // Nearest wins; within 4 voxels a surface with colour or id beats one without.
            auto data = [&](const map::RenderOutput& r) {
              return r.segments.at<std::int32_t>(v, u) != std::int32_t(map::kNoId) || r.colour.at<cv::Vec3b>(v, u) != cv::Vec3b(0, 0, 0);
            };
            const float tol = float(4 * m.mapConfig().voxel_size);
            const bool de = data(expected), d1 = data(one);
            const bool take = de == d1 ? z < ze : (d1 ? z < ze + tol : z < ze - tol);
            if (!take) continue;
          }
          expected.depth.at<float>(v, u) = z;
          expected.normals.at<cv::Vec3f>(v, u) = one.normals.at<cv::Vec3f>(v, u);
          expected.colour.at<cv::Vec3b>(v, u) = one.colour.at<cv::Vec3b>(v, u);
          expected.segments.at<std::int32_t>(v, u) = one.segments.at<std::int32_t>(v, u);
        }
    }
    EXPECT_TRUE(sameRender(merged, expected)) << "view " << k;
    std::size_t hits = 0, close = 0, box_a = 0, box_b = 0;
    for (int v = 0; v < cam.height; ++v)
      for (int u = 0; u < cam.width; ++u) {
        const float z = merged.depth.at<float>(v, u);
        if (!(z > 0)) continue;
        const Vec3 dir_W = T_WC.linear() * cam.ray(u, v);
        std::uint32_t ida = 0, idb = 0;
        const double ta = t.a.cast(T_WC.translation(), dir_W, &ida), tb = t.b.cast(T_WC.translation(), dir_W, &idb);
        const double truth = std::min(ta, tb);
        ++hits;
        close += std::abs(truth - z) < 0.1;
        const auto id = std::uint32_t(merged.segments.at<std::int32_t>(v, u));
        box_a += id == t.a.box_id, box_b += id == t.b.box_id;
      }
    std::printf("view %zu: %zu hits, %zu within 10 cm of the union scene, box ids %zu / %zu\n", k, hits, close, box_a,
                box_b);
    if (k == 3) {
      EXPECT_EQ(hits, 0u);
      continue;
    }
    EXPECT_GT(hits, 1000u);
    if (k < 2) {  // from the front (view 2 looks at the boxes' unobserved backs)
      EXPECT_GT(double(close) / double(hits), 0.95);
      EXPECT_GT(box_a, 20u);
      EXPECT_GT(box_b, 20u);
    }
  }
}

// ---- 4. the monolithic manager is a single OccupancyMap ----------------------------------------

using DemoSequence = sim::test::SimSequence;  // 160x120

// The first keyframe at the world origin (T_WK = identity): integrating through the manager
// with enabled = false, or with the defaults over fewer frames than min_frames, gives the map
// that integrating an OccupancyMap directly with T_KC = T_WC gives.
TEST(SubmapManager, MonolithicEqualsASingleOccupancyMap) {
  const DemoSequence seq;
  SubmapConfig mono;
  mono.enabled = false;
  SubmapManager a(mono), b(SubmapConfig{});
  map::OccupancyMap direct;
  cv::Mat depth, colour, ids;
  Transform T_WC;
  int i = 0;
  for (double t = 1.0; t <= 4.6; t += 0.4, ++i) {
    seq.frame(t, depth, colour, ids, T_WC);
    const std::uint64_t kf = std::uint64_t(i / 2);  // a keyframe every second frame
    const Transform T_WK = kf == 0 ? Transform::Identity() : T_WC;
    a.integrate(depth, &colour, &ids, seq.cam, T_WC, kf, T_WK);
    b.integrate(depth, &colour, &ids, seq.cam, T_WC, kf, T_WK);
    direct.integrate(map::IntegrationInput::registered(depth, &colour, &ids, seq.cam, T_WC));
  }
  for (const SubmapManager* m : {&a, &b}) {
    ASSERT_EQ(m->size(), 1u);
    const map::OccupancyMap& sm = m->submap(0).map;
    EXPECT_EQ(m->submap(0).frames, std::size_t(i));
    EXPECT_EQ(sm.blockCount(), direct.blockCount());
    EXPECT_EQ(sm.nodeCount(), direct.nodeCount());
    EXPECT_EQ(sm.memoryBytes(), direct.memoryBytes());
    map::RenderOutput r_direct, r_manager;
    Transform back = T_WC;
    back.translation() -= T_WC.linear().col(2) * 0.5;
    for (const Transform& view : {T_WC, back}) {
      direct.render(seq.cam, view, r_direct);
      m->render(seq.cam, view, r_manager);
      EXPECT_TRUE(sameRender(r_direct, r_manager));
      EXPECT_GT(cv::countNonZero(r_manager.depth), 1000);
    }
    std::size_t differ = 0;
    for (int k = 0; k < 20000; ++k) {
      const Vec3 p_W = T_WC * Vec3(0.37 * std::sin(k * 1.3), 0.29 * std::cos(k * 0.7), 0.4 + 3.6 * (k % 97) / 97.0);
      differ += m->state(p_W) != direct.state(p_W);
    }
    EXPECT_EQ(differ, 0u);
    EXPECT_EQ(m->mesh().vertices_K.size(), map::extractMesh(direct).vertices_K.size());
  }
}

}  // namespace
}  // namespace fa::submap
