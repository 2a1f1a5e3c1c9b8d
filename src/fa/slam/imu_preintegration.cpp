#include "fa/slam/imu_preintegration.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace fa::slam {

Mat3 hatSO3(const Vec3& v) {
  Mat3 m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

Mat3 expSO3(const Vec3& phi) {
  const double theta = phi.norm();
  if (theta < 1e-10) return Mat3::Identity() + hatSO3(phi);
  return Eigen::AngleAxisd(theta, phi / theta).toRotationMatrix();
}

Mat3 rightJacobianSO3(const Vec3& phi) {
  const double theta = phi.norm();
  const Mat3 H = hatSO3(phi);
  if (theta < 1e-5) return Mat3::Identity() - 0.5 * H + H * H / 6.0;
  const double t2 = theta * theta;
  return Mat3::Identity() - (1 - std::cos(theta)) / t2 * H + (theta - std::sin(theta)) / (t2 * theta) * H * H;
}

ImuPreintegration preintegrateImu(const std::vector<ImuSample>& samples, double t0, double t1, const Vec3& b_g, const Vec3& b_a,
                                  const ImuNoise& noise) {
  ImuPreintegration p;
  p.t0 = t0, p.t1 = t1, p.bias = b_g, p.acc_bias = b_a;
  if (samples.empty() || !(t1 > t0)) return p;
  const bool with_cov = noise.gyr > 0 || noise.acc > 0;
  Mat9 A = Mat9::Identity();
  // One step of dt with the bias-free rate w and specific force a.
  auto integrate = [&](double dt, const Vec3& w, const Vec3& a) {
    const double dt2 = dt * dt;
    const Vec3 phi = w * dt;
    const Mat3 step = expSO3(phi), half = expSO3(0.5 * phi);
    const Mat3 R_mid = p.dR * half;  // the rotation at the middle of the step
    const Mat3 J_mid = half.transpose() * p.J_bg - rightJacobianSO3(0.5 * phi) * (0.5 * dt);
    const Vec3 Ra = R_mid * a;
    const Mat3 Rha = R_mid * hatSO3(a);
    if (with_cov) {  // Forster (62)-(63): A for (dtheta, dv, dp), then the noise of this step
      // dtheta perturbs dR, the start of the step: at the middle it is half^T dtheta.
      const Mat3 Rha_start = Rha * half.transpose();
      A.setIdentity();
      A.block<3, 3>(0, 0) = step.transpose();
      A.block<3, 3>(3, 0) = -Rha_start * dt;
      A.block<3, 3>(6, 0) = -0.5 * Rha_start * dt2;
      A.block<3, 3>(6, 3) = Mat3::Identity() * dt;
      Eigen::Matrix<double, 9, 3> Bg = Eigen::Matrix<double, 9, 3>::Zero(), Ba = Eigen::Matrix<double, 9, 3>::Zero();
      Bg.block<3, 3>(0, 0) = rightJacobianSO3(phi) * dt;
      Ba.block<3, 3>(3, 0) = R_mid * dt;
      Ba.block<3, 3>(6, 0) = 0.5 * R_mid * dt2;
      // Discrete white noise: variance density^2 / dt per sample interval.
      p.cov = A * p.cov * A.transpose() + (noise.gyr * noise.gyr / dt) * Bg * Bg.transpose() +
              (noise.acc * noise.acc / dt) * Ba * Ba.transpose();
    }
    p.dp += p.dv * dt + 0.5 * Ra * dt2;
    p.dv += Ra * dt;
    p.J_p_ba += p.J_v_ba * dt - 0.5 * R_mid * dt2;
    p.J_p_bg += p.J_v_bg * dt - 0.5 * Rha * J_mid * dt2;
    p.J_v_ba -= R_mid * dt;
    p.J_v_bg -= Rha * J_mid * dt;
    p.J_bg = step.transpose() * p.J_bg - rightJacobianSO3(phi) * dt;
    p.dR = p.dR * step;
    ++p.samples;
  };
  // The sample that holds at t0: the last one at or before t0; when all come after t0, the
  // first one is held back to t0 (a gap).
  auto it = std::upper_bound(samples.begin(), samples.end(), t0, [](double t, const ImuSample& s) { return t < s.timestamp; });
  if (it != samples.begin()) {
    --it;
  } else {
    const double b0 = std::min(t1, it->timestamp);
    p.max_gap = b0 - t0;
    integrate(b0 - t0, it->gyr_S - b_g, it->acc_S - b_a);
  }
  for (; it != samples.end(); ++it) {
    const bool last = std::next(it) == samples.end();
    const double a0 = std::max(t0, it->timestamp);
    const double b0 = std::min(t1, last ? t1 : std::next(it)->timestamp);
    if (a0 >= t1) break;
    if (b0 <= a0) continue;
    // The stretch between this sample and the next (or t1 after the last): a dropout shows here.
    p.max_gap = std::max(p.max_gap, (last ? t1 : std::next(it)->timestamp) - it->timestamp);
    // The rate and specific force over [t_k, t_k+1]: the means of its two samples (midpoint
    // rule); after the last sample, its values.
    if (last)
      integrate(b0 - a0, it->gyr_S - b_g, it->acc_S - b_a);
    else
      integrate(b0 - a0, 0.5 * (it->gyr_S + std::next(it)->gyr_S) - b_g, 0.5 * (it->acc_S + std::next(it)->acc_S) - b_a);
  }
  // Keep dR a rotation after many products.
  const Eigen::Quaterniond q(p.dR);
  p.dR = q.normalized().toRotationMatrix();
  return p;
}

ImuState predictImu(const ImuState& i, const ImuPreintegration& p, const Vec3& g_W) {
  const double dt = p.dt();
  const Mat3 R_i = i.T_WS.linear();
  ImuState j;
  j.T_WS = makeTransform(R_i * p.dR, i.T_WS.translation() + i.v_W * dt + 0.5 * g_W * dt * dt + R_i * p.dp);
  j.v_W = i.v_W + g_W * dt + R_i * p.dv;
  return j;
}

InertialInit initialiseInertial(const std::vector<Transform>& T_WS, const std::vector<ImuPreintegration>& links, double gravity,
                                double max_gravity_error) {
  InertialInit out;
  const std::size_t n = links.size();
  if (n < 2 || T_WS.size() != n + 1) return out;
  for (const auto& l : links)
    if (!(l.dt() > 1e-6)) return out;  // a link without time constrains nothing (and divides by it)
  // Unknowns (v_0 .. v_n, g); rows: per link 3 velocity and 3 position equations (the
  // position rows divided by dt, to be in m/s as the velocity rows are).
  auto solve = [&](const Vec3* g_fixed, Eigen::VectorXd& x) {
    const int cols = int(3 * (n + 1)) + (g_fixed ? 0 : 3);
    Eigen::MatrixXd A = Eigen::MatrixXd::Zero(int(6 * n), cols);
    Eigen::VectorXd b(int(6 * n));
    const int gc = int(3 * (n + 1));
    for (std::size_t k = 0; k < n; ++k) {
      const double dt = links[k].dt();
      const Mat3 R = T_WS[k].linear();
      const Vec3 dp_W = T_WS[k + 1].translation() - T_WS[k].translation();
      const int r = int(6 * k), vi = int(3 * k), vj = int(3 * (k + 1));
      // v_j - v_i - g dt = R dv
      A.block<3, 3>(r, vj) = Mat3::Identity();
      A.block<3, 3>(r, vi) = -Mat3::Identity();
      Vec3 bv = R * links[k].dv;
      // (p_j - p_i - v_i dt - 1/2 g dt^2) / dt = R dp / dt
      A.block<3, 3>(r + 3, vi) = -Mat3::Identity();
      Vec3 bp = (R * links[k].dp - dp_W) / dt;
      if (g_fixed) {
        bv += *g_fixed * dt;
        bp += 0.5 * *g_fixed * dt;
      } else {
        A.block<3, 3>(r, gc) = -Mat3::Identity() * dt;
        A.block<3, 3>(r + 3, gc) = -Mat3::Identity() * (0.5 * dt);
      }
      b.segment<3>(r) = bv;
      b.segment<3>(r + 3) = bp;
    }
    x = A.colPivHouseholderQr().solve(b);
    const Eigen::VectorXd res = A * x - b;
    double sv = 0, sp = 0;
    for (std::size_t k = 0; k < n; ++k)
      sv += res.segment<3>(int(6 * k)).squaredNorm(), sp += (res.segment<3>(int(6 * k + 3)) * links[k].dt()).squaredNorm();
    out.rms_velocity = std::sqrt(sv / double(n)), out.rms_position = std::sqrt(sp / double(n));
  };
  Eigen::VectorXd x;
  solve(nullptr, x);
  const Vec3 g = x.tail<3>();
  out.gravity_unconstrained = g.norm();
  if (!(std::abs(out.gravity_unconstrained - gravity) <= max_gravity_error * gravity)) return out;
  out.g_W = g.normalized() * gravity;
  solve(&out.g_W, x);
  out.v_W.resize(n + 1);
  for (std::size_t k = 0; k <= n; ++k) out.v_W[k] = x.segment<3>(int(3 * k));
  out.ok = true;
  return out;
}

}  // namespace fa::slam
