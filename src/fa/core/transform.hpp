#pragma once
// Rigid transforms and the frame-naming convention used everywhere in FindAnything.
//
// Convention (written once, here):
//   * T_AB is an Eigen::Isometry3d that maps a point expressed in frame B to frame A:
//         point_A = T_AB * point_B.
//     Composition chains frames: T_AC = T_AB * T_BC. Inverse: T_BA = T_AB.inverse().
//   * A point, direction or vector carries its frame as a suffix: point_C, ray_W, acc_S.
//   * Frames: W world (z up, gravity along -z in the simulator; whatever the dataset
//     uses otherwise), C camera (OpenCV axes: x right, y down, z forward), S IMU / body
//     sensor, K keyframe anchoring a submap. T_WC is a camera pose (camera-to-world),
//     as stored in every trajectory file we read.
//   * Units: metres, radians, seconds.
#include <Eigen/Geometry>

namespace fa {

using Transform = Eigen::Isometry3d;
using Vec3 = Eigen::Vector3d;
using Vec3f = Eigen::Vector3f;
using Mat3 = Eigen::Matrix3d;
using Mat4 = Eigen::Matrix4d;
using Quat = Eigen::Quaterniond;

/// Builds T_AB from a rotation R_AB and a translation t_AB (origin of B in A).
inline Transform makeTransform(const Mat3& R_AB, const Vec3& t_AB) {
  Transform T = Transform::Identity();
  T.linear() = R_AB;
  T.translation() = t_AB;
  return T;
}

/// Builds T_AB from a row-major 4x4 matrix (the last row is ignored).
inline Transform fromMatrix(const Mat4& M) {
  Transform T = Transform::Identity();
  T.matrix().topRows<3>() = M.topRows<3>();
  return T;
}

/// Rotation angle (radians) of the relative rotation between two transforms.
inline double rotationAngle(const Transform& T_AB, const Transform& T_AC) {
  return Eigen::AngleAxisd(T_AB.linear().transpose() * T_AC.linear()).angle();
}

/// Re-orthonormalises the rotation part (for matrices read from text with few digits).
inline Transform orthonormalised(const Transform& T) {
  Eigen::JacobiSVD<Mat3> svd(T.linear(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  Mat3 R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0) R = -R;
  return makeTransform(R, T.translation());
}

}  // namespace fa
