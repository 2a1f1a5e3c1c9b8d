#include "fa/explore/mav.hpp"

#include <cmath>
#include <random>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/sim/imu.hpp"

namespace fa::explore {

namespace {
double wrapPi(double a) { return std::remainder(a, 2 * M_PI); }
}  // namespace

void MavConfig::validate() const {
  if (!(v_max > 0) || !(a_max > 0) || !(yaw_rate_max > 0)) throw std::invalid_argument("mav.v_max, a_max and yaw_rate_max must be positive");
  if (!(radius > 0)) throw std::invalid_argument("mav.radius must be positive");
  if (!(safety_margin >= 0) || !(slam_clearance >= 0)) throw std::invalid_argument("mav.safety_margin and slam_clearance must be >= 0");
  if (!(camera_rate_hz > 0) || !(slam_camera_rate_hz > 0)) throw std::invalid_argument("mav camera rates must be positive");
  if (!(z_max >= z_min)) throw std::invalid_argument("mav.z_max must be >= mav.z_min");
}

double trapezoidTime(double L, double v_max, double a_max) {
  if (L <= 0) return 0;
  const double d_acc = v_max * v_max / a_max;  // accelerate + brake at full speed
  if (L <= d_acc) return 2 * std::sqrt(L / a_max);
  return 2 * v_max / a_max + (L - d_acc) / v_max;
}

void trapezoid(double L, double v_max, double a_max, double t, double& s, double& v, double& a) {
  const double T = trapezoidTime(L, v_max, a_max);
  const double vp = std::min(v_max, std::sqrt(L * a_max));
  const double ta = vp / a_max;  // accelerating phase
  t = std::clamp(t, 0.0, T);
  if (t < ta) {
    s = 0.5 * a_max * t * t, v = a_max * t, a = a_max;
  } else if (t < T - ta) {
    s = 0.5 * a_max * ta * ta + vp * (t - ta), v = vp, a = 0;
  } else {
    const double r = T - t;
    s = L - 0.5 * a_max * r * r, v = a_max * r, a = r > 0 ? -a_max : 0;
  }
}

double Mav::flightTime(const std::vector<Vec3>& path, double v_max, double a_max) {
  double T = 0;
  for (std::size_t i = 1; i < path.size(); ++i) T += trapezoidTime((path[i] - path[i - 1]).norm(), v_max, a_max);
  return T;
}

Mav::Mav(const MavConfig& cfg, const Vec3& p0_W, double yaw0) : cfg_(cfg) {
  cfg_.validate();
  s_.p_W = p0_W;
  s_.yaw = goal_yaw_ = wrapPi(yaw0);
}

Vec3 Mav::nextStop() const { return flying_ ? seg_b_ : s_.p_W; }

bool Mav::idle() const {
  return !flying_ && pending_.empty() && !has_pending_path_ && std::abs(wrapPi(goal_yaw_ - s_.yaw)) < 1e-6;
}

void Mav::setPath(const std::vector<Vec3>& path_W, double goal_yaw) {
  if (path_W.empty() || (path_W.front() - nextStop()).norm() > 0.01)
    throw std::invalid_argument(fmt::format("Mav::setPath: the path must start where the MAV next rests ({:.3f} {:.3f} {:.3f})",
                                            nextStop().x(), nextStop().y(), nextStop().z()));
  pending_.assign(path_W.begin() + 1, path_W.end());
  pending_yaw_ = wrapPi(goal_yaw);
  has_pending_path_ = true;
  if (!flying_) startSegment();
}

void Mav::stopAtNextVertex() {
  pending_.clear();
  has_pending_path_ = false;
  goal_yaw_ = s_.yaw;
}

void Mav::brake() {
  stopAtNextVertex();
  if (!flying_ || braking_) return;
  double s, v, a;
  trapezoid(seg_len_, cfg_.v_max, cfg_.a_max, seg_t_, s, v, a);
  // The trapezoid brakes at a_max from any speed it reaches with at least v^2 / (2 a_max)
  // left, so the rest point is never past the segment's end.
  const double d = std::min(v * v / (2 * cfg_.a_max), seg_len_ - s);
  seg_a_ = s_.p_W;
  seg_b_ = s_.p_W + d * seg_dir_;
  seg_len_ = d;
  seg_t_ = 0;
  seg_T_ = v / cfg_.a_max;
  brake_v0_ = v;
  braking_ = true;
  if (d <= 1e-12) {  // already at rest (the segment's start or end)
    s_.p_W = seg_b_;
    s_.v_W.setZero();
    s_.a_W.setZero();
    flying_ = braking_ = false;
  }
}

void Mav::startSegment() {
  braking_ = false;
  if (has_pending_path_) {
    goal_yaw_ = pending_yaw_;
    has_pending_path_ = false;
  }
  flying_ = false;
  while (!pending_.empty()) {
    seg_a_ = s_.p_W;
    seg_b_ = pending_.front();
    pending_.pop_front();
    seg_len_ = (seg_b_ - seg_a_).norm();
    if (seg_len_ < 1e-9) continue;
    seg_dir_ = (seg_b_ - seg_a_) / seg_len_;
    seg_t_ = 0;
    seg_T_ = trapezoidTime(seg_len_, cfg_.v_max, cfg_.a_max);
    flying_ = true;
    return;
  }
}

void Mav::advance(double dt) {
  s_.t += dt;
  // Yaw: constant rate towards the goal, the shorter way round.
  const double dyaw = wrapPi(goal_yaw_ - s_.yaw);
  const double step = std::min(std::abs(dyaw), cfg_.yaw_rate_max * dt);
  s_.yaw_rate = dt > 0 && std::abs(dyaw) > 1e-9 ? std::copysign(step / dt, dyaw) : 0.0;
  s_.yaw = wrapPi(s_.yaw + std::copysign(step, dyaw));
  if (!flying_) {
    s_.v_W.setZero();
    s_.a_W.setZero();
    return;
  }
  seg_t_ += dt;
  double s, v, a;
  if (braking_) {
    const double t = std::min(seg_t_, seg_T_);
    s = std::min(seg_len_, brake_v0_ * t - 0.5 * cfg_.a_max * t * t), v = brake_v0_ - cfg_.a_max * t, a = t < seg_T_ ? -cfg_.a_max : 0;
  } else {
    trapezoid(seg_len_, cfg_.v_max, cfg_.a_max, seg_t_, s, v, a);
  }
  s_.p_W = seg_a_ + s * seg_dir_;
  s_.v_W = v * seg_dir_;
  s_.a_W = a * seg_dir_;
  if (seg_t_ >= seg_T_) {
    s_.p_W = seg_b_;
    s_.v_W.setZero();
    s_.a_W.setZero();
    startSegment();
  }
}

Transform Mav::bodyPose() const {
  return makeTransform(Eigen::AngleAxisd(s_.yaw, Vec3::UnitZ()).toRotationMatrix(), s_.p_W);
}

Transform Mav::T_BC() const {
  // Camera (OpenCV: x right, y down, z forward) looking along B's x axis, pitched about B's y.
  Mat3 R_BC0;
  R_BC0 << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  const double pitch = cfg_.pitch_deg * M_PI / 180;
  const Mat3 R_pitch = Eigen::AngleAxisd(-pitch, Vec3::UnitY()).toRotationMatrix();  // nose down for negative pitch
  return makeTransform(R_pitch * R_BC0, Vec3::Zero());
}

Transform Mav::cameraPose() const { return bodyPose() * T_BC(); }

std::vector<Vec3> Mav::remainingPath() const {
  std::vector<Vec3> out{s_.p_W};
  if (flying_) out.push_back(seg_b_);
  out.insert(out.end(), pending_.begin(), pending_.end());
  return out;
}

ImuSynth::ImuSynth(double rate_hz, double gravity, double acc_noise, double gyr_noise, double acc_walk, double gyr_walk,
                   std::uint64_t seed)
    : rate_(rate_hz), gravity_(gravity), acc_sigma_(acc_noise * std::sqrt(rate_hz)), gyr_sigma_(gyr_noise * std::sqrt(rate_hz)),
      acc_walk_(acc_walk / std::sqrt(rate_hz)), gyr_walk_(gyr_walk / std::sqrt(rate_hz)), seed_(seed) {}

ImuSample ImuSynth::sample(const MavState& s) {
  // A counter-based stream (seed, sample number): the same flight gives the same samples.
  std::mt19937_64 rng(seed_ * 0x9E3779B97F4A7C15ull + (n_++));
  std::normal_distribution<double> N(0, 1);
  auto gauss3 = [&] { return Vec3(N(rng), N(rng), N(rng)); };
  b_a_ += acc_walk_ * gauss3();
  b_g_ += gyr_walk_ * gauss3();
  // The simulator's IMU model (sim/imu.hpp) on the MAV's state: S = the body (yaw only).
  ImuSample out = sim::idealImu(s.t, Eigen::AngleAxisd(s.yaw, Vec3::UnitZ()).toRotationMatrix(), s.a_W, Vec3(0, 0, s.yaw_rate), gravity_);
  out.acc_S = out.acc_S + b_a_ + acc_sigma_ * gauss3();
  out.gyr_S = out.gyr_S + b_g_ + gyr_sigma_ * gauss3();
  return out;
}

}  // namespace fa::explore
