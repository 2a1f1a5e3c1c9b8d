#include "fa/dataset/seven_scenes.hpp"

#include <gtest/gtest.h>

#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

using test::TempDir;

// Real Kinect depth with KinectFusion poses: the task's bound for consecutive frames.
constexpr double kSensorReprojectionTolerance_m = 0.02;

TEST(SevenScenes, RedKitchenSizeIntrinsicsDepthAndReprojection) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "7scenes-redkitchen");
  EXPECT_EQ(detectFormat(dir), "7scenes");
  const SevenScenesDataset ds(dir);
  ASSERT_EQ(ds.size(), 400u);
  EXPECT_EQ(ds.camera().width, 640);
  EXPECT_EQ(ds.camera().height, 480);
  EXPECT_DOUBLE_EQ(ds.camera().fx, 585);
  EXPECT_DOUBLE_EQ(ds.camera().cx, 320);
  EXPECT_DOUBLE_EQ(ds.camera().cy, 240);

  for (const std::size_t i : {std::size_t(0), std::size_t(200)}) {
    const auto a = ds.load(i), b = ds.load(i + 1);
    EXPECT_EQ(a.colour.size(), cv::Size(640, 480));
    ASSERT_TRUE(a.T_WC && b.T_WC);
    double min_m = 0, max_m = 0;
    cv::minMaxLoc(a.depth, &min_m, &max_m, nullptr, nullptr, a.depth > 0);
    EXPECT_GT(min_m, 0.2);
    EXPECT_LT(max_m, 8.0);  // Kinect range; 65535 ("invalid") must not appear as 65.5 m
    const auto r = test::reprojectDepth(ds.camera(), a.depth, *a.T_WC, b.depth, *b.T_WC);
    std::printf("[ measure  ] 7scenes-redkitchen frame %zu -> %zu: median |dz| %.5f m over %zu pixels (overlap %.3f)\n",
                i, i + 1, r.median_error_m, r.matched, r.overlap);
    EXPECT_GT(r.overlap, 0.5);
    EXPECT_LT(r.median_error_m, kSensorReprojectionTolerance_m);
  }
}

TEST(SevenScenes, InvalidDepthCodeAndNonFinitePose) {
  TempDir tmp("7scenes");
  test::makeTinySevenScenes(tmp.path());
  cv::Mat depth = test::testDepth(64, 48, 1500);
  depth.at<unsigned short>(3, 4) = kSevenScenesInvalidDepth;
  depth.at<unsigned short>(3, 5) = 0;
  test::writeImageFile(tmp / "frame-000001.depth.png", depth);
  test::writeText(tmp / "frame-000002.pose.txt", "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n0 0 0 1\n");
  const SevenScenesDataset ds(tmp.path());
  ASSERT_EQ(ds.size(), 3u);
  EXPECT_TRUE(ds.pose(1).has_value());
  EXPECT_FALSE(ds.pose(2).has_value());
  EXPECT_FALSE(ds.load(2).T_WC.has_value());
  const auto f = ds.load(1);
  EXPECT_FLOAT_EQ(f.depth.at<float>(3, 4), 0.0f);
  EXPECT_FLOAT_EQ(f.depth.at<float>(3, 5), 0.0f);
  EXPECT_FLOAT_EQ(f.depth.at<float>(3, 6), 1.5f);
}

}  // namespace
}  // namespace fa::dataset
