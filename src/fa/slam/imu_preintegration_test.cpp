// IMU preintegration against closed forms, re-integration, Monte Carlo and the simulator's
// trajectory; the inertial initialisation; and the factors of the SLAM's bundle adjustment.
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
  const auto p = preintegrateImu(s, 0.1234, 0.8934, b);
  EXPECT_NEAR(p.dt(), 0.77, 1e-12);
  EXPECT_LT(angle(p.dR.transpose() * expSO3((w - b) * 0.77)), 1e-9);
  EXPECT_GT(p.samples, 150);
  EXPECT_EQ(preintegrateImu({}, 0, 1, b).samples, 0);
  EXPECT_TRUE(preintegrateImu(s, 1, 1, b).dR.isIdentity());
}

// The first-order bias correction against integrating again with the new bias: the error
// is second order in the bias change.
TEST(GyroPreintegration, BiasJacobianMatchesReintegration) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0, 1);
  std::vector<ImuSample> s;
  for (int k = 0; k < 100; ++k) s.push_back({k / 200.0, Vec3::Zero(), Vec3(n(rng), n(rng), n(rng)) * 0.8});
  const Vec3 b0(0.002, -0.001, 0.003);
  const auto p = preintegrateImu(s, 0.0, 0.495, b0);
  for (double scale : {1e-2, 1e-3}) {
    const Vec3 db = Vec3(0.7, -0.4, 0.5) * scale;
    const auto again = preintegrateImu(s, 0.0, 0.495, b0 + db);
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
    const auto p = preintegrateImu(samples, t, t + 0.1, Vec3::Zero());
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
    const auto p = preintegrateImu(samples, t, t + 0.1, b);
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
  const auto p = preintegrateImu(samples, t, t + 0.2, b_lin);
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

namespace fa::slam {
namespace {

std::vector<ImuSample> randomSamples(int n, double rate, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> g(0, 1);
  std::vector<ImuSample> s;
  for (int k = 0; k < n; ++k)
    s.push_back({k / rate, Vec3(g(rng), g(rng), 9.81 + g(rng)) * 1.0, Vec3(g(rng), g(rng), g(rng)) * 0.8});
  return s;
}

// No rotation and a constant specific force: dv = (a - b_a) T, dp = (a - b_a) T^2 / 2.
TEST(ImuPreintegration, ConstantForceIsTheClosedForm) {
  std::vector<ImuSample> s;
  const Vec3 a(0.4, -0.3, 9.81), b_a(0.01, 0.02, -0.03);
  for (int k = 0; k <= 400; ++k) s.push_back({k / 200.0, a, Vec3::Zero()});
  const auto p = preintegrateImu(s, 0.1234, 0.8934, Vec3::Zero(), b_a);
  const double T = 0.77;
  EXPECT_LT((p.dv - (a - b_a) * T).norm(), 1e-12);
  EXPECT_LT((p.dp - 0.5 * (a - b_a) * T * T).norm(), 1e-12);
  EXPECT_LT((p.J_v_ba + Mat3::Identity() * T).norm(), 1e-12);
  EXPECT_LT((p.J_p_ba + 0.5 * Mat3::Identity() * T * T).norm(), 1e-12);
}

// The first-order corrections of dv and dp against integrating again with other biases.
TEST(ImuPreintegration, BiasJacobiansMatchReintegration) {
  const auto s = randomSamples(100, 200, 5);
  const Vec3 bg0(0.002, -0.001, 0.003), ba0(0.05, -0.02, 0.01);
  const auto p = preintegrateImu(s, 0.0, 0.495, bg0, ba0);
  for (double scale : {1e-2, 1e-3}) {
    const Vec3 dbg = Vec3(0.7, -0.4, 0.5) * scale, dba = Vec3(-3, 2, 4) * scale;
    const auto again = preintegrateImu(s, 0.0, 0.495, bg0 + dbg, ba0 + dba);
    const double ev = (p.correctedV(bg0 + dbg, ba0 + dba) - again.dv).norm(), uv = (p.dv - again.dv).norm();
    const double ep = (p.correctedP(bg0 + dbg, ba0 + dba) - again.dp).norm(), up = (p.dp - again.dp).norm();
    std::printf("bias change %.0e: dv error %.2e (uncorrected %.2e), dp error %.2e (uncorrected %.2e)\n", scale, ev, uv, ep, up);
    EXPECT_LT(ev, 0.02 * uv);
    EXPECT_LT(ep, 0.02 * up);
  }
}

// The simulator's exact IMU predicts its trajectory's state 0.5 s later (gravity along -z).
TEST(ImuPreintegration, PredictsTheSimulatedTrajectory) {
  sim::test::SimSequence seq(64, 48);
  const auto samples = sim::simulateImu(*seq.traj, seq.cfg, 0.0, 20.0, false, 1);
  const Vec3 g_W(0, 0, -seq.cfg.gravity);
  double worst_p = 0, worst_v = 0, moved = 0;
  for (double t = 1.0; t < 19.0; t += 1.7) {
    const auto si = seq.traj->state(t), sj = seq.traj->state(t + 0.5);
    const auto pred = predictImu({si.T_WS, si.v_W}, preintegrateImu(samples, t, t + 0.5, Vec3::Zero()), g_W);
    worst_p = std::max(worst_p, (pred.T_WS.translation() - sj.T_WS.translation()).norm());
    worst_v = std::max(worst_v, (pred.v_W - sj.v_W).norm());
    moved = std::max(moved, (sj.T_WS.translation() - si.T_WS.translation()).norm());
  }
  std::printf("over 0.5 s (up to %.2f m): position error %.2e m, velocity error %.2e m/s\n", moved, worst_p, worst_v);
  EXPECT_GT(moved, 0.1);
  EXPECT_LT(worst_p, 1e-4);
  EXPECT_LT(worst_v, 1e-3);
}

// The propagated covariance against the spread of the preintegration over many draws of
// white noise (the same true signals): the sigmas, and the correlations, with the
// accelerometer's noise dominant and with the gyroscope's (then the rotation's error shows
// in the velocity and position through gravity: the cross terms).
TEST(ImuPreintegration, CovarianceMatchesMonteCarlo) {
  const auto clean = randomSamples(41, 200, 9);
  for (const ImuNoise noise : {ImuNoise{1.7e-3, 2e-2}, ImuNoise{1.7e-2, 2e-3}}) {
    const auto p = preintegrateImu(clean, 0.0, 0.2, Vec3::Zero(), Vec3::Zero(), noise);
    std::mt19937 rng(11);
    std::normal_distribution<double> g(0, 1);
    const int draws = 2000;
    Mat9 emp = Mat9::Zero();
    for (int d = 0; d < draws; ++d) {
      auto s = clean;
      for (auto& x : s) {
        x.gyr_S += Vec3(g(rng), g(rng), g(rng)) * noise.gyr * std::sqrt(200.0);
        x.acc_S += Vec3(g(rng), g(rng), g(rng)) * noise.acc * std::sqrt(200.0);
      }
      const auto q = preintegrateImu(s, 0.0, 0.2, Vec3::Zero());
      const Eigen::AngleAxisd dth(p.dR.transpose() * q.dR);
      Eigen::Matrix<double, 9, 1> e;
      e << dth.angle() * dth.axis(), q.dv - p.dv, q.dp - p.dp;
      emp += e * e.transpose() / draws;
    }
    double worst_corr = 0, strongest = 0;
    for (int i = 0; i < 9; ++i) {
      const double ratio = emp(i, i) / p.cov(i, i);
      EXPECT_GT(ratio, 0.8) << "state " << i;
      EXPECT_LT(ratio, 1.25) << "state " << i;
      for (int j = 0; j < i; ++j) {
        const double c_emp = emp(i, j) / std::sqrt(emp(i, i) * emp(j, j)), c = p.cov(i, j) / std::sqrt(p.cov(i, i) * p.cov(j, j));
        worst_corr = std::max(worst_corr, std::abs(c_emp - c));
        strongest = std::max(strongest, std::abs(c));
      }
    }
    std::printf("noise %.1e / %.1e: sigma theta %.2e (sampled %.2e), v %.2e (%.2e), p %.2e (%.2e); correlations up to %.2f, "
                "off by at most %.3f\n",
                noise.gyr, noise.acc, std::sqrt(p.cov(0, 0)), std::sqrt(emp(0, 0)), std::sqrt(p.cov(3, 3)), std::sqrt(emp(3, 3)),
                std::sqrt(p.cov(6, 6)), std::sqrt(emp(6, 6)), strongest, worst_corr);
    EXPECT_LT(worst_corr, 0.1);  // 2000 draws: a correlation's standard error is about 0.02
  }
}

// A dropout in the samples shows as max_gap; regular samples give their spacing.
TEST(ImuPreintegration, ReportsTheLongestGap) {
  auto s = randomSamples(200, 200, 4);
  EXPECT_NEAR(preintegrateImu(s, 0.1, 0.5, Vec3::Zero()).max_gap, 0.005, 1e-9);
  s.erase(s.begin() + 40, s.begin() + 80);  // 0.2 s missing
  EXPECT_NEAR(preintegrateImu(s, 0.1, 0.5, Vec3::Zero()).max_gap, 0.205, 1e-9);
  EXPECT_NEAR(preintegrateImu(s, 0.1, 1.5, Vec3::Zero()).max_gap, 1.5 - 0.995, 1e-9) << "after the last sample";
  const auto early = preintegrateImu(s, -0.3, 0.1, Vec3::Zero());
  EXPECT_NEAR(early.max_gap, 0.3, 1e-9) << "before the first sample";
  EXPECT_NEAR(early.dt(), 0.4, 1e-12);
}

// Gravity and velocities from known poses: the simulator's trajectory seen in a frame that is
// not gravity-aligned (as the SLAM's world, its first camera frame), with the noisy IMU.
TEST(ImuPreintegration, InertialInitialisationFindsGravity) {
  sim::test::SimSequence seq(64, 48);
  std::vector<sim::ImuTruth> bias;
  const auto samples = sim::simulateImu(*seq.traj, seq.cfg, 0.0, 20.0, true, 3, &bias);
  const Transform T_VW = makeTransform(expSO3(Vec3(0.3, -0.5, 1.1)), Vec3(1, 2, 3));  // V: the estimator's world
  std::vector<Transform> T_VS;
  std::vector<ImuPreintegration> links;
  const double t0 = 2.0, step = 0.25;
  for (int k = 0; k <= 12; ++k) {
    const double t = t0 + k * step;
    T_VS.push_back(T_VW * seq.traj->state(t).T_WS);
    if (k > 0) links.push_back(preintegrateImu(samples, t - step, t, bias[std::size_t(t * seq.cfg.imu_rate)].gyr_bias));
  }
  const auto init = initialiseInertial(T_VS, links, seq.cfg.gravity);
  ASSERT_TRUE(init.ok) << "unconstrained |g| " << init.gravity_unconstrained;
  const Vec3 g_true = T_VW.linear() * Vec3(0, 0, -seq.cfg.gravity);
  const double angle_deg = std::acos(std::clamp(init.g_W.normalized().dot(g_true.normalized()), -1.0, 1.0)) * 180 / M_PI;
  double worst_v = 0;
  for (int k = 0; k <= 12; ++k)
    worst_v = std::max(worst_v, (init.v_W[std::size_t(k)] - T_VW.linear() * seq.traj->state(t0 + k * step).v_W).norm());
  std::printf("gravity %.3f m/s^2 unconstrained, direction error %.3f deg; velocity error up to %.4f m/s\n",
              init.gravity_unconstrained, angle_deg, worst_v);
  EXPECT_LT(angle_deg, 0.5);
  EXPECT_LT(worst_v, 0.02);
  // An accelerometer that does not fit the poses (here one that reports in g, not m/s^2) is refused.
  auto in_g = samples;
  for (auto& x : in_g) x.acc_S /= seq.cfg.gravity;
  std::vector<ImuPreintegration> links_g;
  for (const auto& l : links) links_g.push_back(preintegrateImu(in_g, l.t0, l.t1, l.bias));
  const auto refused = initialiseInertial(T_VS, links_g, seq.cfg.gravity);
  EXPECT_FALSE(refused.ok) << "unconstrained |g| " << refused.gravity_unconstrained;
  EXPECT_FALSE(initialiseInertial({T_VS[0], T_VS[1]}, {links[0]}, seq.cfg.gravity).ok) << "one link is too short";
}

// The full factor on the solver's parameters at the truth (camera poses, velocities, true
// biases): small; a wrong velocity or position shows.
TEST(ImuPreintegration, FullFactorVanishesAtTheTruth) {
  sim::test::SimSequence seq(64, 48);
  std::vector<sim::ImuTruth> bias;
  const auto samples = sim::simulateImu(*seq.traj, seq.cfg, 0.0, 10.0, true, 7, &bias);
  const Transform T_SC = sim::Trajectory::T_SC(), T_CS = T_SC.inverse();
  const Vec3 g_W(0, 0, -seq.cfg.gravity);
  const double t = 3.0, dt = 0.3;
  const auto& b = bias[std::size_t(t * seq.cfg.imu_rate)];
  const auto p = preintegrateImu(samples, t, t + dt, Vec3::Zero(), Vec3::Zero(), {seq.cfg.gyr_noise, seq.cfg.acc_noise});
  const Mat9 info = p.cov.inverse();
  const Mat9 L = Eigen::LLT<Mat9>(info).matrixU();
  const ImuError f{Eigen::Quaterniond(p.dR), p.dv, p.dp, p.J_bg, p.J_v_bg, p.J_v_ba, p.J_p_bg, p.J_p_ba, p.bias, p.acc_bias,
                   Eigen::Quaterniond(T_CS.linear()), T_CS.translation(), dt, L};
  auto residual = [&](const Transform& T_WCi, const Vec3& vi, const Transform& T_WCj, const Vec3& vj) {
    const Eigen::Quaterniond qi(T_WCi.linear()), qj(T_WCj.linear());
    const double xi[4] = {qi.x(), qi.y(), qi.z(), qi.w()}, xj[4] = {qj.x(), qj.y(), qj.z(), qj.w()};
    double r[9];
    f(xi, T_WCi.translation().data(), vi.data(), xj, T_WCj.translation().data(), vj.data(), b.gyr_bias.data(), b.acc_bias.data(), g_W.data(), r);
    return Eigen::Map<Eigen::Matrix<double, 9, 1>>(r).norm();
  };
  const auto si = seq.traj->state(t), sj = seq.traj->state(t + dt);
  const Transform T_WCi = si.T_WS * T_SC, T_WCj = sj.T_WS * T_SC;
  const double at_truth = residual(T_WCi, si.v_W, T_WCj, sj.v_W);
  const double slower = residual(T_WCi, si.v_W, T_WCj, sj.v_W * 0.98);
  Transform moved = T_WCj;
  moved.translation() += Vec3(0.003, 0, 0);
  const double displaced = residual(T_WCi, si.v_W, moved, sj.v_W);
  std::printf("whitened residual norm: %.2f at the truth (9 dof), %.1f with 2%% less velocity, %.1f with 3 mm displaced\n",
              at_truth, slower, displaced);
  EXPECT_LT(at_truth, 10.0);  // chi-square with 9 degrees of freedom: mean 3, 99.9 % below 5.4^2
  EXPECT_GT(slower, 5 * at_truth);
  EXPECT_GT(displaced, 5 * at_truth);
}

}  // namespace
}  // namespace fa::slam
