#include "fa/sim/trajectory.hpp"

#include <cmath>
#include <stdexcept>

namespace fa::sim {

Trajectory::Trajectory(const std::vector<Eigen::Vector2d>& path, const SimConfig& cfg, double spacing)
    : height_(cfg.camera_height), pitch_(cfg.pitch_deg * M_PI / 180), sweep_amp_(cfg.yaw_sweep_deg * M_PI / 180) {
  if (path.size() < 3) throw std::invalid_argument("trajectory needs at least 3 waypoints");
  if (cfg.speed <= 0) throw std::invalid_argument("sim.speed must be positive");
  // Resample the closed polyline at (nearly) uniform arc length.
  double total = 0;
  for (std::size_t i = 0; i < path.size(); ++i) total += (path[(i + 1) % path.size()] - path[i]).norm();
  const int n = std::max(8, int(std::round(total / spacing)));
  const double step = total / n;
  std::size_t seg = 0;
  double seg_start = 0;
  for (int k = 0; k < n; ++k) {
    const double s = k * step;
    while (seg_start + (path[(seg + 1) % path.size()] - path[seg]).norm() < s) {
      seg_start += (path[(seg + 1) % path.size()] - path[seg]).norm();
      ++seg;
    }
    const auto a = path[seg], b = path[(seg + 1) % path.size()];
    const double len = (b - a).norm();
    ctrl_.push_back(len > 0 ? a + (b - a) * ((s - seg_start) / len) : a);
  }
  seg_dt_ = step / cfg.speed;
  period_ = n * seg_dt_;
  length_ = total;
  // The look-around sweep must be periodic with the loop, so the pose returns to its start.
  const double cycles = std::max(1.0, std::round(period_ / cfg.yaw_sweep_period));
  sweep_omega_ = 2 * M_PI * cycles / period_;
}

void Trajectory::evalSpline(double t, Eigen::Vector2d& p, Eigen::Vector2d& v, Eigen::Vector2d& a) const {
  const int n = int(ctrl_.size());
  double u = std::fmod(t, period_);
  if (u < 0) u += period_;
  u /= seg_dt_;
  const int i = std::min(int(u), n - 1);
  const double s = u - i;
  const auto& P0 = ctrl_[(i + n - 1) % n];
  const auto& P1 = ctrl_[i];
  const auto& P2 = ctrl_[(i + 1) % n];
  const auto& P3 = ctrl_[(i + 2) % n];
  // Uniform cubic B-spline basis and its derivatives.
  const double s2 = s * s, s3 = s2 * s;
  const double b0 = (1 - s) * (1 - s) * (1 - s) / 6, b1 = (3 * s3 - 6 * s2 + 4) / 6, b2 = (-3 * s3 + 3 * s2 + 3 * s + 1) / 6,
               b3 = s3 / 6;
  const double d0 = -(1 - s) * (1 - s) / 2, d1 = (3 * s2 - 4 * s) / 2, d2 = (-3 * s2 + 2 * s + 1) / 2, d3 = s2 / 2;
  const double e0 = 1 - s, e1 = 3 * s - 2, e2 = -3 * s + 1, e3 = s;
  p = b0 * P0 + b1 * P1 + b2 * P2 + b3 * P3;
  v = (d0 * P0 + d1 * P1 + d2 * P2 + d3 * P3) / seg_dt_;
  a = (e0 * P0 + e1 * P1 + e2 * P2 + e3 * P3) / (seg_dt_ * seg_dt_);
}

Transform Trajectory::T_SC() {
  Mat3 R_SC;
  // Columns: camera x (right) = -y_S, camera y (down) = -z_S, camera z (forward) = x_S.
  R_SC << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  return makeTransform(R_SC, Vec3::Zero());
}

TrajectoryState Trajectory::state(double t) const {
  Eigen::Vector2d p, v, a;
  evalSpline(t, p, v, a);
  const double heading = std::atan2(v.y(), v.x());
  const double heading_rate = (v.x() * a.y() - v.y() * a.x()) / std::max(v.squaredNorm(), 1e-12);
  const double yaw = heading + sweep_amp_ * std::sin(sweep_omega_ * t);
  const double yaw_rate = heading_rate + sweep_amp_ * sweep_omega_ * std::cos(sweep_omega_ * t);
  // R_WS = Rz(yaw) Ry(-pitch): a negative pitch turns the forward axis x_S downwards.
  const Mat3 R_WS = (Eigen::AngleAxisd(yaw, Vec3::UnitZ()) * Eigen::AngleAxisd(-pitch_, Vec3::UnitY())).toRotationMatrix();
  TrajectoryState st;
  st.T_WS = makeTransform(R_WS, Vec3(p.x(), p.y(), height_));
  st.v_W = Vec3(v.x(), v.y(), 0);
  st.a_W = Vec3(a.x(), a.y(), 0);
  st.omega_S = R_WS.transpose() * Vec3(0, 0, yaw_rate);  // pitch is constant: only yaw turns
  return st;
}

}  // namespace fa::sim
