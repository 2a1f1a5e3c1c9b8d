// Gyroscope preintegration against closed forms, finite differences and the simulator's
// trajectory; and the gyroscope factors in the SLAM's bundle adjustment.
#include "fa/slam/imu_preintegration.hpp"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "fa/sim/imu.hpp"
#include "fa/sim/test_scene.hpp"

namespace fa::slam {
namespace {

double angle(const Mat3& R) { return Eigen::AngleAxisd(R).angle(); }

std::vector<ImuSample> constantRate(const Vec3& w, double t0, double t1, double rate) {
  std::vector<ImuSample> s;
  for (double t = t0; t <= t1 + 1e-12; t += 1 / rate) s.push_back({t, Vec3::Zero(), w});
  return s;
}

TEST(GyroPreintegration, ConstantRateIsTheExponential) {
  const Vec3 w(0.3, -0.2, 0.9), b(0.01, 0.02, -0.03);
  const auto s = constantRate(w, 0.0, 2.0, 200);
  // The interval starts and ends between samples: clipped intervals still sum to 0.77 s.
  const auto p = preintegrateGyro(s, 0.1234, 0.8934, b);
  EXPECT_NEAR(p.dt(), 0.77, 1e-12);
  EXPECT_LT(angle(p.dR.transpose() * expSO3((w - b) * 0.77)), 1e-9);
  EXPECT_GT(p.samples, 150);
  EXPECT_EQ(preintegrateGyro({}, 0, 1, b).samples, 0);
  EXPECT_TRUE(preintegrateGyro(s, 1, 1, b).dR.isIdentity());
}

// The first-order bias correction against integrating again with the new bias: the error
// is second order in the bias change.
TEST(GyroPreintegration, BiasJacobianMatchesReintegration) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::vector<ImuSample> s;
  for (int k = 0; k < 100; ++k) s.push_back({k / 200.0, Vec3::Zero(), Vec3(n(rng), n(rng), n(rng)) * 0.8});
  const Vec3 b0(0.002, -0.001, 0.003);
  const auto p = preintegrateGyro(s, 0.0, 0.495, b0);
  for (double scale : {1e-2, 1e-3}) {
    const Vec3 db = Vec3(0.7, -0.4, 0.5) * scale;
    const auto again = preintegrateGyro(s, 0.0, 0.495, b0 + db);
    const double err = angle(p.corrected(b0 + db).transpose() * again.dR);
    const double uncorrected = angle(p.dR.transpose() * again.dR);
    std::printf("bias change %.0e: corrected error %.2e rad, uncorrected %.2e rad\n", scale, err, uncorrected);
    EXPECT_LT(err, 0.02 * uncorrected);
  }
}

// The simulator's exact gyroscope over 0.1 s (one frame at 10 fps) rotates its IMU frame
// as the trajectory does.
TEST(GyroPreintegration, FollowsTheSimulatedTrajectory) {
  sim::test::SimSequence seq(64, 48);
  const auto samples = sim::simulateImu(*seq.traj, seq.cfg, 0.0, 20.0, false, 1);
  double worst = 0;
  for (double t = 1.0; t < 19.0; t += 1.7) {
    const auto p = preintegrateGyro(samples, t, t + 0.1, Vec3::Zero());
    const Mat3 truth = seq.traj->state(t).T_WS.linear().transpose() * seq.traj->state(t + 0.1).T_WS.linear();
    worst = std::max(worst, angle(p.dR.transpose() * truth));
    EXPECT_GT(angle(truth), 0.0);
  }
  std::printf("worst rotation error over 0.1 s: %.2e rad\n", worst);
  EXPECT_LT(worst, 2e-4);  // below imu.min_sigma
}

// The model of the SLAM's gyroscope factor at the truth: the noisy gyroscope, preintegrated
// with its true bias, against the camera poses through the extrinsics
// (dR_ij = R_SC R_WCi^T R_WCj R_SC^T); a wrong frame or sign would show as the rotation itself.
TEST(GyroPreintegration, FactorModelVanishesAtTheTruth) {
  sim::test::SimSequence seq(64, 48);
  std::vector<sim::ImuTruth> bias;
  const auto samples = sim::simulateImu(*seq.traj, seq.cfg, 0.0, 20.0, true, 7, &bias);
  const Mat3 R_SC = sim::Trajectory::T_SC().linear();
  double worst = 0, worst_zero_bias = 0;
  for (double t = 1.0; t < 19.0; t += 1.3) {
    const Vec3 b = bias[std::size_t(t * seq.cfg.imu_rate)].gyr_bias;
    const auto p = preintegrateGyro(samples, t, t + 0.1, b);
    const Mat3 R_WCi = seq.traj->T_WC(t).linear(), R_WCj = seq.traj->T_WC(t + 0.1).linear();
    const Mat3 predicted = R_SC * R_WCi.transpose() * R_WCj * R_SC.transpose();
    worst = std::max(worst, angle(p.dR.transpose() * predicted));
    worst_zero_bias = std::max(worst_zero_bias, angle(p.corrected(Vec3::Zero()).transpose() * predicted));
  }
  std::printf("factor error at the truth over 0.1 s: %.2e rad (%.2e rad with the bias ignored)\n", worst, worst_zero_bias);
  EXPECT_LT(worst, 2e-4);
}

}  // namespace
}  // namespace fa::slam
