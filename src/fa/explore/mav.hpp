#pragma once
// A kinematic multirotor: the position follows a polyline path with a trapezoidal speed
// profile per segment (accelerate at a_max up to v_max, cruise, brake to rest at the next
// vertex), the yaw turns towards the goal yaw at the yaw-rate limit meanwhile. Resting at
// every vertex keeps the executed trajectory exactly on the validated path (the segments are
// the ones the collision check sampled), and lets a new path start from rest at the vertex
// the MAV is heading for (nextStop()): a replanning never has to brake into unchecked space.
//
// Frames: W world (z up), B body (x forward, y left, z up; yaw about z only). The camera
// C is B pitched by MavConfig::pitch_deg (cameraPose()).
#include <deque>
#include <vector>

#include "fa/core/frame.hpp"
#include "fa/core/transform.hpp"
#include "fa/explore/explore_config.hpp"

namespace fa::explore {

struct MavState {
  double t = 0;            ///< s, sim time
  Vec3 p_W = Vec3::Zero(); ///< body position
  double yaw = 0;          ///< rad, heading of B's x axis about z
  Vec3 v_W = Vec3::Zero(); ///< m/s
  Vec3 a_W = Vec3::Zero(); ///< m/s^2
  double yaw_rate = 0;     ///< rad/s
};

class Mav {
 public:
  Mav(const MavConfig& cfg, const Vec3& p0_W, double yaw0);

  /// Flies `path` (path[0] must be nextStop(), within 1 cm) and turns to `goal_yaw`. While a
  /// segment is being flown the new path waits until the MAV rests at that segment's end.
  /// Throws std::invalid_argument for a path that does not start at nextStop().
  void setPath(const std::vector<Vec3>& path_W, double goal_yaw);
  /// Drops what is left of the path after the current segment (the MAV stops at its end).
  void stopAtNextVertex();
  /// Stops as soon as the limits allow: brakes at a_max along the current segment (the rest
  /// point lies on it, between the MAV and the segment's end: a trapezoid can always stop
  /// before its end) and drops the rest of the path. nextStop() is that rest point. For a
  /// path found invalid while it is being flown (a map update, a SLAM correction).
  void brake();
  /// Moves sim time on by dt (s).
  void advance(double dt);

  const MavState& state() const { return s_; }
  /// Where the MAV will next be at rest: the end of the segment it flies, or where it is.
  Vec3 nextStop() const;
  /// Resting with nothing left to fly or turn.
  bool idle() const;
  /// Flying a path segment (braking included), and braking (brake()).
  bool flying() const { return flying_; }
  bool braking() const { return braking_; }
  /// Body pose T_WB, and the camera's T_WC = T_WB T_BC.
  Transform bodyPose() const;
  Transform cameraPose() const;
  Transform T_BC() const;
  /// What is left of the path (from the current position), for display.
  std::vector<Vec3> remainingPath() const;
  const MavConfig& config() const { return cfg_; }

  /// Time to fly a polyline from rest to rest at every vertex with these limits (s).
  static double flightTime(const std::vector<Vec3>& path, double v_max, double a_max);

 private:
  void startSegment();
  MavConfig cfg_;
  MavState s_;
  std::deque<Vec3> pending_;  // vertices still to fly to (after the current segment's end)
  double goal_yaw_ = 0, pending_yaw_ = 0;
  bool has_pending_path_ = false;
  // The current segment.
  bool flying_ = false;
  Vec3 seg_a_ = Vec3::Zero(), seg_b_ = Vec3::Zero(), seg_dir_ = Vec3::Zero();
  double seg_len_ = 0, seg_t_ = 0, seg_T_ = 0, seg_vpeak_ = 0;
  // Braking: from seg_a_ at brake_v0_ along seg_dir_, decelerating at a_max to seg_b_.
  bool braking_ = false;
  double brake_v0_ = 0;
};

/// Distance travelled after time t on a rest-to-rest trapezoidal profile over length L
/// (peak speed vp), with its speed and acceleration.
void trapezoid(double L, double v_max, double a_max, double t, double& s, double& v, double& a);
/// Duration of that profile.
double trapezoidTime(double L, double v_max, double a_max);

/// The IMU along the executed flight: accelerometer and gyroscope in the IMU frame S (= B: x
/// forward, y left, z up, at the body centre), white noise and random-walk biases with the
/// simulator's densities (sim/imu.hpp): acc_S = R_WS^T (a_W - g_W) + b_a + n_a.
class ImuSynth {
 public:
  ImuSynth(double rate_hz, double gravity, double acc_noise, double gyr_noise, double acc_walk, double gyr_walk,
           std::uint64_t seed);
  /// One sample at the MAV's state.
  ImuSample sample(const MavState& s);
  double rate() const { return rate_; }

 private:
  double rate_, gravity_, acc_sigma_, gyr_sigma_, acc_walk_, gyr_walk_;
  Vec3 b_a_ = Vec3::Zero(), b_g_ = Vec3::Zero();
  std::uint64_t seed_, n_ = 0;
};

}  // namespace fa::explore
