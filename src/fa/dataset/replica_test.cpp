#include "fa/dataset/replica.hpp"

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

// Replica renders are exact: depth re-projects with sub-millimetre error (README: < 1 mm).
constexpr double kRenderedReprojectionTolerance_m = 0.002;

TEST(Replica, Room0SizeIntrinsicsDepthAndReprojection) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "replica-room0");
  EXPECT_EQ(detectFormat(dir), "replica");
  const ReplicaDataset ds(dir);
  EXPECT_EQ(ds.format(), "replica");
  ASSERT_EQ(ds.size(), 20u);
  EXPECT_EQ(ds.camera().width, 1200);
  EXPECT_EQ(ds.camera().height, 680);
  EXPECT_DOUBLE_EQ(ds.camera().fx, 600);
  EXPECT_DOUBLE_EQ(ds.camera().cy, 339.5);
  EXPECT_DOUBLE_EQ(ds.depthScale(), 6553.5);
  EXPECT_EQ(ds.camParamsFile(), dir / "cam_params.json");
  EXPECT_NEAR(ds.timestamp(3), 3 / DatasetConfig{}.fps, 1e-12);

  RgbdFrame f0, f1;
  ds.load(0, f0);
  ds.load(1, f1);
  EXPECT_EQ(f0.colour.type(), CV_8UC3);
  EXPECT_EQ(f0.colour.size(), cv::Size(1200, 680));
  EXPECT_EQ(f0.depth.type(), CV_32FC1);
  ASSERT_TRUE(f0.T_WC && f1.T_WC);
  double min_m = 0, max_m = 0;
  cv::minMaxLoc(f0.depth, &min_m, &max_m, nullptr, nullptr, f0.depth > 0);
  EXPECT_GT(min_m, 0.1);
  EXPECT_LT(max_m, 10.0);

  const auto r = test::reprojectDepth(ds.camera(), f0.depth, *f0.T_WC, f1.depth, *f1.T_WC);
  std::printf("[ measure  ] replica-room0 frame 0 -> 1: median |dz| %.5f m over %zu pixels (overlap %.3f)\n",
              r.median_error_m, r.matched, r.overlap);
  EXPECT_GT(r.overlap, 0.5);
  EXPECT_LT(r.median_error_m, kRenderedReprojectionTolerance_m);

  // load() reuses the frame's depth buffer.
  const void* depth_data = f0.depth.data;
  ds.load(2, f0);
  EXPECT_EQ(f0.depth.data, depth_data);
  EXPECT_EQ(f0.index, 2u);
}

TEST(Replica, CamParamsOneLevelUpAndDepthScaleOverride) {
  TempDir tmp("replica_up");
  const auto scene = tmp / "office9";
  test::makeTinyReplica(scene);
  fs::rename(scene / "cam_params.json", tmp / "cam_params.json");
  const ReplicaDataset ds(scene);
  EXPECT_EQ(ds.camParamsFile(), tmp / "cam_params.json");
  EXPECT_EQ(ds.size(), 3u);
  EXPECT_NEAR(ds.load(0).depth.at<float>(0, 0), 2.0, 1e-4);
  EXPECT_NEAR(ds.pose(2)->translation().x(), 0.2, 1e-12);

  DatasetConfig cfg;
  cfg.depth_scale = 6553.5 / 2;  // depth units twice as large: depth doubles
  const ReplicaDataset scaled(scene, cfg);
  EXPECT_NEAR(scaled.load(0).depth.at<float>(0, 0), 4.0, 2e-4);
}

TEST(Replica, MissingCamParamsNamesBothPlaces) {
  TempDir tmp("replica_nocam");
  const auto scene = tmp / "scene";
  test::makeTinyReplica(scene);
  fs::remove(scene / "cam_params.json");
  try {
    ReplicaDataset ds(scene);
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find((scene / "cam_params.json").string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find((tmp / "cam_params.json").string()), std::string::npos) << e.what();
  }
}

TEST(Replica, ColourOfAnotherSizeIsResizedToDepth) {
  TempDir tmp("replica_resize");
  test::makeTinyReplica(tmp.path());
  test::writeImageFile(tmp / "results/frame000001.jpg", test::testColour(128, 96, 1));
  const ReplicaDataset ds(tmp.path());
  const auto f = ds.load(1);
  EXPECT_EQ(f.colour.size(), cv::Size(64, 48));
  EXPECT_EQ(f.colour.type(), CV_8UC3);
}

}  // namespace
}  // namespace fa::dataset
