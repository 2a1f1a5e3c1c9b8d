#include "fa/slam/pose_graph.hpp"

#include <chrono>
#include <stdexcept>

#include <ceres/ceres.h>
#include <fmt/format.h>

namespace fa::slam {
namespace {

/// E = T_ij_measured^-1 T_i^-1 T_j, as (translation / sigma_t, 2 vec(q) / sigma_r).
struct RelativePoseError {
  Eigen::Quaterniond q_ij_inv;
  Eigen::Vector3d t_ij;
  double inv_sigma_t, inv_sigma_r;

  RelativePoseError(const Transform& T_ij, double sigma_t, double sigma_r)
      : q_ij_inv(Eigen::Quaterniond(T_ij.linear()).conjugate()), t_ij(T_ij.translation()), inv_sigma_t(1 / sigma_t),
        inv_sigma_r(1 / sigma_r) {}

  template <class T>
  bool operator()(const T* q_i_, const T* t_i_, const T* q_j_, const T* t_j_, T* r) const {
    const Eigen::Map<const Eigen::Quaternion<T>> q_i(q_i_), q_j(q_j_);
    const Eigen::Map<const Eigen::Matrix<T, 3, 1>> t_i(t_i_), t_j(t_j_);
    const Eigen::Quaternion<T> q_i_inv = q_i.conjugate();
    // The estimate T_i^-1 T_j, then the error against the measurement.
    const Eigen::Quaternion<T> q_est = q_i_inv * q_j;
    const Eigen::Matrix<T, 3, 1> t_est = q_i_inv * (t_j - t_i);
    const Eigen::Quaternion<T> m = q_ij_inv.cast<T>();
    Eigen::Quaternion<T> dq = m * q_est;
    const Eigen::Matrix<T, 3, 1> dt = m * (t_est - t_ij.cast<T>());
    const T s = dq.w() < T(0) ? T(-2) : T(2);  // the shorter of q and -q
    for (int k = 0; k < 3; ++k) {
      r[k] = dt[k] * T(inv_sigma_t);
      r[3 + k] = s * dq.vec()[k] * T(inv_sigma_r);
    }
    return true;
  }
};

}  // namespace

void toParameters(const Transform& T, double* q, double* t) {
  const Eigen::Quaterniond qq(T.linear());
  q[0] = qq.x(), q[1] = qq.y(), q[2] = qq.z(), q[3] = qq.w();
  for (int k = 0; k < 3; ++k) t[k] = T.translation()[k];
}

Transform fromParameters(const double* q, const double* t) {
  const Eigen::Quaterniond qq(q[3], q[0], q[1], q[2]);
  return makeTransform(qq.normalized().toRotationMatrix(), Vec3(t[0], t[1], t[2]));
}

void PoseGraph::addNode(std::uint64_t id, const Transform& T_WK) {
  if (nodes_.count(id)) throw std::invalid_argument(fmt::format("PoseGraph::addNode: keyframe {} exists", id));
  Node n;
  toParameters(T_WK, n.q, n.t);
  nodes_.emplace(id, n);
}

void PoseGraph::setPose(std::uint64_t id, const Transform& T_WK) {
  const auto it = nodes_.find(id);
  if (it == nodes_.end()) throw std::invalid_argument(fmt::format("PoseGraph::setPose: keyframe {} is not in the graph", id));
  toParameters(T_WK, it->second.q, it->second.t);
}

bool PoseGraph::setOdometryMeasurement(std::uint64_t from, std::uint64_t to, const Transform& T_from_to) {
  for (auto it = edges_.rbegin(); it != edges_.rend(); ++it)  // recent edges are at the back
    if (!it->loop && it->from == from && it->to == to) {
      it->T_from_to = T_from_to;
      return true;
    }
  return false;
}

void PoseGraph::addEdge(const PoseGraphEdge& e) {
  if (!nodes_.count(e.from) || !nodes_.count(e.to))
    throw std::invalid_argument(fmt::format("PoseGraph::addEdge: keyframe {} or {} is not in the graph", e.from, e.to));
  if (!(e.sigma_t > 0 && e.sigma_r > 0)) throw std::invalid_argument("PoseGraph::addEdge: sigmas must be positive");
  edges_.push_back(e);
}

PoseGraphSummary PoseGraph::optimise(int max_iterations) {
  const auto t0 = std::chrono::steady_clock::now();
  PoseGraphSummary out;
  if (nodes_.size() < 2 || edges_.empty()) return out;
  ceres::Problem::Options po;
  po.manifold_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  po.loss_function_ownership = ceres::DO_NOT_TAKE_OWNERSHIP;
  ceres::Problem problem(po);
  ceres::EigenQuaternionManifold quaternion;
  ceres::CauchyLoss loop_loss(1.0);
  for (auto& [id, n] : nodes_) {
    problem.AddParameterBlock(n.q, 4, &quaternion);
    problem.AddParameterBlock(n.t, 3);
  }
  for (const PoseGraphEdge& e : edges_) {
    Node &a = nodes_.at(e.from), &b = nodes_.at(e.to);
    auto* cost = new ceres::AutoDiffCostFunction<RelativePoseError, 6, 4, 3, 4, 3>(
        new RelativePoseError(e.T_from_to, e.sigma_t, e.sigma_r));
    problem.AddResidualBlock(cost, e.loop ? &loop_loss : nullptr, a.q, a.t, b.q, b.t);
  }
  Node& first = nodes_.begin()->second;
  problem.SetParameterBlockConstant(first.q);
  problem.SetParameterBlockConstant(first.t);
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  so.max_num_iterations = max_iterations;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
  out.iterations = int(summary.iterations.size());
  out.initial_cost = summary.initial_cost;
  out.final_cost = summary.final_cost;
  out.usable = summary.IsSolutionUsable();
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

Transform PoseGraph::pose(std::uint64_t id) const {
  const auto it = nodes_.find(id);
  if (it == nodes_.end()) throw std::invalid_argument(fmt::format("PoseGraph::pose: keyframe {} is not in the graph", id));
  return fromParameters(it->second.q, it->second.t);
}

std::map<std::uint64_t, Transform> PoseGraph::poses() const {
  std::map<std::uint64_t, Transform> out;
  for (const auto& [id, n] : nodes_) out.emplace(id, fromParameters(n.q, n.t));
  return out;
}

double PoseGraph::cost() const {
  double sum = 0;
  for (const PoseGraphEdge& e : edges_) {
    const Node &a = nodes_.at(e.from), &b = nodes_.at(e.to);
    double r[6];
    RelativePoseError(e.T_from_to, e.sigma_t, e.sigma_r)(a.q, a.t, b.q, b.t, r);
    for (double x : r) sum += x * x;
  }
  return sum;
}

}  // namespace fa::slam
