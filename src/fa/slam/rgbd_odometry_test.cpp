// The RGB-D odometry frontend on synthetic and real frames, and its loss detection.
#include "fa/slam/rgbd_odometry.hpp"

#include <filesystem>

#include <gtest/gtest.h>

#include "fa/dataset/dataset.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/eval/trajectory_eval.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::slam {
namespace {

using dataset::test::TempDir;

// Tracks frames [0, n) of a dataset; the estimate against its poses.
eval::TrajectoryErrors trackAndEvaluate(const dataset::Dataset& ds, std::size_t n, std::size_t& lost) {
  RgbdOdometry odo(OdometryConfig{}, ds.camera());
  eval::Trajectory est, gt;
  RgbdFrame f;
  lost = 0;
  for (std::size_t i = 0; i < n; ++i) {
    ds.load(i, f);
    const auto r = odo.track(f.colour, f.depth);
    lost += !r.tracked;
    est.T_WC.push_back(r.T_WC);
    gt.T_WC.push_back(*ds.pose(i));
  }
  return eval::evaluateTrajectory(est, gt);
}

TEST(RgbdOdometry, TracksASyntheticSequenceWithBoundedError) {
  TempDir dir("odo");
  auto cfg = sim::test::smallScene(640, 480, 60, 5);
  cfg.fps = 30;  // a handheld camera's rate (the default 10 Hz moves too far per frame for this frontend)
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  std::size_t lost = 0;
  const auto e = trackAndEvaluate(*ds, ds->size(), lost);
  std::printf("synthetic: %zu frames, path %.2f m, ATE %.4f m, RPE %.4f m, %zu lost\n", ds->size(), e.path_length_m, e.ate_rmse_m,
              e.rpe_trans_m, lost);
  EXPECT_EQ(lost, 0u);
  EXPECT_GT(e.path_length_m, 0.5);
  // Odometry alone drifts; measured 2.6 % of the path here (README). The bound leaves room.
  EXPECT_LT(e.ate_rmse_m, 0.05 * e.path_length_m);
}

TEST(RgbdOdometry, AGyroscopeRefusesAPnpPoseThatRotatesAwayFromIt) {
  // slam.pnp_max_gyro_deviation: with the true rotation between frames as the gyroscope's,
  // every frame tracks; told a rotation 20 degrees off, the (right) PnP pose disagrees with it
  // and the frame is refused (lost, the gyroscope's prediction kept). Off, the same frame tracks.
  TempDir dir("odo-gyro");
  auto cfg = sim::test::smallScene(640, 480, 12, 5);
  cfg.fps = 30;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  const std::size_t n = 10, bad = 7;
  const Mat3 tilt = Eigen::AngleAxisd(20 * M_PI / 180, Vec3::UnitX()).toRotationMatrix();
  auto run = [&](double max_deviation, bool& refused_bad, bool& tracked_bad, std::size_t& lost_before) {
    OdometryConfig oc;
    oc.pnp_max_gyro_deviation = max_deviation;
    RgbdOdometry odo(oc, ds->camera());
    RgbdFrame f;
    lost_before = 0;
    for (std::size_t i = 0; i <= bad; ++i) {
      ds->load(i, f);
      Mat3 R = Mat3::Identity();
      if (i > 0) R = ds->pose(i - 1)->linear().transpose() * ds->pose(i)->linear();
      if (i == bad) R = R * tilt;
      const auto r = odo.track(f.colour, f.depth, &R);
      if (i < bad) lost_before += !r.tracked + r.gyro_refused;
      else refused_bad = r.gyro_refused, tracked_bad = r.tracked;
    }
    EXPECT_EQ(odo.gyroRefused(), refused_bad ? 1u : 0u);
  };
  static_assert(n > bad);
  bool refused = false, tracked = true;
  std::size_t lost_before = 0;
  run(5.0, refused, tracked, lost_before);
  EXPECT_EQ(lost_before, 0u) << "the true rotations: every frame tracks";
  EXPECT_TRUE(refused);
  EXPECT_FALSE(tracked);
  run(0.0, refused, tracked, lost_before);
  EXPECT_EQ(lost_before, 0u);
  EXPECT_FALSE(refused);
  EXPECT_TRUE(tracked) << "off: the PnP pose is kept";
}

TEST(RgbdOdometry, TracksRealKinectFrames) {
  const std::filesystem::path dir = std::filesystem::path(FA_SHARED_DATA_DIR) / "7scenes-redkitchen";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << dir << " is absent";
  const auto ds = dataset::openDataset(dir);
  std::size_t lost = 0;
  const auto e = trackAndEvaluate(*ds, 200, lost);
  std::printf("7-Scenes redkitchen: 200 frames, path %.2f m, ATE %.4f m, %zu lost\n", e.path_length_m, e.ate_rmse_m, lost);
  EXPECT_EQ(lost, 0u);
  EXPECT_LT(e.ate_rmse_m, 0.05);
}

TEST(RgbdOdometry, ReportsLossOnATexturelessFrameAndResumes) {
  TempDir dir("odolost");
  auto cfg = sim::test::smallScene(320, 240, 4, 5);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  OdometryConfig features_only;
  features_only.depth_fallback = false;  // the loss semantics of the features alone
  RgbdOdometry odo(features_only, ds->camera());
  const RgbdFrame a = ds->load(0), b = ds->load(1), c = ds->load(2);
  EXPECT_TRUE(odo.track(a.colour, a.depth).keyframe);
  EXPECT_TRUE(odo.track(b.colour, b.depth).tracked);
  const cv::Mat wall(a.colour.size(), CV_8UC3, cv::Scalar(128, 128, 128));  // a textureless wall
  const auto lost = odo.track(wall, a.depth);
  EXPECT_FALSE(lost.tracked);
  EXPECT_TRUE(lost.keyframe);
  EXPECT_LT(lost.inliers, OdometryConfig{}.min_inliers);
  // The next textured frame has nothing to match in the blank keyframe: lost again, then it
  // becomes the keyframe and the one after tracks.
  odo.track(c.colour, c.depth);
  EXPECT_TRUE(odo.track(c.colour, c.depth).tracked);
  OdometryConfig bad;
  bad.min_inliers = 3;
  EXPECT_THROW(RgbdOdometry(bad, ds->camera()), std::invalid_argument);
  bad = {};
  bad.trust_inliers = bad.min_inliers - 1;
  EXPECT_THROW(RgbdOdometry(bad, ds->camera()), std::invalid_argument);
  bad = {};
  bad.icp_min_overlap = 1.5;
  EXPECT_THROW(RgbdOdometry(bad, ds->camera()), std::invalid_argument);
}

// The depth fallback: a sequence whose colour carries no texture at all (a blank grey image,
// the real geometry's depth). The features alone lose every frame; the fallback tracks them
// all by registering the depth, with a bounded drift, and says so per frame.
TEST(RgbdOdometry, TheDepthFallbackTracksATexturelessSequence) {
  TempDir dir("ododepth");
  auto cfg = sim::test::smallScene(320, 240, 20, 5);  // 10 fps: about 6 cm and 2 degrees per frame
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  for (const bool fallback : {false, true}) {
    OdometryConfig c;
    c.depth_fallback = fallback;
    RgbdOdometry odo(c, ds->camera());
    eval::Trajectory est, gt;
    std::size_t lost = 0, by_depth = 0;
    RgbdFrame f;
    for (std::size_t i = 0; i < ds->size(); ++i) {
      ds->load(i, f);
      const cv::Mat blank(f.colour.size(), CV_8UC3, cv::Scalar(128, 128, 128));
      const auto r = odo.track(blank, f.depth);
      lost += !r.tracked;
      by_depth += r.depth_tracked;
      if (r.depth_tracked) {
        EXPECT_GE(r.overlap, c.icp_min_overlap);
      }
      est.T_WC.push_back(r.T_WC);
      gt.T_WC.push_back(ds->pose(0)->inverse() * *ds->pose(i));
    }
    std::printf("textureless, depth fallback %s: %zu lost, %zu by depth\n", fallback ? "on" : "off", lost, by_depth);
    if (!fallback) {
      EXPECT_EQ(lost, ds->size() - 1);  // every frame after the first
      EXPECT_EQ(by_depth, 0u);
    } else {
      const auto e = eval::evaluateTrajectory(est, gt);
      std::printf("  path %.2f m, ATE %.4f m\n", e.path_length_m, e.ate_rmse_m);
      EXPECT_EQ(lost, 0u);
      EXPECT_EQ(by_depth, ds->size() - 1);
      // Depth alone drifts more than the features (the photometric term has nothing to use
      // here): measured 7.1 % of the path (7.8 cm over 1.09 m) at 320x240.
      EXPECT_LT(e.ate_rmse_m, 0.1 * e.path_length_m);
    }
  }
}

}  // namespace
}  // namespace fa::slam

namespace fa::slam {
namespace {

// Fast motion: frames skipped so that the camera jumps (the look-around sweep turns it by
// tens of degrees between the two frames). The frontend must either track the jump with a
// correct pose or report the frame lost; a wrong pose must never pass as tracked.
TEST(RgbdOdometry, AFastJumpIsTrackedCorrectlyOrReportedLost) {
  TempDir dir("odojump");
  auto cfg = sim::test::smallScene(640, 480, 41, 5);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);  // 10 fps: 6 cm and up to 2 degrees per frame
  const auto ds = dataset::openDataset(dir / "scene");
  std::size_t tracked = 0, lost = 0;
  for (std::size_t jump : {1u, 2u, 3u, 20u, 40u}) {
    RgbdOdometry odo(OdometryConfig{}, ds->camera());
    const RgbdFrame a = ds->load(0), b = ds->load(jump);
    odo.track(a.colour, a.depth);
    const auto r = odo.track(b.colour, b.depth);
    const Transform truth = ds->pose(0)->inverse() * *ds->pose(jump);  // W of the odometry = the first camera
    const double err_t = (r.T_WC.translation() - truth.translation()).norm();
    const double err_r = Eigen::AngleAxisd(Eigen::Matrix3d(r.T_WC.linear().transpose() * truth.linear())).angle() * 180 / M_PI;
    const double moved = truth.translation().norm();
    std::printf("jump of %zu frames (%.2f m, %.1f deg): %s, error %.3f m %.2f deg, %d inliers\n", jump, moved,
                Eigen::AngleAxisd(Eigen::Matrix3d(truth.linear())).angle() * 180 / M_PI, r.tracked ? "tracked" : "lost", err_t,
                err_r, r.inliers);
    if (r.tracked) {
      ++tracked;
      EXPECT_LT(err_t, 0.05 + 0.05 * moved) << jump;
      EXPECT_LT(err_r, 2.0) << jump;
    } else {
      ++lost;
      EXPECT_TRUE(r.keyframe);  // a lost frame restarts tracking from a new keyframe
    }
  }
  EXPECT_GT(tracked, 0u);  // short jumps track
  EXPECT_GT(lost, 0u);     // the longest jumps see another part of the building
}

}  // namespace
}  // namespace fa::slam
