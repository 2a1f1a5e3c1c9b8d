#include "fa/eval/trajectory_eval.hpp"

#include <optional>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <Eigen/Geometry>
#include <fmt/format.h>

#include "fa/core/error.hpp"
#include "fa/dataset/dataset.hpp"
#include "fa/dataset/trajectory_io.hpp"

namespace fa::eval {
namespace {

/// Index pairs (estimate, ground truth) of matched poses, in estimate order.
std::vector<std::pair<std::size_t, std::size_t>> match(const Trajectory& est, const Trajectory& gt, double max_dt) {
  std::vector<std::pair<std::size_t, std::size_t>> pairs;
  if (est.timestamps.empty() || gt.timestamps.empty()) {
    // By index: only meaningful when both list the same frames.
    if (est.T_WC.size() != gt.T_WC.size())
      throw std::invalid_argument(fmt::format("evaluateTrajectory: without timestamps on both sides poses are matched by index, "
                                              "but the estimate has {} and the ground truth {}",
                                              est.T_WC.size(), gt.T_WC.size()));
    for (std::size_t i = 0; i < est.T_WC.size(); ++i) pairs.emplace_back(i, i);
    return pairs;
  }
  // Ground-truth indices sorted by time; nearest neighbour by binary search.
  std::vector<std::size_t> order(gt.timestamps.size());
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return gt.timestamps[a] < gt.timestamps[b]; });
  std::vector<bool> used(order.size(), false);
  for (std::size_t i = 0; i < est.T_WC.size(); ++i) {
    const double t = est.timestamps[i];
    const auto it = std::lower_bound(order.begin(), order.end(), t, [&](std::size_t k, double v) { return gt.timestamps[k] < v; });
    // The nearest unused pose within max_dt, searching outwards on both sides.
    std::size_t best = order.size();
    double best_dt = max_dt;
    for (std::size_t pos = std::size_t(it - order.begin()); pos < order.size(); ++pos) {
      const double dt = gt.timestamps[order[pos]] - t;
      if (dt > best_dt) break;
      if (!used[pos]) {
        best = pos, best_dt = dt;
        break;
      }
    }
    for (std::size_t pos = std::size_t(it - order.begin()); pos-- > 0;) {
      const double dt = t - gt.timestamps[order[pos]];
      if (dt > best_dt) break;
      if (!used[pos]) {
        if (dt < best_dt || best == order.size()) best = pos, best_dt = dt;
        break;
      }
    }
    if (best == order.size()) continue;
    used[best] = true;
    pairs.emplace_back(i, order[best]);
  }
  return pairs;
}

double rmse(const std::vector<double>& e) {
  double s = 0;
  for (double v : e) s += v * v;
  return e.empty() ? 0 : std::sqrt(s / double(e.size()));
}

}  // namespace

TrajectoryErrors evaluateTrajectory(const Trajectory& est, const Trajectory& gt, const TrajectoryEvalConfig& cfg) {
  for (const Trajectory* t : {&est, &gt})
    if (!t->timestamps.empty() && t->timestamps.size() != t->T_WC.size())
      throw std::invalid_argument("evaluateTrajectory: timestamps and poses differ in number");
  if (cfg.rpe_delta < 1) throw std::invalid_argument("evaluateTrajectory: rpe_delta must be >= 1");
  const auto pairs = match(est, gt, cfg.max_dt);
  TrajectoryErrors r;
  r.estimated = est.T_WC.size(), r.ground_truth = gt.T_WC.size(), r.matched = pairs.size();
  if (pairs.size() < 3)
    throw std::invalid_argument(fmt::format("evaluateTrajectory: only {} of {} estimated poses match the ground truth "
                                            "(need 3; timestamps within {} s, or equal counts for untimed files)",
                                            pairs.size(), est.T_WC.size(), cfg.max_dt));
  Eigen::Matrix3Xd P(3, pairs.size()), Q(3, pairs.size());  // estimate, ground truth positions
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    P.col(Eigen::Index(k)) = est.T_WC[pairs[k].first].translation();
    Q.col(Eigen::Index(k)) = gt.T_WC[pairs[k].second].translation();
  }
  if (std::size_t(cfg.rpe_delta) >= pairs.size())
    throw std::invalid_argument(fmt::format("evaluateTrajectory: the RPE delta ({} frames) is not below the {} matched poses",
                                            cfg.rpe_delta, pairs.size()));
  if ((P.colwise() - P.rowwise().mean()).squaredNorm() < 1e-12 * double(pairs.size()))
    throw std::invalid_argument("evaluateTrajectory: the estimated positions do not move; no alignment is defined");
  // Least-squares alignments (Umeyama 1991; Horn's closed form without scale).
  const Mat4 A_se3 = Eigen::umeyama(P, Q, false), A_sim3 = Eigen::umeyama(P, Q, true);
  r.T_gt_est = fromMatrix(A_se3);
  r.S_gt_est = A_sim3;
  std::vector<double> e_se3(pairs.size()), e_sim3(pairs.size());
  for (std::size_t k = 0; k < pairs.size(); ++k) {
    const Eigen::Vector4d p(P(0, Eigen::Index(k)), P(1, Eigen::Index(k)), P(2, Eigen::Index(k)), 1.0);
    e_se3[k] = ((A_se3 * p).head<3>() - Q.col(Eigen::Index(k))).norm();
    e_sim3[k] = ((A_sim3 * p).head<3>() - Q.col(Eigen::Index(k))).norm();
  }
  r.sim3_scale = A_sim3.block<3, 3>(0, 0).determinant() > 0 ? std::cbrt(A_sim3.block<3, 3>(0, 0).determinant()) : 0;
  r.ate_rmse_m = rmse(e_se3);
  r.ate_sim3_rmse_m = rmse(e_sim3);
  std::vector<double> sorted = e_se3;
  std::sort(sorted.begin(), sorted.end());
  r.ate_median_m = sorted[sorted.size() / 2];
  r.ate_max_m = sorted.back();
  for (double v : e_se3) r.ate_mean_m += v / double(e_se3.size());
  // Relative pose error over matched pairs delta apart.
  std::vector<double> rpe_t;
  double rot_sum = 0;
  const std::size_t d = std::size_t(cfg.rpe_delta);
  for (std::size_t k = 0; k + d < pairs.size(); ++k) {
    const Transform dQ = gt.T_WC[pairs[k].second].inverse() * gt.T_WC[pairs[k + d].second];
    const Transform dP = est.T_WC[pairs[k].first].inverse() * est.T_WC[pairs[k + d].first];
    const Transform E = dQ.inverse() * dP;
    rpe_t.push_back(E.translation().norm());
    rot_sum += Eigen::AngleAxisd(E.linear()).angle() * 180.0 / M_PI;
  }
  r.rpe_trans_m = rmse(rpe_t);
  r.rpe_rot_deg = rpe_t.empty() ? 0 : rot_sum / double(rpe_t.size());
  for (std::size_t k = 1; k < pairs.size(); ++k)
    r.path_length_m += (gt.T_WC[pairs[k].second].translation() - gt.T_WC[pairs[k - 1].second].translation()).norm();
  return r;
}

double spanError(const Trajectory& est, const Trajectory& gt, std::size_t a, std::size_t b, const TrajectoryEvalConfig& cfg) {
  std::optional<std::size_t> ga, gb;
  for (const auto& [e, g] : match(est, gt, cfg.max_dt)) {
    if (e == a) ga = g;
    if (e == b) gb = g;
  }
  if (!ga || !gb)
    throw std::invalid_argument(fmt::format("spanError: estimated pose {} or {} has no ground-truth match (the estimate has {})", a, b,
                                            est.T_WC.size()));
  const Vec3 e = (est.T_WC[a].inverse() * est.T_WC[b]).translation();
  const Vec3 g = (gt.T_WC[*ga].inverse() * gt.T_WC[*gb]).translation();
  return (e - g).norm();
}

Trajectory readTrajectory(const std::filesystem::path& path, const dataset::DatasetConfig& cfg) {
  namespace fs = std::filesystem;
  Trajectory t;
  if (fs::is_directory(path)) {
    const auto ds = dataset::openDataset(path, cfg);
    for (std::size_t i = 0; i < ds->size(); ++i)
      if (const auto T = ds->pose(i)) {
        t.T_WC.push_back(*T);
        t.timestamps.push_back(ds->timestamp(i));
      }
    if (t.T_WC.empty()) throw InputError(path, "the dataset has no poses");
    return t;
  }
  std::ifstream in(path);
  if (!in) throw InputError(path, "cannot open the trajectory file");
  // The first pose line tells the format: 8 numbers (TUM) or 16 (Replica).
  std::string line;
  std::size_t numbers = 0;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream ls(line);
    std::string tok;
    while (ls >> tok) ++numbers;
    if (numbers) break;
  }
  if (numbers == 8) {
    for (const auto& p : dataset::readTumTrajectory(path)) {
      t.T_WC.push_back(p.T_WC);
      t.timestamps.push_back(p.timestamp);
    }
  } else if (numbers == 16) {
    t.T_WC = dataset::readReplicaTrajectory(path);
  } else {
    throw InputError(path, numbers == 0 ? "no poses in the trajectory file"
                                        : fmt::format("the first pose line has {} numbers: neither TUM (8) nor Replica (16)", numbers));
  }
  if (t.T_WC.empty()) throw InputError(path, "no poses in the trajectory file");
  return t;
}

Eigen::Matrix4d alignSim3WithAxes(const std::vector<Transform>& est, const std::vector<Transform>& gt) {
  if (est.size() != gt.size() || est.empty())
    throw std::invalid_argument("alignSim3WithAxes: needs as many estimated as ground-truth poses, at least one");
  Eigen::Matrix3Xd P(3, 4 * est.size()), Q(3, 4 * est.size());
  for (std::size_t i = 0; i < est.size(); ++i)
    for (int k = 0; k < 4; ++k) {
      const Vec3 offset = k == 0 ? Vec3::Zero() : Vec3(Vec3::Unit(k - 1));
      P.col(Eigen::Index(4 * i + std::size_t(k))) = est[i] * offset;
      Q.col(Eigen::Index(4 * i + std::size_t(k))) = gt[i] * offset;
    }
  return Eigen::umeyama(P, Q, true);
}

}  // namespace fa::eval
