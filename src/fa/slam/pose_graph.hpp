#pragma once
// The keyframe pose graph of the SLAM backend (issue 6), optimised with Ceres.
//
// Nodes are keyframe poses T_WK (kept forever); an edge (i, j) measures the relative pose
// T_KiKj. The residual of an edge is the error of the estimate against the measurement,
// E = T_KiKj_measured^-1 (T_WKi^-1 T_WKj), as 6 numbers: E's translation over sigma_t and twice
// the vector part of E's rotation quaternion (the rotation angle, for small errors) over
// sigma_r. The first node is held fixed (it defines W). Loop edges get a Cauchy loss, so that
// one wrong closure cannot drag the whole graph.
#include <cstdint>
#include <map>
#include <vector>

#include "fa/core/transform.hpp"

namespace fa::slam {

/// A pose as Ceres' parameter blocks: Eigen quaternion coefficients (x, y, z, w) and a
/// translation, and back (the quaternion normalised).
void toParameters(const Transform& T, double* q, double* t);
Transform fromParameters(const double* q, const double* t);

struct PoseGraphEdge {
  std::uint64_t from = 0, to = 0;
  Transform T_from_to = Transform::Identity();  ///< measured T_KfromKto
  double sigma_t = 0.01;  ///< m
  double sigma_r = 0.005; ///< rad
  bool loop = false;
};

struct PoseGraphSummary {
  int iterations = 0;
  double initial_cost = 0, final_cost = 0;
  double ms = 0;
  bool usable = false;  ///< Ceres returned a usable solution
};

class PoseGraph {
 public:
  /// Adds a keyframe with its current estimate; ids must be new.
  void addNode(std::uint64_t id, const Transform& T_WK);
  /// Adds a measurement between two existing nodes.
  void addEdge(const PoseGraphEdge& e);
  /// Optimises every node but the first (Levenberg-Marquardt, sparse normal Cholesky).
  PoseGraphSummary optimise(int max_iterations = 50);

  /// Sets a node's estimate (the local bundle adjustment refined it).
  void setPose(std::uint64_t id, const Transform& T_WK);
  /// Replaces the measurement of the odometry edge from -> to (a refined relative pose);
  /// false when there is none.
  bool setOdometryMeasurement(std::uint64_t from, std::uint64_t to, const Transform& T_from_to);

  bool has(std::uint64_t id) const { return nodes_.count(id) != 0; }
  Transform pose(std::uint64_t id) const;
  std::map<std::uint64_t, Transform> poses() const;
  std::size_t size() const { return nodes_.size(); }
  const std::vector<PoseGraphEdge>& edges() const { return edges_; }
  /// Sum of squared residuals of the current estimate, without the loop edges' Cauchy loss
  /// (with only odometry edges, twice the cost Ceres minimises).
  double cost() const;

 private:
  struct Node {
    double q[4];  // Eigen quaternion coefficients (x, y, z, w)
    double t[3];
  };
  std::map<std::uint64_t, Node> nodes_;
  std::vector<PoseGraphEdge> edges_;
};

}  // namespace fa::slam
