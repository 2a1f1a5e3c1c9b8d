#pragma once
// Gyroscope preintegration between two keyframes (Forster et al., "On-Manifold Preintegration
// for Real-Time Visual-Inertial Odometry", T-RO 2017, equations (35) and (44)-(45), rotation
// part): the rotation of the IMU frame S from keyframe i to keyframe j,
//     dR_ij = prod_k Exp((w_k - b_g) dt_k),
// with its first-order correction for a change of the gyroscope bias,
//     dR_ij(b_g + db) ~= dR_ij(b_g) Exp(J_bg db),
//     J_bg <- dR_{k,k+1}^T J_bg - J_r((w_k - b_g) dt_k) dt_k   (J_bg = 0 at i),
// and its noise, sigma_theta^2 = gyr_noise^2 * (t_j - t_i) per axis (white noise density
// integrated over the interval). Only the gyroscope is used: the accelerometer terms need
// velocities, gravity and an initialisation the backend does not have yet.
#include <vector>

#include "fa/core/frame.hpp"
#include "fa/core/transform.hpp"

namespace fa::slam {

/// SO(3) exponential and the right Jacobian J_r(phi) (Forster, equation (8)).
Mat3 expSO3(const Vec3& phi);
Mat3 rightJacobianSO3(const Vec3& phi);

struct GyroPreintegration {
  double t0 = 0, t1 = 0;          ///< s, the interval
  Mat3 dR = Mat3::Identity();     ///< rotation S_i <- S_j at the linearisation bias
  Mat3 J_bg = Mat3::Zero();       ///< d dR / d b_g (right perturbation)
  Vec3 bias = Vec3::Zero();       ///< rad/s, the linearisation bias
  int samples = 0;                ///< IMU intervals integrated

  double dt() const { return t1 - t0; }
  /// dR corrected to another bias (first order).
  Mat3 corrected(const Vec3& b_g) const { return dR * expSO3(J_bg * (b_g - bias)); }
};

/// Integrates the gyroscope samples over [t0, t1] with bias b_g: between two samples the rate
/// is their mean (the midpoint rule; after the last sample, its rate), the first and last
/// intervals clipped to [t0, t1]. `samples` sorted by time; those outside the interval are ignored except the
/// last one before t0 (its rate holds at t0). An interval without any sample gives dR = I.
GyroPreintegration preintegrateGyro(const std::vector<ImuSample>& samples, double t0, double t1, const Vec3& b_g);

}  // namespace fa::slam
