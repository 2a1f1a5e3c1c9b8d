// Segment tables per submap, and the set of submaps on disk: a saved set loads with the same
// submaps, poses, maps and tables; bad files are named and refused; nothing is lost on an
// interrupted save.
#include <cstring>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/submap/submap_test_util.hpp"

namespace fa::submap {
namespace {

using map::test::AnalyticScene;
using map::test::lookAt;
using map::test::testCamera;

bool sameBits(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int v = 0; v < a.rows; ++v)
    if (std::memcmp(a.ptr(v), b.ptr(v), a.cols * a.elemSize()) != 0) return false;
  return true;
}

TEST(SubmapSegments, EachSubmapKeepsItsOwnTableAndIdsAreShared) {
  const AnalyticScene s;
  SubmapManager m = test::twoSubmapsOfTheBox(s);
  ASSERT_EQ(m.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    const auto& t = m.submap(i).segments;
    EXPECT_EQ(t.dim(), 2);
    ASSERT_GE(t.row(s.floor_id), 0) << "submap " << i;
    ASSERT_GE(t.row(s.box_id), 0) << "submap " << i;
    float f[2];
    t.feature(std::size_t(t.row(s.box_id)), f);
    EXPECT_NEAR(f[1], 1.f, 1e-3) << "the box's feature";
    EXPECT_NEAR(f[0], 0.f, 1e-3);
    const auto& box = t.segments()[std::size_t(t.row(s.box_id))];
    EXPECT_GT(box.voxels, 20u);
    // The centroid is kept in K; in W it lies on the scene's box.
    const Vec3 c_W = m.submap(i).T_WK * box.centroid_K;
    EXPECT_LT((c_W - s.box.center()).norm(), 0.4) << c_W.transpose();
  }
  EXPECT_EQ(m.submap(0).segments.segments()[0].first_frame, 0);
  EXPECT_EQ(m.submap(1).segments.segments()[0].first_frame, 2);
  // Ids come from one counter above every id in any table.
  EXPECT_GT(m.nextSegmentId(), s.box_id);
  EXPECT_EQ(m.segmentCount(), m.submap(0).segments.size() + m.submap(1).segments.size());
}

TEST(SubmapSegments, LookupReadsTheActiveSubmapOnly) {
  const AnalyticScene s;
  SubmapConfig cfg;
  cfg.min_frames = 0;
  cfg.max_keyframes = 0;
  SubmapManager m(cfg, map::test::testMapConfig(), 2);
  const PinholeCamera cam = testCamera();
  cv::Mat depth, colour, ids, looked;
  const Transform T_WC = map::test::testPoses(s)[0];
  m.lookupSegments(depth = cv::Mat::zeros(cam.height, cam.width, CV_32FC1), cam, T_WC, looked);
  EXPECT_EQ(cv::countNonZero(looked != std::int32_t(map::kNotMapped)), 0) << "before any submap";
  test::feedWithFeatures(m, s, T_WC, 1, Transform::Identity(), 0);
  s.render(cam, T_WC, m.mapConfig().far_plane, depth, colour, ids);
  m.lookupSegments(depth, cam, T_WC, looked);
  EXPECT_GT(cv::countNonZero(looked == std::int32_t(s.box_id)), 500) << "the first submap knows the box";
  // A new keyframe starts a new submap: its lookup is all "not mapped" (tracking never
  // crosses submaps), though the old submap still holds the box.
  const auto in = SubmapInput::registered(depth, &colour, &ids, cam, T_WC, 2, Transform::Identity());
  FrameResult r = m.select(in);
  ASSERT_TRUE(r.started);
  EXPECT_EQ(m.select(in).started, false) << "selecting the same frame again changes nothing";
  EXPECT_EQ(m.size(), 2u);
  m.lookupSegments(depth, cam, T_WC, looked);
  EXPECT_EQ(cv::countNonZero(looked != std::int32_t(map::kNotMapped)), 0);
  m.fuseSegments(ids, test::surfaceFeatures(ids, s), 1);
  m.integrateSelected(in, r);
  EXPECT_EQ(m.submap(1).frames, 1u);
  EXPECT_EQ(m.submap(0).frames, 1u);
  EXPECT_GE(m.submap(1).segments.row(s.box_id), 0);
}

TEST(SubmapFiles, SaveLoadKeepsSubmapsPosesMapsAndTables) {
  const AnalyticScene s;
  SubmapManager m = test::twoSubmapsOfTheBox(s);
  Mat3 R;
  R << 0, 0, 1, 0, 1, 0, -1, 0, 0;
  m.updateKeyframePoses({{11, makeTransform(R, Vec3(0.5, 1.5, -0.25)) * m.submap(1).T_WK}});
  const dataset::test::TempDir tmp("submap_files");
  const auto dir = tmp.path();
  m.save(dir);
  ASSERT_TRUE(std::filesystem::exists(dir / "submaps.json"));
  const SubmapManager l = SubmapManager::load(dir);
  ASSERT_EQ(l.size(), 2u);
  EXPECT_EQ(l.nextSegmentId(), m.nextSegmentId());
  EXPECT_EQ(l.featureDim(), 2);
  EXPECT_EQ(l.config().max_keyframes, 0);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(l.submap(i).keyframe_id, m.submap(i).keyframe_id);
    EXPECT_TRUE(l.submap(i).T_WK.matrix() == m.submap(i).T_WK.matrix()) << "poses are written exactly";
    EXPECT_EQ(l.submap(i).frames, m.submap(i).frames);
    EXPECT_EQ(l.submap(i).reason, m.submap(i).reason);
    EXPECT_EQ(l.submap(i).map.blockCount(), m.submap(i).map.blockCount());
    ASSERT_EQ(l.submap(i).segments.size(), m.submap(i).segments.size());
    for (std::size_t r = 0; r < m.submap(i).segments.size(); ++r) {
      EXPECT_EQ(l.submap(i).segments.segments()[r].id, m.submap(i).segments.segments()[r].id);
      EXPECT_EQ(l.submap(i).segments.segments()[r].voxels, m.submap(i).segments.segments()[r].voxels);
    }
  }
  EXPECT_EQ(l.findByKeyframe(11), &l.submap(1));
  // Every query answers the same.
  map::RenderOutput a, b;
  const Transform T_WC = lookAt(Vec3(-0.3, 0.4, 1.4), s.box.center());
  m.render(testCamera(), T_WC, a);
  l.render(testCamera(), T_WC, b);
  EXPECT_TRUE(sameBits(a.depth, b.depth) && sameBits(a.segments, b.segments) && sameBits(a.colour, b.colour));
  EXPECT_GT(cv::countNonZero(a.depth), 1000);
  for (double x = -0.5; x < 3; x += 0.21)
    for (double y = -1; y < 1; y += 0.17)
      for (double z = -0.1; z < 0.8; z += 0.13) ASSERT_EQ(l.state(Vec3(x, y, z)), m.state(Vec3(x, y, z)));
  // Saving a smaller set over it: the index names only its files, the others are removed.
  SubmapManager one(SubmapConfig{}, m.mapConfig(), 2);
  test::feedWithFeatures(one, s, map::test::testPoses(s)[0], 5, Transform::Identity(), 0);
  one.save(dir);
  EXPECT_EQ(SubmapManager::load(dir).size(), 1u);
  EXPECT_FALSE(std::filesystem::exists(dir / "submaps" / "001.famap"));
}

// Every bad folder is refused with fa::InputError naming the bad file.
TEST(SubmapFiles, RefusesMissingTruncatedAndForeignFiles) {
  const AnalyticScene s;
  const SubmapManager m = test::twoSubmapsOfTheBox(s);
  const dataset::test::TempDir tmp("submap_bad");
  const auto dir = tmp.path();
  auto expectRefused = [&](const std::string& what, const std::string& file_part) {
    try {
      SubmapManager::load(dir);
      ADD_FAILURE() << what << ": loaded";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(file_part), std::string::npos) << what << ": " << e.what();
    }
  };
  expectRefused("no index", "submaps.json");
  m.save(dir);
  std::string index;
  {
    std::ifstream in(dir / "submaps.json");
    index.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto writeIndex = [&](const std::string& text) { std::ofstream(dir / "submaps.json", std::ios::trunc) << text; };
  writeIndex(index.substr(0, index.size() / 2));
  expectRefused("truncated index", "submaps.json");
  writeIndex("{\"format\": \"something-else\", \"version\": 1}");
  expectRefused("foreign index", "submaps.json");
  std::string bad_pose = index;
  bad_pose.replace(bad_pose.find("\"T_WK\": [") + 9, 1, "7");  // a rotation entry of 7
  writeIndex(bad_pose);
  expectRefused("not rigid", "submaps.json");
  writeIndex(index);
  std::filesystem::resize_file(dir / "submaps" / "001.famap", 100);
  expectRefused("truncated map", "001.famap");
  std::filesystem::remove(dir / "submaps" / "001.famap");
  expectRefused("missing map", "001.famap");
}

}  // namespace
}  // namespace fa::submap
