#include "fa/dataset/trajectory_io.hpp"

#include <cmath>

#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/dataset/reader_util.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

namespace {

constexpr std::size_t kMatrixNumbers = 16;
constexpr std::size_t kTumNumbers = 8;  // t tx ty tz qx qy qz qw

Mat4 rowMajor(const std::vector<double>& v) {
  Mat4 M;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = v[std::size_t(4 * r + c)];
  return M;
}

}  // namespace

bool isRigidMatrix(const Mat4& M) {
  if (!M.allFinite()) return false;
  const Mat3 R = M.topLeftCorner<3, 3>();
  const double orthogonality = (R.transpose() * R - Mat3::Identity()).cwiseAbs().maxCoeff();
  const Eigen::RowVector4d last_row = M.row(3);
  return orthogonality < kRotationTolerance && std::abs(R.determinant() - 1.0) < kRotationTolerance &&
         (last_row - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() < kRotationTolerance;
}

std::vector<Transform> readReplicaTrajectory(const fs::path& file) {
  std::vector<Transform> poses;
  for (const auto& line : detail::readDataLines(file)) {
    const auto v = detail::parseNumbers(line.text, file, line.number);
    if (v.size() != kMatrixNumbers)
      throw InputError(file, fmt::format("line {}: expected {} numbers (a row-major 4x4 pose), got {}", line.number,
                                         kMatrixNumbers, v.size()));
    const Mat4 M = rowMajor(v);
    if (!isRigidMatrix(M))
      throw InputError(file, fmt::format("line {}: not a rigid transform (rotation not orthonormal or last row "
                                         "not 0 0 0 1)",
                                         line.number));
    poses.push_back(fromMatrix(M));
  }
  return poses;
}

void writeReplicaTrajectory(const fs::path& file, const std::vector<Transform>& T_WC) {
  std::string text;
  for (const auto& T : T_WC) {
    const Mat4 M = T.matrix();
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) text += fmt::format("{}{}", (r || c) ? " " : "", M(r, c));
    text += '\n';
  }
  writeFileAtomic(file, text);
}

std::vector<StampedPose> readTumTrajectory(const fs::path& file) {
  std::vector<StampedPose> poses;
  for (const auto& line : detail::readDataLines(file)) {
    const auto v = detail::parseNumbers(line.text, file, line.number);
    if (v.size() != kTumNumbers)
      throw InputError(file, fmt::format("line {}: expected {} numbers (t tx ty tz qx qy qz qw), got {}",
                                         line.number, kTumNumbers, v.size()));
    for (double x : v)
      if (!std::isfinite(x)) throw InputError(file, fmt::format("line {}: non-finite value", line.number));
    Quat q(v[7], v[4], v[5], v[6]);  // Eigen's constructor takes w first
    if (q.norm() == 0) throw InputError(file, fmt::format("line {}: zero quaternion", line.number));
    q.normalize();
    poses.push_back({v[0], makeTransform(q.toRotationMatrix(), Vec3(v[1], v[2], v[3]))});
  }
  return poses;
}

void writeTumTrajectory(const fs::path& file, const std::vector<StampedPose>& poses) {
  std::string text = "# timestamp tx ty tz qx qy qz qw\n";
  for (const auto& p : poses) {
    const Quat q(Mat3(p.T_WC.linear()));
    const Vec3 t = p.T_WC.translation();
    text += fmt::format("{} {} {} {} {} {} {} {}\n", p.timestamp, t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w());
  }
  writeFileAtomic(file, text);
}

Mat4 readMatrix4File(const fs::path& file) {
  std::vector<double> v;
  for (const auto& line : detail::readDataLines(file)) {
    const auto row = detail::parseNumbers(line.text, file, line.number);
    v.insert(v.end(), row.begin(), row.end());
  }
  if (v.size() != kMatrixNumbers)
    throw InputError(file, fmt::format("expected {} numbers (a 4x4 matrix), got {}", kMatrixNumbers, v.size()));
  return rowMajor(v);
}

}  // namespace fa::dataset
