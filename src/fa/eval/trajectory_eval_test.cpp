// ATE / RPE against answers known in closed form, timestamp matching, and the file readers.
#include "fa/eval/trajectory_eval.hpp"

#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/dataset/trajectory_io.hpp"

namespace fa::eval {
namespace {

using dataset::test::TempDir;

// N poses on a circle of radius 2 m in the xy-plane, looking outwards, 0.1 s apart.
Trajectory circle(int n) {
  Trajectory t;
  for (int i = 0; i < n; ++i) {
    const double a = 2 * M_PI * i / n;
    Transform T = Transform::Identity();
    T.linear() = Eigen::AngleAxisd(a, Vec3::UnitZ()).toRotationMatrix() * Eigen::AngleAxisd(-M_PI / 2, Vec3::UnitX()).toRotationMatrix();
    T.translation() = Vec3(2 * std::cos(a), 2 * std::sin(a), 1.5);
    t.T_WC.push_back(T);
    t.timestamps.push_back(0.1 * i);
  }
  return t;
}

Transform someRigidMotion() {
  Transform A = Transform::Identity();
  A.linear() = Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  A.translation() = Vec3(3, -1, 0.5);
  return A;
}

TEST(TrajectoryEval, ARigidlyMovedTrajectoryHasNoError) {
  const Trajectory gt = circle(100);
  Trajectory est = gt;
  for (auto& T : est.T_WC) T = someRigidMotion() * T;  // another world frame
  const auto r = evaluateTrajectory(est, gt);
  EXPECT_EQ(r.matched, 100u);
  EXPECT_LT(r.ate_rmse_m, 1e-9);
  EXPECT_LT(r.ate_sim3_rmse_m, 1e-9);
  EXPECT_NEAR(r.sim3_scale, 1.0, 1e-9);
  EXPECT_LT(r.rpe_trans_m, 1e-9);
  EXPECT_LT(r.rpe_rot_deg, 1e-6);
  EXPECT_NEAR(r.path_length_m, 99 * 2 * 2 * std::sin(M_PI / 100), 1e-9);  // 99 chords of the circle
  EXPECT_TRUE(r.T_gt_est.isApprox(someRigidMotion().inverse(), 1e-9));
}

// The span error ignores the world frame and sees a displacement inside the span only: pose
// 30 moved 5 cm along its camera's x (in the estimate's own frame) shows in spans ending there.
TEST(TrajectoryEval, SpanErrorIsTheMotionErrorOfTheStretch) {
  const Trajectory gt = circle(100);
  Trajectory est = gt;
  for (auto& T : est.T_WC) T = someRigidMotion() * T;
  est.T_WC[30] = est.T_WC[30] * makeTransform(Mat3::Identity(), Vec3(0.05, 0, 0));
  EXPECT_LT(spanError(est, gt, 10, 20), 1e-9);
  EXPECT_NEAR(spanError(est, gt, 10, 30), 0.05, 1e-9);
  EXPECT_LT(spanError(est, gt, 31, 90), 1e-9);
  EXPECT_THROW(spanError(est, gt, 10, 100), std::invalid_argument) << "no pose 100";
}

TEST(TrajectoryEval, AlternatingOffsetsGiveTheirSizeAsAteAndTwiceItAsRpe) {
  // Offsets of +-e along z alternate: their mean and their covariance with the (even, evenly
  // spaced) circle positions vanish, so the best alignment is the identity and ATE = e; the
  // relative motions differ by 2e.
  const double e = 0.03;
  const Trajectory gt = circle(64);
  Trajectory est = gt;
  for (std::size_t i = 0; i < est.T_WC.size(); ++i) est.T_WC[i].translation().z() += (i % 2 ? -e : e);
  const auto r = evaluateTrajectory(est, gt);
  EXPECT_NEAR(r.ate_rmse_m, e, 1e-9);
  EXPECT_NEAR(r.ate_max_m, e, 1e-9);
  EXPECT_NEAR(r.rpe_trans_m, 2 * e, 1e-9);
  EXPECT_NEAR(r.rpe_rot_deg, 0, 1e-9);
}

TEST(TrajectoryEval, ScaleIsRemovedOnlyBySim3) {
  const Trajectory gt = circle(50);
  Trajectory est = gt;
  for (auto& T : est.T_WC) {
    T.translation() *= 0.5;  // a monocular-like estimate at half scale
    T = someRigidMotion() * T;
  }
  const auto r = evaluateTrajectory(est, gt);
  EXPECT_GT(r.ate_rmse_m, 0.5);
  EXPECT_LT(r.ate_sim3_rmse_m, 1e-9);
  EXPECT_NEAR(r.sim3_scale, 2.0, 1e-9);
}

TEST(TrajectoryEval, MatchesByTimestampWithinTheTolerance) {
  const Trajectory gt = circle(100);
  Trajectory est;
  for (std::size_t i = 0; i < gt.T_WC.size(); i += 2) {  // every other pose, 5 ms late
    est.T_WC.push_back(gt.T_WC[i]);
    est.timestamps.push_back(gt.timestamps[i] + 0.005);
  }
  EXPECT_EQ(evaluateTrajectory(est, gt).matched, 50u);
  EXPECT_LT(evaluateTrajectory(est, gt).ate_rmse_m, 1e-9);
  TrajectoryEvalConfig strict;
  strict.max_dt = 0.001;
  EXPECT_THROW(evaluateTrajectory(est, gt, strict), std::invalid_argument);  // nothing matches
}

TEST(TrajectoryEval, RefusesWhatItCannotMeasure) {
  const Trajectory gt = circle(20);
  Trajectory untimed = gt;
  untimed.timestamps.clear();
  untimed.T_WC.pop_back();  // by index, the counts must agree
  EXPECT_THROW(evaluateTrajectory(untimed, gt), std::invalid_argument);
  TrajectoryEvalConfig long_delta;
  long_delta.rpe_delta = 20;  // no pair that far apart
  EXPECT_THROW(evaluateTrajectory(gt, gt, long_delta), std::invalid_argument);
  Trajectory still = gt;
  for (auto& T : still.T_WC) T = gt.T_WC[0];  // a tracker stuck at one pose
  EXPECT_THROW(evaluateTrajectory(still, gt), std::invalid_argument);
}

TEST(TrajectoryEval, TimestampMatchingTakesTheNearestUnusedPose) {
  Trajectory gt = circle(10), est;
  // Two estimates near ground-truth pose 3 (0.3 s): the second takes the next nearest one
  // within the tolerance instead of being dropped.
  est.T_WC = {gt.T_WC[3], gt.T_WC[3], gt.T_WC[5], gt.T_WC[6], gt.T_WC[7]};
  est.timestamps = {0.300, 0.301, 0.5, 0.6, 0.7};
  TrajectoryEvalConfig cfg;
  cfg.max_dt = 0.15;
  EXPECT_EQ(evaluateTrajectory(est, gt, cfg).matched, 5u);
}

TEST(TrajectoryEval, ReadsBothFileFormatsAndRejectsOthers) {
  TempDir dir("traj");
  const Trajectory gt = circle(20);
  std::vector<dataset::StampedPose> tum;
  for (std::size_t i = 0; i < gt.T_WC.size(); ++i) tum.push_back({gt.timestamps[i], gt.T_WC[i]});
  dataset::writeTumTrajectory(dir / "gt.txt", tum);
  dataset::writeReplicaTrajectory(dir / "traj.txt", gt.T_WC);
  const auto a = readTrajectory(dir / "gt.txt"), b = readTrajectory(dir / "traj.txt");
  EXPECT_EQ(a.timestamps.size(), 20u);
  EXPECT_TRUE(b.timestamps.empty());  // matched by index
  EXPECT_LT(evaluateTrajectory(b, a).ate_rmse_m, 1e-9);
  dataset::test::writeText(dir / "bad.txt", "1 2 3 4 5 6 7\n");
  try {
    readTrajectory(dir / "bad.txt");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.txt"), std::string::npos);
  }
  EXPECT_THROW(readTrajectory(dir / "missing.txt"), InputError);
}

TEST(FaEvalTraj, WritesTheJsonKeys) {
  TempDir dir("evaltraj");
  const Trajectory gt = circle(30);
  dataset::writeReplicaTrajectory(dir / "gt.txt", gt.T_WC);
  dataset::writeReplicaTrajectory(dir / "est.txt", gt.T_WC);
  const auto r = dataset::test::runFa("eval-traj " + dataset::test::quoted(dir / "est.txt") + " " +
                                      dataset::test::quoted(dir / "gt.txt") + " --json " + dataset::test::quoted(dir / "e.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(dir / "e.json");
  const auto j = nlohmann::json::parse(in);
  for (const char* k : {"ate_rmse_m", "ate_sim3_rmse_m", "rpe_trans_m", "path_length_m"}) EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_LT(j["ate_rmse_m"].get<double>(), 1e-9);
  const auto bad = dataset::test::runFa("eval-traj " + dataset::test::quoted(dir / "nope.txt") + " " + dataset::test::quoted(dir / "gt.txt"));
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("nope.txt"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace fa::eval
