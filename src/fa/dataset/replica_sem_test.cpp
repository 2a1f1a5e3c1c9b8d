#include "fa/dataset/replica_sem.hpp"

#include <set>

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::dataset {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

// Replica renders are exact: depth re-projects with sub-millimetre error (README: < 1 mm).
constexpr double kRenderedReprojectionTolerance_m = 0.002;

TEST(ReplicaSem, Office0SizeIntrinsicsDepthAndReprojection) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "replica-office0-sem");
  EXPECT_EQ(detectFormat(dir), "replica-sem");
  const ReplicaSemDataset ds(dir);
  ASSERT_EQ(ds.size(), 81u);
  EXPECT_EQ(ds.camera().width, 1200);
  EXPECT_EQ(ds.camera().height, 680);
  EXPECT_DOUBLE_EQ(ds.camera().fx, 600);
  EXPECT_DOUBLE_EQ(ds.camera().cx, 599.5);

  const auto f0 = ds.load(0), f1 = ds.load(1);
  EXPECT_EQ(f0.colour.size(), cv::Size(1200, 680));
  ASSERT_TRUE(f0.T_WC && f1.T_WC);
  double min_m = 0, max_m = 0;
  cv::minMaxLoc(f0.depth, &min_m, &max_m, nullptr, nullptr, f0.depth > 0);
  EXPECT_GT(min_m, 0.1);
  EXPECT_LT(max_m, 10.0);

  const auto r = test::reprojectDepth(ds.camera(), f0.depth, *f0.T_WC, f1.depth, *f1.T_WC);
  std::printf("[ measure  ] replica-office0-sem frame 0 -> 1: median |dz| %.5f m over %zu pixels (overlap %.3f)\n",
              r.median_error_m, r.matched, r.overlap);
  EXPECT_GT(r.overlap, 0.5);
  EXPECT_LT(r.median_error_m, kRenderedReprojectionTolerance_m);
  // Without the relative pose the same check fails by far: the poses are what aligns them.
  const auto unaligned = test::reprojectDepth(ds.camera(), f0.depth, *f0.T_WC, f1.depth, *f0.T_WC);
  EXPECT_GT(unaligned.median_error_m, 10 * r.median_error_m);
}

TEST(ReplicaSem, Office0InstancesAndClasses) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "replica-office0-sem");
  const ReplicaSemDataset ds(dir);
  ASSERT_TRUE(ds.hasInstances());
  ASSERT_TRUE(ds.hasClassInfo());
  EXPECT_EQ(ds.classNames().size(), 101u);
  EXPECT_EQ(ds.className(1).value_or(""), "backpack");
  EXPECT_EQ(ds.instanceToClass().size(), 69u);
  EXPECT_EQ(ds.classOfInstance(4).value_or(-1), 20);  // id_to_label[4] = 20
  EXPECT_FALSE(ds.classOfInstance(0).has_value());    // void
  EXPECT_FALSE(ds.classOfInstance(100000).has_value());

  const cv::Mat ids = ds.loadInstances(0);
  ASSERT_EQ(ids.type(), CV_32SC1);
  EXPECT_EQ(ids.size(), cv::Size(1200, 680));
  std::set<int> seen;
  for (int v = 0; v < ids.rows; v += 4)
    for (int u = 0; u < ids.cols; u += 4) seen.insert(ids.at<int>(v, u));
  EXPECT_GT(seen.size(), 5u);
  int named = 0;
  for (int id : seen) {
    EXPECT_GE(id, 0);
    EXPECT_LT(std::size_t(id), ds.instanceToClass().size()) << "instance id outside id_to_label";
    if (const auto c = ds.classOfInstance(id)) named += ds.className(*c).has_value();
  }
  EXPECT_GT(named, 3);
}

TEST(ReplicaSem, TinyFolderWithoutSemanticInfo) {
  TempDir tmp("replica_sem");
  test::makeTinyReplicaSem(tmp.path());
  {
    const ReplicaSemDataset ds(tmp.path());
    EXPECT_EQ(ds.size(), 3u);
    EXPECT_EQ(ds.classOfInstance(1).value_or(-1), 9);
    EXPECT_EQ(ds.className(7).value_or(""), "chair");
    const cv::Mat ids = ds.loadInstances(1);
    EXPECT_EQ(ids.at<int>(0, 0), 2);
    EXPECT_EQ(ids.at<int>(0, 63), 0);
    EXPECT_NEAR(ds.load(0).depth.at<float>(5, 5), 2.0, 1e-6);
  }
  fs::remove(tmp / "info_semantic.json");
  const ReplicaSemDataset ds(tmp.path());
  EXPECT_FALSE(ds.hasClassInfo());
  EXPECT_FALSE(ds.classOfInstance(1).has_value());
}

}  // namespace
}  // namespace fa::dataset
