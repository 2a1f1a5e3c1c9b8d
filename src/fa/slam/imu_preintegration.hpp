#pragma once
// IMU preintegration between two keyframes (Forster et al., "On-Manifold Preintegration for
// Real-Time Visual-Inertial Odometry", T-RO 2017): the motion of the IMU frame S from
// keyframe i to keyframe j, expressed in S_i and independent of the states, equation (35):
//     dR_ij = prod_k Exp((w_k - b_g) dt_k)
//     dv_ij = sum_k dR_ik (a_k - b_a) dt_k
//     dp_ij = sum_k dv_ik dt_k + 1/2 dR_ik (a_k - b_a) dt_k^2
// (here with the midpoint rule: the rate and the specific force over a sample interval are
// the means of its two samples, the rotation the mean of the interval's two ends);
// the first-order corrections for a change of the biases, equation (44),
//     dR(b_g + db_g) ~= dR Exp(J_R_bg db_g),  dv(b + db) ~= dv + J_v_bg db_g + J_v_ba db_a,
//     dp(b + db) ~= dp + J_p_bg db_g + J_p_ba db_a,
// with the Jacobians propagated as in its appendix (equation (69)); and the covariance of
// (dtheta, dv, dp) from the white-noise densities, propagated with equations (62)-(63).
#include <vector>

#include <Eigen/Geometry>
#include <ceres/rotation.h>

#include "fa/core/frame.hpp"
#include "fa/core/transform.hpp"

namespace fa::slam {

using Mat9 = Eigen::Matrix<double, 9, 9>;

/// SO(3) exponential and the right Jacobian J_r(phi) (Forster, equation (8)).
Mat3 expSO3(const Vec3& phi);
Mat3 rightJacobianSO3(const Vec3& phi);
Mat3 hatSO3(const Vec3& v);

struct ImuPreintegration {
  double t0 = 0, t1 = 0;          ///< s, the interval
  Mat3 dR = Mat3::Identity();     ///< rotation S_i <- S_j at the linearisation biases
  Vec3 dv = Vec3::Zero();         ///< m/s, velocity change in S_i (gravity excluded)
  Vec3 dp = Vec3::Zero();         ///< m, position change in S_i (gravity and initial velocity excluded)
  Mat3 J_bg = Mat3::Zero();       ///< d dR / d b_g (right perturbation)
  Mat3 J_v_bg = Mat3::Zero(), J_v_ba = Mat3::Zero();
  Mat3 J_p_bg = Mat3::Zero(), J_p_ba = Mat3::Zero();
  Vec3 bias = Vec3::Zero();       ///< rad/s, the gyroscope linearisation bias
  Vec3 acc_bias = Vec3::Zero();   ///< m/s^2, the accelerometer linearisation bias
  Mat9 cov = Mat9::Zero();        ///< covariance of (dtheta, dv, dp) from the noise densities given
  int samples = 0;                ///< IMU intervals integrated
  double max_gap = 0;             ///< s, the longest stretch of [t0, t1] without a sample at both ends (a dropout shows here)

  double dt() const { return t1 - t0; }
  /// The terms corrected to other biases (first order).
  Mat3 corrected(const Vec3& b_g) const { return dR * expSO3(J_bg * (b_g - bias)); }
  Vec3 correctedV(const Vec3& b_g, const Vec3& b_a) const { return dv + J_v_bg * (b_g - bias) + J_v_ba * (b_a - acc_bias); }
  Vec3 correctedP(const Vec3& b_g, const Vec3& b_a) const { return dp + J_p_bg * (b_g - bias) + J_p_ba * (b_a - acc_bias); }
};

/// White-noise densities for the covariance (zero: no covariance).
struct ImuNoise {
  double gyr = 0;  ///< rad/s/sqrt(Hz)
  double acc = 0;  ///< m/s^2/sqrt(Hz)
};

/// Integrates the samples over [t0, t1] with biases b_g, b_a: between two samples the rate
/// and the specific force are their means (the midpoint rule; before the first sample, its
/// values, and after the last one, its values), the first and last intervals clipped to
/// [t0, t1]. `samples` sorted by time; those outside the interval are ignored except the last
/// one before t0 (it holds at t0). An interval without any sample, or with t1 <= t0, gives
/// the identity with samples = 0. Callers check max_gap: a dropout is bridged by the samples
/// on either side of it.
ImuPreintegration preintegrateImu(const std::vector<ImuSample>& samples, double t0, double t1, const Vec3& b_g,
                                  const Vec3& b_a = Vec3::Zero(), const ImuNoise& noise = {});

/// A state of the IMU frame S at a time: its pose T_WS and velocity v_W.
struct ImuState {
  Transform T_WS = Transform::Identity();
  Vec3 v_W = Vec3::Zero();
};
/// The state at t_j predicted from the state at t_i, the preintegration over [t_i, t_j] (at
/// its own biases) and gravity g_W (Forster, equation (33)):
///   R_j = R_i dR,  v_j = v_i + g dt + R_i dv,  p_j = p_i + v_i dt + 1/2 g dt^2 + R_i dp.
ImuState predictImu(const ImuState& i, const ImuPreintegration& p, const Vec3& g_W);

/// The full preintegrated IMU factor (Forster et al. 2017, equation (45)) between keyframes
/// i and j, on the bundle adjustment's camera poses (quaternion q_WC, translation t_WC), the
/// velocities of S in W, the window's biases and gravity g_W:
///   R_i = R_WCi R_CS,  p_i = t_WCi + R_WCi t_CS   (the IMU frame from the camera's),
///   r_R = Log( (dR Exp(J_R_bg db_g))^T R_i^T R_j )
///   r_v = R_i^T (v_j - v_i - g dt) - dv(b)
///   r_p = R_i^T (p_j - p_i - v_i dt - 1/2 g dt^2) - dp(b)
/// whitened with L, where L^T L is the inverse of the preintegration's covariance.
struct ImuError {
  Eigen::Quaterniond q_meas;  // dR at the linearisation biases
  Vec3 dv, dp;
  Mat3 J_R_bg, J_v_bg, J_v_ba, J_p_bg, J_p_ba;
  Vec3 bg_lin, ba_lin;
  Eigen::Quaterniond q_CS;
  Vec3 t_CS;
  double dt;
  Mat9 L;  // square-root information

  template <class T>
  bool operator()(const T* qi, const T* ti, const T* vi, const T* qj, const T* tj, const T* vj, const T* bg, const T* ba,
                  const T* gw, T* residual) const {
    using V3 = Eigen::Matrix<T, 3, 1>;
    const Eigen::Map<const Eigen::Quaternion<T>> Qi(qi), Qj(qj);  // Eigen storage (x, y, z, w)
    const Eigen::Map<const V3> Ti(ti), Tj(tj), Vi(vi), Vj(vj), Bg(bg), Ba(ba);
    const Eigen::Quaternion<T> q_CSt = q_CS.cast<T>();
    const Eigen::Quaternion<T> Ri = Qi * q_CSt, Rj = Qj * q_CSt;
    const V3 pi = Ti + Qi * t_CS.cast<T>(), pj = Tj + Qj * t_CS.cast<T>();
    const V3 dbg = Bg - bg_lin.cast<T>(), dba = Ba - ba_lin.cast<T>();
    // Rotation.
    const V3 corr_aa = J_R_bg.cast<T>() * dbg;
    const T aa[3] = {corr_aa[0], corr_aa[1], corr_aa[2]};
    T qc[4];  // (w, x, y, z)
    ceres::AngleAxisToQuaternion(aa, qc);
    const Eigen::Quaternion<T> corr(qc[0], qc[1], qc[2], qc[3]);
    const Eigen::Quaternion<T> err = (q_meas.cast<T>() * corr).conjugate() * (Ri.conjugate() * Rj);
    const T e[4] = {err.w(), err.x(), err.y(), err.z()};
    T r_R[3];
    ceres::QuaternionToAngleAxis(e, r_R);
    // Velocity and position.
    const T Dt(dt);
    const V3 g = Eigen::Map<const V3>(gw);
    const V3 r_v = Ri.conjugate() * (Vj - Vi - g * Dt) - (dv.cast<T>() + J_v_bg.cast<T>() * dbg + J_v_ba.cast<T>() * dba);
    const V3 r_p = Ri.conjugate() * (pj - pi - Vi * Dt - T(0.5) * g * Dt * Dt) -
                   (dp.cast<T>() + J_p_bg.cast<T>() * dbg + J_p_ba.cast<T>() * dba);
    Eigen::Matrix<T, 9, 1> r;
    r << r_R[0], r_R[1], r_R[2], r_v, r_p;
    Eigen::Map<Eigen::Matrix<T, 9, 1>> out(residual);
    out = L.cast<T>() * r;
    return true;
  }
};

/// The gyroscope factor (Forster et al. 2017, equation (45), rotation residual): between
/// keyframes i and j with camera rotations R_WC (the bundle adjustment's quaternions) and the
/// window's gyroscope bias b,
///   r = Log( (dR_ij Exp(J_bg (b - b_lin)))^T  R_SC R_WCi^T R_WCj R_SC^T ) / sigma.
/// Used before the inertial initialisation (no gravity or velocities yet).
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

/// Inertial initialisation with known metric poses (RGB-D or stereo give the scale): given
/// the IMU poses T_WS of a chain of keyframes and the preintegrations between consecutive
/// ones (links[k] from keyframe k to k + 1, at the biases to assume), the least-squares
/// velocities v_k and gravity g_W of the linear equations (Forster, equation (33))
///   v_{k+1} - v_k - g dt = R_k dv,   p_{k+1} - p_k - v_k dt - 1/2 g dt^2 = R_k dp,
/// then g rescaled to `gravity` and the velocities solved again with it. `ok` is false when the
/// chain is too short or the unconstrained |g| is further than `max_gravity_error` (fraction)
/// from `gravity` (the motion, the poses or the extrinsics do not explain the accelerometer).
struct InertialInit {
  bool ok = false;
  Vec3 g_W = Vec3::Zero();
  double gravity_unconstrained = 0;  ///< m/s^2, |g| of the first solve
  std::vector<Vec3> v_W;             ///< per keyframe of the chain
  double rms_velocity = 0, rms_position = 0;  ///< m/s, m: residuals of the final solve
};
InertialInit initialiseInertial(const std::vector<Transform>& T_WS, const std::vector<ImuPreintegration>& links, double gravity,
                                double max_gravity_error = 0.1);

}  // namespace fa::slam
