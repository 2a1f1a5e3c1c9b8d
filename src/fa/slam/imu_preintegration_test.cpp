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
  EXPECT_GT(worst_zero_bias, worst) << "the true bias explains part of the measured rotation";
}

// The bundle adjustment's functor itself, on the parameters as the solver stores them
// (quaternions x, y, z, w): zero at the truth, the bias change absorbed by its Jacobian, and
// a wrong relative rotation seen at its size.
TEST(GyroPreintegration, FactorResidualOnSolverParameters) {
  sim::test::SimSequence seq(64, 48);
  const auto samples = sim::simulateImu(*seq.traj, seq.cfg, 0.0, 5.0, false, 1);
  const Mat3 R_SC = sim::Trajectory::T_SC().linear();
  const double t = 2.0;
  const Vec3 b_lin(0.01, -0.02, 0.005);  // integrated at a wrong bias, evaluated at the true (zero) one
  const auto p = preintegrateGyro(samples, t, t + 0.2, b_lin);
  const GyroError f{Eigen::Quaterniond(p.dR), p.J_bg, p.bias, Eigen::Quaterniond(R_SC), 1.0};
  auto residual = [&](const Mat3& R_WCi, const Mat3& R_WCj, const Vec3& b) {
    const Eigen::Quaterniond qi(R_WCi), qj(R_WCj);
    const double xi[4] = {qi.x(), qi.y(), qi.z(), qi.w()}, xj[4] = {qj.x(), qj.y(), qj.z(), qj.w()};
    double r[3];
    f(xi, xj, b.data(), r);
    return Vec3(r[0], r[1], r[2]).norm();
  };
  const Mat3 R_WCi = seq.traj->T_WC(t).linear(), R_WCj = seq.traj->T_WC(t + 0.2).linear();
  const double at_truth = residual(R_WCi, R_WCj, Vec3::Zero());
  const double at_wrong_bias = residual(R_WCi, R_WCj, b_lin);
  const double turned = residual(R_WCi, R_WCj * expSO3(Vec3(0, 0.01, 0)), Vec3::Zero());
  std::printf("residual at the truth %.2e rad, at the integration bias %.2e, with 0.01 rad more turn %.2e\n", at_truth,
              at_wrong_bias, turned);
  EXPECT_LT(at_truth, 1e-4);             // the first-order bias correction
  EXPECT_GT(at_wrong_bias, 10 * at_truth);  // the wrong bias shows
  EXPECT_NEAR(turned, 0.01, 2e-4);       // a wrong rotation shows at its size
}

}  // namespace
}  // namespace fa::slam
