// The pose graph against known answers: a drifting square closed by a loop edge, and the
// first node held fixed.
#include "fa/slam/pose_graph.hpp"

#include <cmath>

#include <gtest/gtest.h>

namespace fa::slam {
namespace {

Transform pose(double x, double y, double yaw) {
  return makeTransform(Eigen::AngleAxisd(yaw, Vec3::UnitZ()).toRotationMatrix(), Vec3(x, y, 0));
}

// Eight keyframes round a 4 m square (two per side, turning 90 degrees at the corners). The
// odometry measures every step exactly except one, after a tracking loss: 5 degrees and 20 cm
// off, and weak (its sigmas 100 times larger, as the SLAM weights such an edge). Dead
// reckoning drifts; a loop edge from the last keyframe back to the first, with the true
// relative pose, must put every keyframe back on the truth (the weak edge absorbs the error).
TEST(PoseGraph, LoopEdgeRemovesTheDriftOfAWeakEdge) {
  std::vector<Transform> truth;
  for (int side = 0; side < 4; ++side)
    for (int k = 0; k < 2; ++k) {
      const double yaw = side * M_PI / 2;
      const Vec3 corner = side == 0 ? Vec3(0, 0, 0) : side == 1 ? Vec3(4, 0, 0) : side == 2 ? Vec3(4, 4, 0) : Vec3(0, 4, 0);
      const Vec3 p = corner + Eigen::AngleAxisd(yaw, Vec3::UnitZ()) * Vec3(2.0 * k, 0, 0);
      truth.push_back(pose(p.x(), p.y(), yaw));
    }
  PoseGraph g;
  Transform estimate = truth[0];
  g.addNode(0, estimate);
  for (std::size_t i = 1; i < truth.size(); ++i) {
    Transform step = truth[i - 1].inverse() * truth[i];
    const bool lost = i == 4;
    if (lost) step = step * pose(0.2, 0, 5.0 * M_PI / 180);
    estimate = estimate * step;
    g.addNode(i, estimate);
    g.addEdge({i - 1, i, step, lost ? 1.0 : 0.01, lost ? 0.5 : 0.005, false});
  }
  double drift = 0;
  for (std::size_t i = 0; i < truth.size(); ++i) drift = std::max(drift, (g.pose(i).translation() - truth[i].translation()).norm());
  EXPECT_GT(drift, 0.3);
  // Without a loop edge the optimum is the dead-reckoned chain itself.
  EXPECT_NEAR(g.cost(), 0.0, 1e-12);
  g.addEdge({0, 7, truth[0].inverse() * truth[7], 0.01, 0.005, true});
  const auto summary = g.optimise();
  ASSERT_TRUE(summary.usable);
  EXPECT_LT(summary.final_cost, summary.initial_cost);
  EXPECT_TRUE(g.pose(0).isApprox(truth[0], 1e-12));  // held fixed exactly
  double worst = 0;
  for (std::size_t i = 0; i < truth.size(); ++i) worst = std::max(worst, (g.pose(i).translation() - truth[i].translation()).norm());
  std::printf("pose graph: worst error %.4f m before the loop edge, %.4f m after (%d iterations)\n", drift, worst,
              summary.iterations);
  EXPECT_LT(worst, 0.01);
}

TEST(PoseGraph, ExactMeasurementsGiveTheTruth) {
  // Consistent measurements from a perturbed start: the optimum is the truth.
  PoseGraph g;
  std::vector<Transform> truth = {pose(0, 0, 0), pose(1, 0, 0.3), pose(2, 1, 0.9), pose(1, 2, 2.0)};
  for (std::size_t i = 0; i < truth.size(); ++i) g.addNode(i, i == 0 ? truth[0] : truth[i] * pose(0.05, -0.03, 0.02));
  for (std::size_t i = 1; i < truth.size(); ++i) g.addEdge({i - 1, i, truth[i - 1].inverse() * truth[i], 0.01, 0.005, false});
  g.addEdge({0, 3, truth[0].inverse() * truth[3], 0.01, 0.005, true});
  ASSERT_TRUE(g.optimise().usable);
  for (std::size_t i = 0; i < truth.size(); ++i) EXPECT_TRUE(g.pose(i).isApprox(truth[i], 1e-6)) << i;
  EXPECT_LT(g.cost(), 1e-8);
}

TEST(PoseGraph, RejectsUnknownNodesAndBadSigmas) {
  PoseGraph g;
  g.addNode(0, Transform::Identity());
  EXPECT_THROW(g.addNode(0, Transform::Identity()), std::invalid_argument);
  EXPECT_THROW(g.addEdge({0, 1, Transform::Identity(), 0.01, 0.01, false}), std::invalid_argument);
  g.addNode(1, Transform::Identity());
  EXPECT_THROW(g.addEdge({0, 1, Transform::Identity(), 0.0, 0.01, false}), std::invalid_argument);
  EXPECT_THROW(g.pose(5), std::invalid_argument);
}

}  // namespace
}  // namespace fa::slam
