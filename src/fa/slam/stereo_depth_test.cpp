// Depth from the simulator's stereo pair against its depth images.
#include "fa/slam/stereo_depth.hpp"

#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>

#include "fa/dataset/synthetic.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::slam {
namespace {

TEST(StereoDepth, MatchesTheRenderedDepth) {
  dataset::test::TempDir dir("stereo");
  auto cfg = sim::test::smallScene(640, 480, 2, 5);
  cfg.depth_noise = "none";
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  dataset::SyntheticDataset ds(dir / "scene", {});
  ASSERT_TRUE(ds.hasStereo());
  StereoDepth stereo(StereoDepthConfig{}, ds.camera(), ds.stereoBaseline());
  const RgbdFrame f = ds.load(1);
  cv::Mat depth;
  cv::Mat right;
  ds.loadRight(1, right);
  stereo.compute(f.colour, right, depth);
  ASSERT_EQ(depth.type(), CV_32FC1);
  std::vector<double> rel;
  std::size_t both = 0, truth = 0;
  for (int v = 0; v < depth.rows; ++v)
    for (int u = 0; u < depth.cols; ++u) {
      const float z = f.depth.at<float>(v, u), s = depth.at<float>(v, u);
      if (!(z > 0.3f && z < 6.f)) continue;
      ++truth;
      if (s > 0) ++both, rel.push_back(std::abs(s - z) / z);
    }
  std::sort(rel.begin(), rel.end());
  const double median = rel.empty() ? 1.0 : rel[rel.size() / 2], p90 = rel.empty() ? 1.0 : rel[rel.size() * 9 / 10];
  std::printf("stereo: %.2f of pixels with depth, median relative error %.4f, 90th percentile %.4f\n", double(both) / double(truth),
              median, p90);
  EXPECT_GT(double(both) / double(truth), 0.5);
  EXPECT_LT(median, 0.02);
  EXPECT_LT(p90, 0.1);
  EXPECT_THROW(stereo.compute(f.colour, cv::Mat(10, 10, CV_8UC3), depth), std::invalid_argument);
  StereoDepthConfig bad;
  bad.num_disparities = 50;
  EXPECT_THROW(StereoDepth(bad, ds.camera(), 0.1), std::invalid_argument);
}

}  // namespace
}  // namespace fa::slam
