#pragma once
// A smooth, closed camera trajectory: a periodic uniform cubic B-spline through the
// building's waypoint path (C2, so the IMU signals are continuous), camera height and
// pitch fixed, yaw along the direction of travel plus a periodic look-around sweep.
//
// Frames: W world (z up), S IMU/body (x forward, y left, z up), C camera (OpenCV). The
// IMU sits at the camera centre: T_SC is a pure rotation (see T_SC()).
#include <vector>

#include <Eigen/Core>

#include "fa/core/transform.hpp"
#include "fa/sim/sim_config.hpp"

namespace fa::sim {

struct TrajectoryState {
  Transform T_WS;   ///< body pose
  Vec3 v_W;         ///< velocity of S in W, m/s
  Vec3 a_W;         ///< acceleration of S in W, m/s^2
  Vec3 omega_S;     ///< angular velocity of S relative to W, expressed in S, rad/s
};

class Trajectory {
 public:
  /// Resamples the closed waypoint path every `spacing` metres as spline control points.
  Trajectory(const std::vector<Eigen::Vector2d>& path_xy, const SimConfig& cfg, double spacing = 0.15);

  /// Time to go once round the loop, s; the state at t and t + period() is identical.
  double period() const { return period_; }
  TrajectoryState state(double t) const;
  /// Camera pose T_WC = T_WS T_SC at time t.
  Transform T_WC(double t) const { return state(t).T_WS * T_SC(); }
  static Transform T_SC();
  double length() const { return length_; }

 private:
  // Position, velocity and acceleration of the planar spline at time t.
  void evalSpline(double t, Eigen::Vector2d& p, Eigen::Vector2d& v, Eigen::Vector2d& a) const;
  std::vector<Eigen::Vector2d> ctrl_;
  double seg_dt_ = 0.3, period_ = 0, length_ = 0;
  double height_, pitch_, sweep_amp_, sweep_omega_;
};

}  // namespace fa::sim
