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

#include <Eigen/Geometry>
#include <ceres/rotation.h>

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

/// The gyroscope factor (Forster et al. 2017, equation (45), rotation residual): between
/// keyframes i and j with camera rotations R_WC (the bundle adjustment's quaternions) and the
/// window's gyroscope bias b,
///   r = Log( (dR_ij Exp(J_bg (b - b_lin)))^T  R_SC R_WCi^T R_WCj R_SC^T ) / sigma.
struct GyroError {
  Eigen::Quaterniond q_meas;  // dR_ij at the linearisation bias, S_i <- S_j
  Mat3 J_bg;
  Vec3 b_lin;
  Eigen::Quaterniond q_SC;
  double weight;

  template <class T>
  bool operator()(const T* qi, const T* qj, const T* bg, T* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> Qi(qi), Qj(qj);  // Eigen storage (x, y, z, w): EigenQuaternionManifold
    const Eigen::Matrix<T, 3, 1> db = J_bg.cast<T>() * (Eigen::Map<const Eigen::Matrix<T, 3, 1>>(bg) - b_lin.cast<T>());
    const T aa[3] = {db[0], db[1], db[2]};
    T qc[4];  // (w, x, y, z)
    ceres::AngleAxisToQuaternion(aa, qc);
    const Eigen::Quaternion<T> corr(qc[0], qc[1], qc[2], qc[3]);
    const Eigen::Quaternion<T> q_SCt = q_SC.cast<T>();
    const Eigen::Quaternion<T> predicted = q_SCt * Qi.conjugate() * Qj * q_SCt.conjugate();
    const Eigen::Quaternion<T> err = (q_meas.cast<T>() * corr).conjugate() * predicted;
    const T e[4] = {err.w(), err.x(), err.y(), err.z()};
    T aa_err[3];
    ceres::QuaternionToAngleAxis(e, aa_err);
    for (int k = 0; k < 3; ++k) r[k] = T(weight) * aa_err[k];
    return true;
  }
};

}  // namespace fa::slam
