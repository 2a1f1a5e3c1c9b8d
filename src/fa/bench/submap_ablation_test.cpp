// The submap ablation harness on a short synthetic sequence: both maps are built from the
// same SLAM run, the submap rule splits one of them, and over a short path (little drift)
// both score near the reference built with the dataset's poses.
#include "fa/bench/submap_ablation.hpp"

#include <gtest/gtest.h>

#include "fa/dataset/test_util.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::pipeline {
namespace {

TEST(SubmapAblation, BuildsBothMapsFromOneSlamRunAndScoresThem) {
  dataset::test::TempDir dir("ablation");
  auto cfg = sim::test::smallScene(640, 480, 30, 200);
  cfg.fps = 30;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  submap::SubmapConfig sub;
  sub.min_frames = 5, sub.max_keyframes = 3;  // short sequence: split it
  SubmapAblationOptions opt;
  opt.progress = false;
  const auto r = runSubmapAblation(*ds, map::MapConfig{}, sub, SlamSettings{}, opt);
  std::printf("%s", r.toMarkdown().c_str());
  EXPECT_EQ(r.frames, 30u);
  EXPECT_EQ(r.tracked, 30u);
  EXPECT_GE(r.submaps, 2u);
  EXPECT_GT(r.points_submaps, 1000u);
  EXPECT_GT(r.points_monolithic, 1000u);
  // Half a metre of path drifts little: both maps score near the reference (measured 68.5 and
  // 73.7 against 73.7; overlapping submaps add slightly misplaced duplicates).
  EXPECT_GT(r.ground_truth_poses.fmIoU, 50.0);
  EXPECT_GT(r.monolithic.fmIoU, r.ground_truth_poses.fmIoU - 10);
  EXPECT_GT(r.with_submaps.fmIoU, r.ground_truth_poses.fmIoU - 15);
  EXPECT_LT(r.slam.ate_rmse_m, 0.05 * r.slam.path_length_m);
  const auto j = r.toJson();
  EXPECT_EQ(j["submaps"], r.submaps);
  EXPECT_TRUE(j.contains("submaps_result") && j.contains("monolithic_result"));
}

TEST(SubmapAblation, NeedsGroundTruthInstances) {
  dataset::test::TempDir dir("ablation_replica");
  dataset::test::makeTinyReplica(dir / "r");
  const auto ds = dataset::openDataset(dir / "r");
  EXPECT_THROW(runSubmapAblation(*ds, map::MapConfig{}, submap::SubmapConfig{}),
               std::exception);
}

}  // namespace
}  // namespace fa::pipeline
