#pragma once
// Trajectory files: camera poses T_WC (camera to world, OpenCV camera axes), metres.
//
//   Replica / NICE-SLAM traj.txt: one pose per line, the 16 numbers of the 4x4 matrix T_WC
//     in row-major order; line k = frame k.
//   TUM: "timestamp tx ty tz qx qy qz qw" per line (seconds, metres, unit quaternion of
//     R_WC with the scalar last); lines starting with '#' are comments.
//
// Readers throw fa::InputError naming the file and the 1-based line number of a malformed
// line (wrong number count, a token that is not a number, a matrix that is not a rigid
// transform, a zero quaternion). Writers write atomically (temporary file, then rename).
#include <filesystem>
#include <vector>

#include "fa/core/transform.hpp"

namespace fa::dataset {

/// One timestamped pose of a TUM trajectory.
struct StampedPose {
  double timestamp = 0;  ///< seconds
  Transform T_WC = Transform::Identity();
};

/// Reads a Replica trajectory: poses in file order. Blank lines are skipped; every other
/// line must hold 16 finite numbers whose top-left 3x3 block is a rotation (within
/// kRotationTolerance) and whose last row is 0 0 0 1.
std::vector<Transform> readReplicaTrajectory(const std::filesystem::path& file);
/// Writes poses as a Replica trajectory (full double precision, one line each).
void writeReplicaTrajectory(const std::filesystem::path& file, const std::vector<Transform>& T_WC);

/// Reads a TUM trajectory in file order; quaternions are normalised.
std::vector<StampedPose> readTumTrajectory(const std::filesystem::path& file);
/// Writes a TUM trajectory with a '#' header line (full double precision).
void writeTumTrajectory(const std::filesystem::path& file, const std::vector<StampedPose>& poses);

/// Reads one 4x4 matrix stored as 16 whitespace-separated numbers over any lines
/// (7-Scenes frame-NNNNNN.pose.txt). Non-finite entries are returned as read; the caller
/// decides what they mean. Throws on a count other than 16 or a token that is not a number.
Mat4 readMatrix4File(const std::filesystem::path& file);

/// Largest |R^T R - I| entry and |det R - 1| accepted as a rotation when reading matrices
/// written as text with limited precision.
inline constexpr double kRotationTolerance = 1e-3;

/// True when the top-left 3x3 of M is a rotation within kRotationTolerance and the last
/// row is 0 0 0 1 (all entries finite).
bool isRigidMatrix(const Mat4& M);

}  // namespace fa::dataset
