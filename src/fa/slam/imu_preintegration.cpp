#include "fa/slam/imu_preintegration.hpp"

#include <algorithm>
#include <cmath>

namespace fa::slam {
namespace {
Mat3 hat(const Vec3& v) {
  Mat3 m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}
}  // namespace

Mat3 expSO3(const Vec3& phi) {
  const double theta = phi.norm();
  if (theta < 1e-10) return Mat3::Identity() + hat(phi);
  return Eigen::AngleAxisd(theta, phi / theta).toRotationMatrix();
}

Mat3 rightJacobianSO3(const Vec3& phi) {
  const double theta = phi.norm();
  const Mat3 H = hat(phi);
  if (theta < 1e-5) return Mat3::Identity() - 0.5 * H + H * H / 6.0;
  const double t2 = theta * theta;
  return Mat3::Identity() - (1 - std::cos(theta)) / t2 * H + (theta - std::sin(theta)) / (t2 * theta) * H * H;
}

GyroPreintegration preintegrateGyro(const std::vector<ImuSample>& samples, double t0, double t1, const Vec3& b_g) {
  GyroPreintegration p;
  p.t0 = t0, p.t1 = t1, p.bias = b_g;
  if (samples.empty() || !(t1 > t0)) return p;
  // The sample whose rate holds at t0: the last one at or before t0 (else the first).
  auto it = std::upper_bound(samples.begin(), samples.end(), t0, [](double t, const ImuSample& s) { return t < s.timestamp; });
  if (it != samples.begin()) --it;
  for (; it != samples.end(); ++it) {
    const double a = std::max(t0, it->timestamp);
    const double b = std::min(t1, std::next(it) == samples.end() ? t1 : std::next(it)->timestamp);
    if (a >= t1) break;
    if (b <= a) continue;
    const double dt = b - a;
    // The rate over [t_k, t_k+1]: the mean of its two samples (the midpoint rule).
    const Vec3 w = std::next(it) == samples.end() ? it->gyr_S : Vec3(0.5 * (it->gyr_S + std::next(it)->gyr_S));
    const Vec3 phi = (w - b_g) * dt;
    const Mat3 step = expSO3(phi);
    p.J_bg = step.transpose() * p.J_bg - rightJacobianSO3(phi) * dt;
    p.dR = p.dR * step;
    ++p.samples;
  }
  // Keep dR a rotation after many products.
  const Eigen::Quaterniond q(p.dR);
  p.dR = q.normalized().toRotationMatrix();
  return p;
}

}  // namespace fa::slam
