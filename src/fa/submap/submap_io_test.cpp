// Segment tables per submap, and the set of submaps on disk: a saved set loads with the same
// submaps, poses, maps and tables; a new save writes a new generation of files and removes
// the old ones only after its index is in place; bad files are named and refused.
#include <cstring>
#include <fstream>
#include <functional>
#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/submap/submap_test_util.hpp"

namespace fa::submap {
namespace {

using map::test::AnalyticScene;
using map::test::lookAt;
using map::test::testCamera;

using test::sameBits;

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
  EXPECT_GE(m.maxSegmentId(), s.box_id);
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
  EXPECT_EQ(l.maxSegmentId(), m.maxSegmentId());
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
  // Saving a smaller set over it: new files of a new generation, the index names only them,
  // and the older generation's files are gone.
  EXPECT_TRUE(std::filesystem::exists(dir / "submaps" / "g1_001.famap"));
  SubmapManager one(SubmapConfig{}, m.mapConfig(), 2);
  test::feedWithFeatures(one, s, map::test::testPoses(s)[0], 5, Transform::Identity(), 0);
  one.save(dir);
  EXPECT_EQ(SubmapManager::load(dir).size(), 1u);
  std::size_t files = 0;
  for (const auto& f : std::filesystem::directory_iterator(dir / "submaps")) {
    ++files;
    EXPECT_EQ(f.path().filename().string().rfind("g2_000.", 0), 0u) << f.path();
  }
  EXPECT_EQ(files, 2u);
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
  auto edited = [&](const std::function<void(nlohmann::json&)>& edit) {
    auto j = nlohmann::json::parse(index);
    edit(j);
    return j.dump(2);
  };
  auto expectRefusedWith = [&](const std::string& what, const std::function<void(nlohmann::json&)>& edit, const std::string& message) {
    writeIndex(edited(edit));
    try {
      SubmapManager::load(dir);
      ADD_FAILURE() << what << ": loaded";
    } catch (const InputError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("submaps.json"), std::string::npos) << what << ": " << m;
      EXPECT_NE(m.find(message), std::string::npos) << what << ": " << m;
    }
  };
  expectRefusedWith("not rigid", [](nlohmann::json& j) { j["submaps"][1]["T_WK"][0] = 7.0; }, "not a rigid transform");
  expectRefusedWith("a reflection", [](nlohmann::json& j) {
    for (int k : {0, 1, 2}) j["submaps"][1]["T_WK"][std::size_t(k)] = -j["submaps"][1]["T_WK"][std::size_t(k)].get<double>();
  }, "not a rigid transform");
  expectRefusedWith("wrong type", [](nlohmann::json& j) { j["version"] = "one"; }, "version has the wrong type");
  expectRefusedWith("bad config", [](nlohmann::json& j) { j["config"]["overlap_ratio"] = 5.0; }, "submap.overlap_ratio");
  expectRefusedWith("outside the folder", [](nlohmann::json& j) { j["submaps"][0]["map"] = "../elsewhere.famap"; }, "leaves the map folder");
  expectRefusedWith("same keyframe twice", [](nlohmann::json& j) { j["submaps"][1]["keyframe_id"] = j["submaps"][0]["keyframe_id"]; },
                    "anchors an earlier submap");
  writeIndex(index);
  EXPECT_EQ(SubmapManager::load(dir).size(), 2u);
  const std::string second = nlohmann::json::parse(index)["submaps"][1]["map"];
  std::filesystem::resize_file(dir / second, 100);
  expectRefused("truncated map", second);
  std::filesystem::remove(dir / second);
  expectRefused("missing map", second);
}

}  // namespace
}  // namespace fa::submap
