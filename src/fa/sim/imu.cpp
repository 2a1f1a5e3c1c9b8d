#include "fa/sim/imu.hpp"

#include <cmath>
#include <random>

namespace fa::sim {

std::vector<ImuSample> simulateImu(const Trajectory& traj, const SimConfig& cfg, double t0, double t1, bool noisy,
                                   std::uint64_t seed, std::vector<ImuTruth>* biases) {
  std::vector<ImuSample> out;
  const double dt = 1.0 / cfg.imu_rate;
  std::mt19937_64 rng(seed ^ 0x1A2B3C4D5E6FULL);
  std::normal_distribution<double> n01(0.0, 1.0);
  auto gauss = [&] { return Vec3(n01(rng), n01(rng), n01(rng)); };
  ImuTruth bias;
  if (noisy) {
    bias.acc_bias = gauss() * cfg.acc_bias_init;
    bias.gyr_bias = gauss() * cfg.gyr_bias_init;
  }
  const long n = long(std::floor((t1 - t0) / dt + 1e-9));
  out.reserve(n + 1);
  for (long k = 0; k <= n; ++k) {
    const double t = t0 + k * dt;
    const auto st = traj.state(t);
    ImuSample s = idealImu(t, st.T_WS.linear(), st.a_W, st.omega_S, cfg.gravity);
    if (noisy) {
      s.acc_S += bias.acc_bias + gauss() * (cfg.acc_noise * std::sqrt(cfg.imu_rate));
      s.gyr_S += bias.gyr_bias + gauss() * (cfg.gyr_noise * std::sqrt(cfg.imu_rate));
      if (biases) biases->push_back(bias);
      bias.acc_bias += gauss() * (cfg.acc_bias_walk * std::sqrt(dt));
      bias.gyr_bias += gauss() * (cfg.gyr_bias_walk * std::sqrt(dt));
    } else if (biases) {
      biases->push_back(bias);
    }
    out.push_back(s);
  }
  return out;
}

namespace {
Mat3 expSO3(const Vec3& w) {
  const double a = w.norm();
  if (a < 1e-12) return Mat3::Identity();
  return Eigen::AngleAxisd(a, w / a).toRotationMatrix();
}
}  // namespace

std::vector<Transform> integrateImu(const std::vector<ImuSample>& samples, const Transform& T_WS0, const Vec3& v_W0,
                                    double gravity) {
  std::vector<Transform> poses;
  if (samples.empty()) return poses;
  poses.reserve(samples.size());
  Mat3 R = T_WS0.linear();
  Vec3 p = T_WS0.translation(), v = v_W0;
  const Vec3 g_W(0, 0, -gravity);
  poses.push_back(T_WS0);
  for (std::size_t k = 0; k + 1 < samples.size(); ++k) {
    const double dt = samples[k + 1].timestamp - samples[k].timestamp;
    const Vec3 w = 0.5 * (samples[k].gyr_S + samples[k + 1].gyr_S);
    const Mat3 R_next = R * expSO3(w * dt);
    const Vec3 a0 = R * samples[k].acc_S + g_W, a1 = R_next * samples[k + 1].acc_S + g_W;
    const Vec3 a = 0.5 * (a0 + a1);
    p += v * dt + 0.5 * a * dt * dt;
    v += a * dt;
    R = R_next;
    poses.push_back(makeTransform(R, p));
  }
  return poses;
}

}  // namespace fa::sim
