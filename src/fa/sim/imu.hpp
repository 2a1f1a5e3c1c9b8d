#pragma once
// Simulated IMU consistent with the trajectory: accelerometer (specific force) and
// gyroscope in the sensor frame S, with gravity, white noise and random-walk biases.
//
//   acc_S = R_WS^T (a_W - g_W) + b_a + n_a,   g_W = (0, 0, -gravity)
//   gyr_S = omega_S + b_g + n_g
// Discrete white-noise sigma = density * sqrt(rate); bias step sigma = walk * sqrt(dt).
#include <cstdint>
#include <vector>

#include "fa/core/frame.hpp"
#include "fa/sim/sim_config.hpp"
#include "fa/sim/trajectory.hpp"

namespace fa::sim {

/// The exact signals (no noise, no bias) of a body with rotation R_WS, acceleration a_W and
/// angular rate omega_S, at time t: the model above without b and n.
inline ImuSample idealImu(double t, const Mat3& R_WS, const Vec3& a_W, const Vec3& omega_S, double gravity) {
  ImuSample s;
  s.timestamp = t;
  s.acc_S = R_WS.transpose() * (a_W - Vec3(0, 0, -gravity));
  s.gyr_S = omega_S;
  return s;
}

struct ImuTruth {
  Vec3 acc_bias = Vec3::Zero();
  Vec3 gyr_bias = Vec3::Zero();
};

/// Samples at cfg.imu_rate over [t0, t1]; `noisy` = false gives the exact signals.
/// `biases`, when given, receives the true bias at every sample.
std::vector<ImuSample> simulateImu(const Trajectory& traj, const SimConfig& cfg, double t0, double t1, bool noisy,
                                   std::uint64_t seed, std::vector<ImuTruth>* biases = nullptr);

/// Dead-reckons the IMU from a known initial state (pose, velocity) with the midpoint rule
/// on SO(3) x R^3, gravity along -z of W. Used by the tests and as the reference
/// propagation for SLAM. Returns the poses T_WS at every sample time.
std::vector<Transform> integrateImu(const std::vector<ImuSample>& samples, const Transform& T_WS0, const Vec3& v_W0,
                                    double gravity);

}  // namespace fa::sim
