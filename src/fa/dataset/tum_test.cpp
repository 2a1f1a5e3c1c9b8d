#include "fa/dataset/tum.hpp"

#include <algorithm>
#include <numbers>

#include <gtest/gtest.h>

#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

using test::TempDir;

// Keyframes 0.67 s apart (0.1-0.2 m, 3-17 degrees), hand-held, motion-capture ground truth.
// Consecutive keyframes overlap well (63-98 % of the pixels land on valid depth), but the
// per-pair median ranges from 4 mm to 5 cm: the ground truth is good to about a
// centimetre, and keyframe 0's pose is off by about 5 cm (every pair with frame 0 gives
// 4.8-6.1 cm, pairs among frames 1-6 give 0.5-1.2 cm even three keyframes apart). So the
// check is: the median over the first pairs is below 2 cm, no pair is worse than 6 cm,
// and every pair is better aligned with the relative pose than without it.
constexpr std::size_t kKeyframePairs = 10;
constexpr double kKeyframeMedianTolerance_m = 0.02;
constexpr double kKeyframeWorstPairTolerance_m = 0.06;

TEST(Tum, CabinetKeyframesSizeIntrinsicsDepthAndReprojection) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "tum-fr3-cabinet-keyframes");
  EXPECT_EQ(detectFormat(dir), "tum");
  const TumDataset ds(dir);
  EXPECT_TRUE(ds.keyframeLayout());
  ASSERT_EQ(ds.size(), 58u);
  EXPECT_EQ(ds.camera().width, 640);
  EXPECT_EQ(ds.camera().height, 480);
  EXPECT_EQ(ds.intrinsicsFile(), dir / "TUM3.yaml");
  EXPECT_DOUBLE_EQ(ds.camera().fx, 535.4);
  EXPECT_DOUBLE_EQ(ds.camera().fy, 539.2);
  EXPECT_DOUBLE_EQ(ds.camera().cx, 320.1);
  EXPECT_DOUBLE_EQ(ds.camera().cy, 247.6);
  EXPECT_DOUBLE_EQ(ds.depthScale(), 5000);
  EXPECT_DOUBLE_EQ(ds.timestamp(0), 1341841278.8427);  // groundtruth.txt line 1

  std::vector<double> medians;
  RgbdFrame a = ds.load(0), b;
  double min_m = 0, max_m = 0;
  cv::minMaxLoc(a.depth, &min_m, &max_m, nullptr, nullptr, a.depth > 0);
  EXPECT_GT(min_m, 0.2);
  EXPECT_LT(max_m, 10.0);
  for (std::size_t i = 0; i < kKeyframePairs; ++i) {
    ds.load(i + 1, b);
    ASSERT_TRUE(a.T_WC && b.T_WC);
    const auto r = test::reprojectDepth(ds.camera(), a.depth, *a.T_WC, b.depth, *b.T_WC);
    const auto unaligned = test::reprojectDepth(ds.camera(), a.depth, *a.T_WC, b.depth, *a.T_WC);
    std::printf("[ measure  ] tum-fr3-cabinet-keyframes %zu -> %zu: median |dz| %.5f m (overlap %.3f), "
                "without the relative pose %.5f m\n",
                i, i + 1, r.median_error_m, r.overlap, unaligned.median_error_m);
    EXPECT_GT(r.overlap, 0.5);
    EXPECT_LT(r.median_error_m, kKeyframeWorstPairTolerance_m);
    EXPECT_LT(r.median_error_m, unaligned.median_error_m);
    medians.push_back(r.median_error_m);
    std::swap(a, b);
  }
  std::nth_element(medians.begin(), medians.begin() + std::ptrdiff_t(medians.size() / 2), medians.end());
  std::printf("[ measure  ] tum-fr3-cabinet-keyframes: median over %zu pairs %.5f m\n", medians.size(),
              medians[medians.size() / 2]);
  EXPECT_LT(medians[medians.size() / 2], kKeyframeMedianTolerance_m);
}

TEST(Tum, NearestTime) {
  const std::vector<double> t = {1.0, 2.0, 3.0};
  EXPECT_EQ(nearestTime(t, 2.4, 0.5).value_or(99), 1u);
  EXPECT_EQ(nearestTime(t, 2.6, 0.5).value_or(99), 2u);
  EXPECT_EQ(nearestTime(t, 0.8, 0.5).value_or(99), 0u);
  EXPECT_EQ(nearestTime(t, 3.3, 0.5).value_or(99), 2u);
  EXPECT_FALSE(nearestTime(t, 3.6, 0.5).has_value());
  EXPECT_FALSE(nearestTime({}, 1.0, 0.5).has_value());
}

TEST(Tum, InterpolatePoseSlerpsBetweenBracketingSamples) {
  const auto pose = [](double angle, double x) {
    return makeTransform(Eigen::AngleAxisd(angle, Vec3::UnitZ()).toRotationMatrix(), Vec3(x, 0, 0));
  };
  const std::vector<StampedPose> gt = {{1.0, pose(0.0, 0.0)}, {1.1, pose(0.2, 1.0)}, {2.0, pose(0.4, 5.0)}};
  const auto mid = interpolatePose(gt, 1.025, 0.1);
  ASSERT_TRUE(mid.has_value());
  EXPECT_NEAR(mid->translation().x(), 0.25, 1e-9);
  EXPECT_NEAR(Eigen::AngleAxisd(mid->linear()).angle(), 0.05, 1e-9);
  // 1.3: the bracketing samples are 0.2 s and 0.7 s away; the nearest (1.1) is beyond 0.1 s.
  EXPECT_FALSE(interpolatePose(gt, 1.3, 0.1).has_value());
  // 1.15: only the earlier sample is close, so it is used as is.
  const auto near = interpolatePose(gt, 1.15, 0.1);
  ASSERT_TRUE(near.has_value());
  EXPECT_NEAR(near->translation().x(), 1.0, 1e-12);
  EXPECT_NEAR(interpolatePose(gt, 2.0, 0.01)->translation().x(), 5.0, 1e-12);
  EXPECT_FALSE(interpolatePose({}, 1.0, 0.1).has_value());
}

TEST(Tum, StandardLayoutAssociatesRgbAndInterpolatesGroundtruth) {
  TempDir tmp("tum_std");
  const int w = 16, h = 12;
  std::string rgb = "# color images\n# timestamp filename\n", depth = "# depth maps\n";
  for (int k = 0; k < 4; ++k) {
    const double t = 10.0 + 0.1 * k;
    test::writeImageFile(tmp / fmt::format("rgb/{:.6f}.png", t), cv::Mat(h, w, CV_8UC3, cv::Scalar::all(50 * k)));
    rgb += fmt::format("{:.6f} rgb/{:.6f}.png\n", t, t);
  }
  // 10.25 has no rgb image within 0.02 s and is skipped; 10.302 is past the last groundtruth
  // sample (10.30), which is then used as the nearest one.
  for (const double t : {10.005, 10.105, 10.25, 10.302}) {
    test::writeImageFile(tmp / fmt::format("depth/{:.6f}.png", t), test::testDepth(w, h, 10000));
    depth += fmt::format("{:.6f} depth/{:.6f}.png\n", t, t);
  }
  test::writeText(tmp / "rgb.txt", rgb);
  test::writeText(tmp / "depth.txt", depth);
  // Ground truth at 100 Hz: x = t - 10 m, yaw = t - 10 rad.
  std::string gt = "# ground truth trajectory\n# timestamp tx ty tz qx qy qz qw\n";
  for (int k = 0; k <= 30; ++k) {
    const double s = 0.01 * k;
    gt += fmt::format("{:.4f} {} 0 0 0 0 {} {}\n", 10.0 + s, s, std::sin(s / 2), std::cos(s / 2));
  }
  test::writeText(tmp / "groundtruth.txt", gt);

  EXPECT_EQ(detectFormat(tmp.path()), "tum");
  const TumDataset ds(tmp.path());
  EXPECT_FALSE(ds.keyframeLayout());
  ASSERT_EQ(ds.size(), 3u);
  EXPECT_EQ(ds.skippedDepthImages(), 1u);
  EXPECT_TRUE(ds.intrinsicsFile().empty());
  EXPECT_DOUBLE_EQ(ds.camera().fx, DatasetConfig{}.tum_fx);
  EXPECT_EQ(ds.camera().width, w);
  EXPECT_DOUBLE_EQ(ds.timestamp(1), 10.105);
  const auto f1 = ds.load(1);
  EXPECT_EQ(f1.colour.at<cv::Vec3b>(0, 0)[0], 50);  // the rgb image of 10.1
  EXPECT_NEAR(f1.depth.at<float>(0, 0), 2.0, 1e-6);  // 10000 / 5000
  ASSERT_TRUE(f1.T_WC.has_value());
  EXPECT_NEAR(f1.T_WC->translation().x(), 0.105, 1e-9);
  EXPECT_NEAR(Eigen::AngleAxisd(f1.T_WC->linear()).angle(), 0.105, 1e-9);
  EXPECT_NEAR(ds.pose(2)->translation().x(), 0.30, 1e-9);
}

TEST(Tum, KeyframesWithYamlIntrinsicsAndDepthFactor) {
  TempDir tmp("tum_kf");
  test::makeTinyTumKeyframes(tmp.path());
  test::writeText(tmp / "TUM1.yaml",
                  "%YAML:1.0\n# camera\nCamera.fx: 517.3\nCamera.fy: 516.5\nCamera.cx: 318.6\nCamera.cy: 255.3\n"
                  "Camera.RGB: 1\nDepthMapFactor: 10000.0\n");
  const TumDataset ds(tmp.path());
  EXPECT_TRUE(ds.keyframeLayout());
  ASSERT_EQ(ds.size(), 3u);
  EXPECT_EQ(ds.intrinsicsFile(), tmp / "TUM1.yaml");
  EXPECT_DOUBLE_EQ(ds.camera().fx, 517.3);
  EXPECT_DOUBLE_EQ(ds.camera().cy, 255.3);
  EXPECT_NEAR(ds.load(0).depth.at<float>(0, 0), 1.0, 1e-6);  // written for 5000, read with 10000
  EXPECT_DOUBLE_EQ(ds.timestamp(2), 101.0);
  EXPECT_NEAR(ds.pose(2)->translation().x(), 0.2, 1e-12);
}

}  // namespace
}  // namespace fa::dataset
