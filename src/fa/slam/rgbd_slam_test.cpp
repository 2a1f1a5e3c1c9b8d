// RGB-D SLAM with loop closure on a synthetic sequence that comes back on itself.
#include "fa/slam/rgbd_slam.hpp"

#include <memory>

#include <gtest/gtest.h>

#include "fa/dataset/dataset.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/eval/trajectory_eval.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::slam {
namespace {

using dataset::test::TempDir;

struct SlamRun {
  eval::TrajectoryErrors errors;
  std::size_t loops = 0, published = 0, lost = 0;
  double return_error_m = 0;  ///< the last frame (the first one again) against the first: the loop's drift
  bool published_matches_graph = true;
};

// Frames 0..n-1 of the sequence, then back n-1..0: the way back revisits the start.
SlamRun runThereAndBack(const dataset::Dataset& ds, std::size_t n, bool loop_closure, bool bundle_adjustment = true,
                        bool back = true) {
  LoopClosureConfig lc;
  lc.enabled = loop_closure;
  lc.min_separation = 20;
  BundleAdjustmentConfig ba;
  ba.enabled = bundle_adjustment;
  RgbdSlam slam(OdometryConfig{}, lc, ds.camera(), ba);
  eval::Trajectory gt;
  SlamRun run;
  RgbdFrame f;
  for (std::size_t k = 0; k < (back ? 2 * n : n); ++k) {
    const std::size_t i = k < n ? k : 2 * n - 1 - k;
    ds.load(i, f);
    const SlamResult r = slam.track(f.colour, f.depth);
    run.lost += !r.odometry.tracked;
    run.loops += r.loops.size();
    run.published += r.updated.size();
    // What is published is the graph's state.
    for (const auto& [id, T] : r.updated) run.published_matches_graph &= T.isApprox(slam.graph().pose(id), 1e-12);
    gt.T_WC.push_back(*ds.pose(i));
  }
  eval::Trajectory est;
  est.T_WC = slam.trajectory();
  run.errors = eval::evaluateTrajectory(est, gt);
  run.return_error_m = (est.T_WC.front().inverse() * est.T_WC.back()).translation().norm();
  return run;
}

// 35 frames of the demo building at 640x480, 30 fps (a handheld camera's rate), written once
// for the tests of this file.
const dataset::Dataset& handheldSequence() {
  static TempDir dir("slamseq");
  static const std::unique_ptr<dataset::Dataset> ds = [] {
    auto cfg = sim::test::smallScene(640, 480, 35, 5);
    cfg.fps = 30;
    sim::writeSyntheticDataset(cfg, dir / "scene", false);
    return dataset::openDataset(dir / "scene");
  }();
  return *ds;
}

TEST(RgbdSlam, LoopClosureOnTheWayBackReducesTheError) {
  const auto* ds = &handheldSequence();
  const SlamRun with = runThereAndBack(*ds, ds->size(), true), without = runThereAndBack(*ds, ds->size(), false);
  std::printf("there and back, %zu frames, path %.2f m: with %zu loop closures (%zu keyframe poses published) ATE %.4f m, "
              "return error %.4f m; without ATE %.4f m, return error %.4f m\n",
              2 * ds->size(), with.errors.path_length_m, with.loops, with.published, with.errors.ate_rmse_m, with.return_error_m,
              without.errors.ate_rmse_m, without.return_error_m);
  EXPECT_EQ(with.lost, 0u);
  EXPECT_GE(with.loops, 1u);
  EXPECT_GT(with.published, 0u);
  EXPECT_TRUE(with.published_matches_graph);
  EXPECT_EQ(without.loops, 0u);
  // The way back is tied to the way out: the error of coming back to the start (the drift
  // round the loop) shrinks, and the trajectory error with it. The way out's own drift
  // stays (odometry, 2.6 % of a path measured here, README).
  EXPECT_LT(with.return_error_m, 0.5 * without.return_error_m);
  EXPECT_LT(with.errors.ate_rmse_m, without.errors.ate_rmse_m);
  EXPECT_LT(with.errors.ate_rmse_m, 0.05 * with.errors.path_length_m);
}

// The local bundle adjustment (reprojection and depth residuals over the newest keyframes)
// against odometry alone, on the way out only (no loop to close).
TEST(RgbdSlam, LocalBundleAdjustmentReducesDrift) {
  const auto* ds = &handheldSequence();
  const SlamRun with = runThereAndBack(*ds, ds->size(), false, true, false);
  const SlamRun without = runThereAndBack(*ds, ds->size(), false, false, false);
  std::printf("way out, %zu frames, path %.2f m: ATE %.4f m with bundle adjustment (%zu keyframe updates), %.4f m without\n",
              ds->size(), with.errors.path_length_m, with.errors.ate_rmse_m, with.published, without.errors.ate_rmse_m);
  EXPECT_GT(with.published, 0u);
  EXPECT_TRUE(with.published_matches_graph);
  EXPECT_EQ(without.published, 0u);
  EXPECT_LT(with.errors.ate_rmse_m, without.errors.ate_rmse_m);
}

TEST(RgbdSlam, RejectsBadSettings) {
  const PinholeCamera cam = sim::simCamera(sim::test::smallScene(320, 240, 1));
  LoopClosureConfig bad;
  bad.min_inliers = 3;
  EXPECT_THROW(RgbdSlam(OdometryConfig{}, bad, cam), std::invalid_argument);
  bad = {};
  bad.verify_features = 10;
  EXPECT_THROW(RgbdSlam(OdometryConfig{}, bad, cam), std::invalid_argument);
  BundleAdjustmentConfig bad_ba;
  bad_ba.window = 1;
  EXPECT_THROW(RgbdSlam(OdometryConfig{}, LoopClosureConfig{}, cam, bad_ba), std::invalid_argument);
}

}  // namespace
}  // namespace fa::slam
