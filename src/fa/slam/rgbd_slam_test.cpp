// RGB-D SLAM with loop closure on a synthetic sequence that comes back on itself.
#include "fa/slam/rgbd_slam.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <memory>

#include <gtest/gtest.h>

#include "fa/dataset/dataset.hpp"
#include "fa/dataset/synthetic.hpp"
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
  lc.cooldown = 0;  // every keyframe of the way back may close: the last ones see the start again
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

// The way out with the sequence's IMU (gyroscope factors, dead reckoning through a loss)
// or without, with frames blanked to a uniform grey (no features, no depth fallback:
// tracking is lost), and
// with relocalisation after a loss or without.
struct BlankRun {
  eval::TrajectoryErrors errors;
  std::size_t lost = 0, factors = 0, relocalised = 0, full_factors = 0;
  std::vector<Transform> T_WC;  ///< the final trajectory
  bool inertial = false;
  Vec3 g_W = Vec3::Zero();
};
BlankRun runWithBlankedFrames(const dataset::SyntheticDataset& ds, bool imu, std::size_t blank_from, std::size_t blank_to,
                              bool relocalise, const ImuConfig& imu_cfg = {}, std::pair<double, double> imu_dropout = {0, 0}) {
  LoopClosureConfig lc;
  if (!relocalise) lc.relocalise_keyframes = 0;
  // The blank frames keep their depth, which the depth fallback would track: these tests are
  // about what happens through a loss of tracking, so it is off.
  OdometryConfig odo;
  odo.depth_fallback = false;
  RgbdSlam slam(odo, lc, ds.camera(), {}, imu_cfg);
  slam.setImuExtrinsics(ds.T_SC());
  eval::Trajectory gt;
  RgbdFrame f;
  std::size_t next = 0;
  BlankRun run;
  for (std::size_t i = 0; i < ds.size(); ++i) {
    ds.load(i, f);
    if (i >= blank_from && i < blank_to) f.colour.setTo(cv::Scalar(128, 128, 128));
    const double t = ds.timestamp(i);
    if (imu)
      for (; next < ds.imu().size() && ds.imu()[next].timestamp <= t; ++next)
        if (!(ds.imu()[next].timestamp > imu_dropout.first && ds.imu()[next].timestamp < imu_dropout.second)) slam.addImu(ds.imu()[next]);
    const SlamResult r = imu ? slam.track(f.colour, f.depth, t) : slam.track(f.colour, f.depth);
    run.lost += !r.odometry.tracked;
    gt.T_WC.push_back(*ds.pose(i));
  }
  run.factors = slam.gyroFactors();
  run.full_factors = slam.imuFactors();
  run.relocalised = slam.relocalisations();
  run.inertial = slam.inertialInitialised();
  run.g_W = slam.gravityW();
  eval::Trajectory est;
  est.T_WC = run.T_WC = slam.trajectory();
  run.errors = eval::evaluateTrajectory(est, gt);
  return run;
}

// The gyroscope: its factors keep the way out at least as accurate, and through a loss of a
// fifth of a second its dead reckoning keeps the rotation (relocalisation off), so the
// trajectory after the loss stays nearer the truth.
TEST(RgbdSlam, GyroscopeFactorsAndDeadReckoningThroughALoss) {
  const auto& ds = dynamic_cast<const dataset::SyntheticDataset&>(handheldSequence());
  ASSERT_FALSE(ds.imu().empty());
  const auto with = runWithBlankedFrames(ds, true, 0, 0, false);
  EXPECT_EQ(with.lost, 0u);
  EXPECT_GT(with.factors, 10u);
  const auto without = runWithBlankedFrames(ds, false, 0, 0, false);
  EXPECT_EQ(without.factors, 0u);
  const auto lost_with = runWithBlankedFrames(ds, true, 15, 21, false);
  const auto lost_without = runWithBlankedFrames(ds, false, 15, 21, false);
  // The blank frames are reported lost, and the first frame after them too (its keyframe, a
  // blank one, has no features to match).
  for (const auto* r : {&lost_with, &lost_without}) {
    EXPECT_GE(r->lost, 6u);
    EXPECT_LE(r->lost, 7u);
    EXPECT_EQ(r->relocalised, 0u);
  }
  std::printf("way out, %zu frames, path %.2f m: ATE with the gyroscope %.4f m, without %.4f m; with 6 blank frames %.4f m, "
              "without the gyroscope %.4f m\n",
              ds.size(), with.errors.path_length_m, with.errors.ate_rmse_m, without.errors.ate_rmse_m, lost_with.errors.ate_rmse_m,
              lost_without.errors.ate_rmse_m);
  EXPECT_LT(with.errors.ate_rmse_m, 1.1 * without.errors.ate_rmse_m);
  EXPECT_LT(lost_with.errors.ate_rmse_m, 0.7 * lost_without.errors.ate_rmse_m);
  EXPECT_LT(lost_with.errors.ate_rmse_m, 0.05 * with.errors.path_length_m);
}

// The accelerometer: after the inertial initialisation (here on the first 8 keyframes, a
// quarter of a second), full factors in the window, and a loss dead-reckoned by the IMU (its
// translation, not only its rotation); against the gyroscope only. The SLAM's gravity is the
// simulator's in its world (the first camera frame).
TEST(RgbdSlam, AccelerometerDeadReckonsALoss) {
  const auto& ds = dynamic_cast<const dataset::SyntheticDataset&>(handheldSequence());
  ImuConfig full;
  full.init_keyframes = 8, full.init_time = 0.2;
  ImuConfig gyro = full;
  gyro.accelerometer = false;
  const std::size_t from = 14, to = 24;  // 10 blank frames, a third of a second
  const auto a = runWithBlankedFrames(ds, true, from, to, false, full), g = runWithBlankedFrames(ds, true, from, to, false, gyro);
  ASSERT_TRUE(a.inertial);
  EXPECT_FALSE(g.inertial);
  EXPECT_GT(a.full_factors, 5u);
  EXPECT_EQ(g.full_factors, 0u);
  const Vec3 g_true = ds.pose(0)->linear().transpose() * Vec3(0, 0, -1);
  const double g_err_deg = std::acos(std::clamp(a.g_W.normalized().dot(g_true), -1.0, 1.0)) * 180 / M_PI;
  // The error of the motion across the loss: the frame before it to the first after it.
  auto across = [&](const BlankRun& r) {
    const Transform est = r.T_WC[from - 1].inverse() * r.T_WC[to];
    const Transform truth = ds.pose(from - 1)->inverse() * *ds.pose(to);
    return (est.translation() - truth.translation()).norm();
  };
  std::printf("10 blank frames: motion across the loss wrong by %.4f m with the accelerometer, %.4f m with the gyroscope only; "
              "ATE %.4f m and %.4f m; gravity %.2f deg from the truth (%zu full factors)\n",
              across(a), across(g), a.errors.ate_rmse_m, g.errors.ate_rmse_m, g_err_deg, a.full_factors);
  EXPECT_LT(g_err_deg, 2.0);
  EXPECT_LT(across(a), 0.5 * across(g));
  EXPECT_LT(a.errors.ate_rmse_m, g.errors.ate_rmse_m);
}

// Relocalisation: after the blank frames, the first keyframe with features is matched to a
// keyframe before the loss; the edge across the loss brings the trajectory back near the
// run without any loss, with or without the gyroscope.
TEST(RgbdSlam, RelocalisesAfterALoss) {
  const auto& ds = dynamic_cast<const dataset::SyntheticDataset&>(handheldSequence());
  const auto clean = runWithBlankedFrames(ds, false, 0, 0, true);
  for (bool imu : {false, true}) {
    const auto off = runWithBlankedFrames(ds, imu, 15, 21, false), on = runWithBlankedFrames(ds, imu, 15, 21, true);
    std::printf("6 blank frames, %s the gyroscope: ATE %.4f m relocalised (%zu), %.4f m not; %.4f m without the loss\n",
                imu ? "with" : "without", on.errors.ate_rmse_m, on.relocalised, off.errors.ate_rmse_m, clean.errors.ate_rmse_m);
    EXPECT_GE(on.relocalised, 1u);
    EXPECT_LT(on.errors.ate_rmse_m, off.errors.ate_rmse_m);
    EXPECT_LT(on.errors.ate_rmse_m, 1.5 * clean.errors.ate_rmse_m);
  }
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
  // (0.51 of it measured on 2026-12-18; with the default cooldown the last five keyframes,
  // back at the start, never tried to close: 0.76.)
  EXPECT_LT(with.return_error_m, 0.7 * without.return_error_m);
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
  ImuConfig bad_imu;
  bad_imu.gyr_noise = 0;
  EXPECT_THROW(RgbdSlam(OdometryConfig{}, LoopClosureConfig{}, cam, {}, bad_imu), std::invalid_argument);
  RgbdSlam ok(OdometryConfig{}, LoopClosureConfig{}, cam);
  ok.addImu({1.0, Vec3::Zero(), Vec3::Zero()});
  EXPECT_THROW(ok.addImu({0.5, Vec3::Zero(), Vec3::Zero()}), std::invalid_argument) << "samples out of time order";
  bad_imu = ImuConfig{};
  bad_imu.min_sigma_p = 0;  // a singular covariance for short links
  EXPECT_THROW(RgbdSlam(OdometryConfig{}, LoopClosureConfig{}, cam, {}, bad_imu), std::invalid_argument);
  // Frame times must increase (a link of no time divides by it).
  const cv::Mat colour(cam.height, cam.width, CV_8UC3, cv::Scalar(128, 128, 128));
  const cv::Mat depth(cam.height, cam.width, CV_32FC1, cv::Scalar(2.0f));
  ok.track(colour, depth, 1.0);
  EXPECT_THROW(ok.track(colour, depth, 1.0), std::invalid_argument);
  EXPECT_NO_THROW(ok.track(colour, depth, 1.1));
}

// An IMU dropout of 0.3 s (the samples of frames 14-24 missing): no IMU link or prediction
// bridges it (imu.max_gap), and the run stays as accurate as without the IMU there.
TEST(RgbdSlam, AnImuDropoutIsNotBridged) {
  const auto& ds = dynamic_cast<const dataset::SyntheticDataset&>(handheldSequence());
  ImuConfig full;
  full.init_keyframes = 8, full.init_time = 0.2;
  const auto all = runWithBlankedFrames(ds, true, 0, 0, false, full);
  const auto gap = runWithBlankedFrames(ds, true, 0, 0, false, full, {ds.timestamp(14), ds.timestamp(24)});
  std::printf("IMU dropout: %zu + %zu factors (gyroscope + full) against %zu + %zu; ATE %.4f m against %.4f m\n", gap.factors,
              gap.full_factors, all.factors, all.full_factors, gap.errors.ate_rmse_m, all.errors.ate_rmse_m);
  EXPECT_LT(gap.factors + gap.full_factors, all.factors + all.full_factors);
  EXPECT_GT(gap.full_factors, 0u) << "after the dropout the factors resume";
  EXPECT_LT(gap.errors.ate_rmse_m, 0.05 * all.errors.path_length_m);
}

}  // namespace
}  // namespace fa::slam

namespace fa::slam {
namespace {

// The real check of the depth fallback (issue 16's frontend target): TUM RGB-D fr3/cabinet
// keyframes, 58 real Kinect frames 0.67 s apart (median 15 cm and 7 degrees, up to 17
// degrees), a weakly textured cabinet and no IMU. The features alone lose 31 frames and reach
// 67 cm ATE; with the fallback at most 3 frames may be lost and the ATE must stay within 5 cm.
TEST(RgbdSlam, TumCabinetKeyframesWithTheDepthFallback) {
  const std::filesystem::path dir = std::filesystem::path(FA_SHARED_DATA_DIR) / "tum-fr3-cabinet-keyframes";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << dir << " is absent";
  const auto ds = dataset::openDataset(dir);
  RgbdSlam slam(OdometryConfig{}, LoopClosureConfig{}, ds->camera());
  eval::Trajectory gt;
  std::size_t lost = 0, by_depth = 0;
  RgbdFrame f;
  for (std::size_t i = 0; i < ds->size(); ++i) {
    ds->load(i, f);
    const SlamResult r = slam.track(f.colour, f.depth);
    lost += !r.odometry.tracked;
    by_depth += r.odometry.depth_tracked;
    gt.T_WC.push_back(*ds->pose(i));
  }
  eval::Trajectory est;
  est.T_WC = slam.trajectory();
  const auto e = eval::evaluateTrajectory(est, gt);
  std::printf("TUM cabinet: %zu frames, %zu lost, %zu by depth, path %.2f m, ATE %.4f m\n", ds->size(), lost, by_depth, e.path_length_m,
              e.ate_rmse_m);
  EXPECT_EQ(ds->size(), 58u);
  EXPECT_LE(lost, 3u);
  EXPECT_GT(by_depth, 0u);
  EXPECT_LE(e.ate_rmse_m, 0.05);
}

}  // namespace
}  // namespace fa::slam
