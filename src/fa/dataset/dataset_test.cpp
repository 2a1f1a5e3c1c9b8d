#include "fa/dataset/dataset.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/replica.hpp"
#include "fa/dataset/summary.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

TEST(DatasetDetect, EachTinyLayout) {
  TempDir tmp("detect");
  test::makeTinyReplica(tmp / "replica");
  test::makeTinyReplicaSem(tmp / "sem");
  test::makeTinySevenScenes(tmp / "7scenes");
  test::makeTinyTumKeyframes(tmp / "tum");
  EXPECT_EQ(detectFormat(tmp / "replica"), "replica");
  EXPECT_EQ(detectFormat(tmp / "sem"), "replica-sem");
  EXPECT_EQ(detectFormat(tmp / "7scenes"), "7scenes");
  EXPECT_EQ(detectFormat(tmp / "tum"), "tum");
  for (const char* name : {"replica", "sem", "7scenes", "tum"}) {
    const auto ds = openDataset(tmp / name);
    EXPECT_EQ(ds->size(), 3u) << name;
    EXPECT_EQ(ds->camera().width, 64) << name;
    const auto f = ds->load(2);
    EXPECT_NEAR(f.depth.at<float>(10, 10), 2.0, 1e-3) << name;
    ASSERT_TRUE(f.T_WC.has_value()) << name;
    EXPECT_NEAR(f.T_WC->translation().x(), 0.2, 1e-9) << name;
    EXPECT_EQ(ds->hasInstances(), std::string(name) == "sem") << name;
  }
  EXPECT_THROW(openDataset(tmp / "replica")->loadInstances(0), InputError);
}

TEST(DatasetDetect, SyntheticIsReplicaWithSceneJson) {
  TempDir tmp("synthetic");
  test::makeTinyReplica(tmp.path());
  test::writeText(tmp / "scene.json", "{}");
  EXPECT_EQ(detectFormat(tmp.path()), "synthetic");
  // An empty scene.json has none of the simulator's tables: the reader names the file.
  try {
    openDataset(tmp.path());
    FAIL() << "an empty scene.json was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("scene.json"), std::string::npos) << e.what();
  }
  // Forcing the replica reader still reads the Replica part of the folder.
  DatasetConfig cfg;
  cfg.format = "replica";
  const auto ds = openDataset(tmp.path(), cfg);
  EXPECT_EQ(ds->format(), "replica");
  EXPECT_EQ(ds->size(), 3u);
}

TEST(DatasetOpen, FormatForcesTheReaderAndDepthScaleOverrides) {
  TempDir tmp("force");
  test::makeTinySevenScenes(tmp.path());
  DatasetConfig cfg;
  cfg.format = "replica";
  try {
    openDataset(tmp.path(), cfg);
    FAIL() << "the replica reader must reject a 7-Scenes folder";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cam_params.json"), std::string::npos) << e.what();
  }
  cfg.format = "7scenes";
  cfg.depth_scale = 500;
  EXPECT_NEAR(openDataset(tmp.path(), cfg)->load(0).depth.at<float>(0, 0), 4.0, 1e-6);
  cfg.format = "kinect";
  try {
    openDataset(tmp.path(), cfg);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("'kinect'"), std::string::npos) << e.what();
  }
}

TEST(DatasetSummary, TinyFolder) {
  TempDir tmp("summary");
  test::makeTinySevenScenes(tmp.path(), {.frames = 5});
  const auto ds = openDataset(tmp.path());
  const auto s = summarizeDataset(*ds, 3);
  EXPECT_EQ(s.frames, 5u);
  EXPECT_EQ(s.depth_frames_sampled, 3u);
  EXPECT_EQ(s.depth_valid_pixels, 3u * 64 * 48);
  EXPECT_NEAR(*s.depth_min_m, 2.0, 1e-6);
  EXPECT_NEAR(*s.depth_median_m, 2.0, kSummaryDepthBin_m);
  EXPECT_NEAR(*s.depth_max_m, 2.0, 1e-6);
  EXPECT_DOUBLE_EQ(s.pose_coverage, 1.0);
  EXPECT_NEAR(s.path_length_m, 0.4, 1e-9);
  EXPECT_NEAR(s.duration_s, 4 / DatasetConfig{}.fps, 1e-12);
  EXPECT_EQ(evenlySpacedFrames(5, 3), (std::vector<std::size_t>{0, 2, 4}));
  EXPECT_EQ(evenlySpacedFrames(2, 20), (std::vector<std::size_t>{0, 1}));
  EXPECT_EQ(evenlySpacedFrames(9, 1), (std::vector<std::size_t>{0}));
  EXPECT_THROW(summarizeDataset(*ds, 0), InputError);
}

struct SharedFolder {
  const char* name;
  const char* format;
  std::size_t frames;
  int width, height;
  bool instances;
};

TEST(DatasetInfo, JsonForEverySharedFolder) {
  const SharedFolder folders[] = {{"replica-office0-sem", "replica-sem", 81, 1200, 680, true},
                                  {"replica-room0", "replica", 20, 1200, 680, false},
                                  {"7scenes-redkitchen", "7scenes", 400, 640, 480, false},
                                  {"tum-fr3-cabinet-keyframes", "tum", 58, 640, 480, false}};
  int found = 0;
  for (const auto& f : folders) {
    const fs::path dir = test::sharedFolder(f.name);
    if (dir.empty()) continue;
    ++found;
    const auto r = test::runFa("info " + test::quoted(dir) + " --json");
    ASSERT_EQ(r.exit_code, 0) << f.name << ": " << r.err;
    EXPECT_NE(r.err.find("# effective configuration"), std::string::npos) << "configuration goes to stderr";
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j["format"], f.format);
    EXPECT_EQ(j["frames"], f.frames);
    EXPECT_EQ(j["width"], f.width);
    EXPECT_EQ(j["height"], f.height);
    EXPECT_EQ(j["has_instances"], f.instances);
    EXPECT_GT(j["intrinsics"]["fx"].get<double>(), 0);
    EXPECT_GT(j["depth_min_m"].get<double>(), 0.1);
    EXPECT_LT(j["depth_max_m"].get<double>(), 10.0);
    EXPECT_LE(j["depth_min_m"].get<double>(), j["depth_median_m"].get<double>());
    EXPECT_LE(j["depth_median_m"].get<double>(), j["depth_max_m"].get<double>());
    EXPECT_DOUBLE_EQ(j["pose_coverage"].get<double>(), 1.0);
    EXPECT_GT(j["path_length_m"].get<double>(), 0.0);
    EXPECT_GT(j["duration_s"].get<double>(), 0.0);
  }
  if (found == 0) GTEST_SKIP() << "no shared data folder under " << test::sharedDataDir();
}

TEST(DatasetInfo, TextOutputAndFormatOption) {
  TempDir tmp("info_text");
  test::makeTinyReplica(tmp.path());
  const auto r = test::runFa("info -q --format replica " + test::quoted(tmp.path()));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* key : {"format:", "frames:", "width:", "height:", "intrinsics:", "depth range:",
                          "pose coverage:", "duration:", "path length:"})
    EXPECT_NE(r.out.find(key), std::string::npos) << key << "\n" << r.out;
  EXPECT_NE(r.out.find("replica"), std::string::npos);
  EXPECT_EQ(r.err.find("# effective configuration"), std::string::npos) << "-q hides the configuration";
}

}  // namespace
}  // namespace fa::dataset
