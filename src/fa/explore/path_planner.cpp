#include "fa/explore/path_planner.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <memory>

#include <ompl/base/MotionValidator.h>
#include <ompl/base/objectives/PathLengthOptimizationObjective.h>
#include <ompl/base/spaces/RealVectorStateSpace.h>
#include <ompl/geometric/PathSimplifier.h>
#include <ompl/geometric/SimpleSetup.h>
#include <ompl/geometric/planners/rrt/InformedRRTstar.h>
#include <ompl/util/Console.h>
#include <ompl/util/RandomNumbers.h>

namespace ob = ompl::base;
namespace og = ompl::geometric;

namespace fa::explore {

namespace {

Vec3 toVec(const ob::State* s) {
  const auto* r = s->as<ob::RealVectorStateSpace::StateType>();
  return {r->values[0], r->values[1], r->values[2]};
}


// The robot's clearance along a motion: every segment free at the robot's radius and, with a
// preferred clearance, free at that radius too outside the zone around the start.
struct Clearance {
  const MapView& view;
  double radius = 0, preferred = 0, zone = 0;
  Vec3 start = Vec3::Zero();

  bool inZone(const Vec3& p) const { return (p - start).norm() < zone; }
  bool state(const Vec3& p) const { return view.freeSphere(p, radius) && (preferred <= 0 || inZone(p) || view.freeSphere(p, preferred)); }
  bool motion(const Vec3& a, const Vec3& b) const {
    if (!view.freeSegment(a, b, radius)) return false;
    if (preferred <= 0) return true;
    // The parameters u in [0, 1] of a + u (b - a) inside the zone: the pieces before and after
    // it keep the preferred clearance.
    const Vec3 d = b - a, ac = a - start;
    const double dd = d.squaredNorm();
    auto piece = [&](double u0, double u1) { return u1 - u0 < 1e-9 || view.freeSegment(a + u0 * d, a + u1 * d, preferred); };
    if (dd <= 0) return inZone(a) || view.freeSphere(a, preferred);
    const double B = ac.dot(d) / dd, C = (ac.squaredNorm() - zone * zone) / dd, disc = B * B - C;
    if (disc <= 0) return piece(0, 1);
    const double u0 = std::clamp(-B - std::sqrt(disc), 0.0, 1.0), u1 = std::clamp(-B + std::sqrt(disc), 0.0, 1.0);
    return piece(0, u0) && piece(u1, 1);
  }
};

class CylinderValidator : public ob::MotionValidator {
 public:
  CylinderValidator(const ob::SpaceInformationPtr& si, const Clearance& clearance, double step)
      : ob::MotionValidator(si), clearance_(clearance), step_(step) {}
  bool checkMotion(const ob::State* a, const ob::State* b) const override {
    const bool ok = clearance_.motion(toVec(a), toVec(b));
    ok ? ++valid_ : ++invalid_;
    return ok;
  }
  bool checkMotion(const ob::State* a, const ob::State* b, std::pair<ob::State*, double>& last) const override {
    // Walks the segment to report the last valid state (used by some planners).
    const Vec3 pa = toVec(a), pb = toVec(b);
    const int n = std::max(1, int(std::ceil((pb - pa).norm() / step_)));
    Vec3 prev = pa;
    for (int i = 1; i <= n; ++i) {
      const Vec3 p = pa + (pb - pa) * (double(i) / n);
      if (!clearance_.motion(prev, p)) {
        if (last.first) {
          auto* r = last.first->as<ob::RealVectorStateSpace::StateType>();
          r->values[0] = prev.x(), r->values[1] = prev.y(), r->values[2] = prev.z();
        }
        last.second = double(i - 1) / n;
        ++invalid_;
        return false;
      }
      prev = p;
    }
    ++valid_;
    return true;
  }

 private:
  Clearance clearance_;
  double step_;
  mutable std::size_t valid_ = 0, invalid_ = 0;
};

// OMPL's generators seed themselves from one process-wide sequence; these seed theirs from
// the planner's own seed and query count instead, so that a mission's paths do not depend on
// what ran before it in the process (the tests run two missions in one).
class SeededSampler : public ob::RealVectorStateSampler {
 public:
  SeededSampler(const ob::StateSpace* space, std::uint_fast32_t seed) : ob::RealVectorStateSampler(space) { rng_.setLocalSeed(seed); }
};
class SeededInformedRRTstar : public og::InformedRRTstar {
 public:
  SeededInformedRRTstar(const ob::SpaceInformationPtr& si, std::uint_fast32_t seed) : og::InformedRRTstar(si) { rng_.setLocalSeed(seed); }
};
class SeededSimplifier : public og::PathSimplifier {
 public:
  SeededSimplifier(const ob::SpaceInformationPtr& si, std::uint_fast32_t seed) : og::PathSimplifier(si) { rng_.setLocalSeed(seed); }
};

}  // namespace

bool validPath(const MapView& view, const std::vector<Vec3>& path, double radius) {
  if (path.empty()) return false;
  if (path.size() == 1) return view.freeSphere(path[0], radius);
  for (std::size_t i = 1; i < path.size(); ++i)
    if (!view.freeSegment(path[i - 1], path[i], radius)) return false;
  return true;
}

void seedOmpl(std::uint64_t seed) {
  static std::atomic<bool> done{false};
  if (done.exchange(true)) return;
  ompl::msg::setLogLevel(ompl::msg::LOG_NONE);
  ompl::RNG::setSeed(std::uint_fast32_t(seed % 4294967291ull + 1));
}

double pathLength(const std::vector<Vec3>& path) {
  double L = 0;
  for (std::size_t i = 1; i < path.size(); ++i) L += (path[i] - path[i - 1]).norm();
  return L;
}

bool PathPlanner::valid(const MapView& view, const std::vector<Vec3>& path) const { return validPath(view, path, cfg_.radius); }

std::optional<std::vector<Vec3>> PathPlanner::plan(const MapView& view, const Vec3& start, const Vec3& goal,
                                                   const Eigen::AlignedBox3d& bounds) const {
  return planWith(view, start, goal, [&](double clearance, int iterations) { return search(view, start, goal, bounds, clearance, iterations); });
}

template <class Search>
std::optional<std::vector<Vec3>> PathPlanner::planWith(const MapView& view, const Vec3& start, const Vec3& goal, Search&& search) const {
  if (!view.freeSphere(start, cfg_.radius) || !view.freeSphere(goal, cfg_.radius)) return std::nullopt;
  if (cfg_.preferred_radius > cfg_.radius) {
    // The preferred clearance where there is room (a goal that has it); the bare radius where
    // there is not.
    if (view.freeSphere(goal, cfg_.preferred_radius))
      if (auto path = search(cfg_.preferred_radius, cfg_.preferred_iterations)) {
        ++preferred_found_;
        return path;
      }
    auto path = search(0.0, cfg_.max_iterations);
    fallback_found_ += path.has_value();
    return path;
  }
  return search(0.0, cfg_.max_iterations);
}

namespace {

// The sampling box of a search: `bounds` holding the start (and the goal, when given), its
// height limited to the flight band (or the start's and the goal's, when outside it).
ob::RealVectorBounds searchBounds(const PathConfig& cfg, const Eigen::AlignedBox3d& bounds, const Vec3& start, const Vec3* goal) {
  ob::RealVectorBounds b(3);
  for (int i = 0; i < 3; ++i) {
    double lo = std::min(bounds.min()[i], start[i]), hi = std::max(bounds.max()[i], start[i]);
    if (goal) lo = std::min(lo, (*goal)[i]), hi = std::max(hi, (*goal)[i]);
    const double z_lo = goal ? std::min({cfg.z_min, start.z(), goal->z()}) : std::min(cfg.z_min, start.z());
    const double z_hi = goal ? std::max({cfg.z_max, start.z(), goal->z()}) : std::max(cfg.z_max, start.z());
    if (i == 2) lo = std::max(lo, z_lo), hi = std::min(hi, z_hi);
    if (hi - lo < 1e-3) hi = lo + 1e-3;
    b.setLow(i, lo);
    b.setHigh(i, hi);
  }
  return b;
}

}  // namespace

// One RRT* tree rooted at the start, answering one goal per solve(): a failed solve leaves the
// tree (every node a valid motion from the start) for the next goal to grow on.
struct PathPlanner::Session::Tree {
  Tree(const PathConfig& cfg, const Clearance& clearance, const ob::RealVectorBounds& b, const Vec3& start, const Vec3& goal,
       std::function<std::uint_fast32_t(std::uint64_t)> seed)
      : cfg_(cfg), clearance_(clearance), start_(start), seed_(std::move(seed)) {
    auto space = std::make_shared<ob::RealVectorStateSpace>(3);
    const auto sampler_seed = seed_(1);
    space->setStateSamplerAllocator([sampler_seed](const ob::StateSpace* sp) { return std::make_shared<SeededSampler>(sp, sampler_seed); });
    space->setBounds(b);
    bounds_ = b;
    ss_ = std::make_unique<og::SimpleSetup>(space);
    ss_->setStateValidityChecker([clearance](const ob::State* s) { return clearance.state(toVec(s)); });
    si_ = ss_->getSpaceInformation();
    si_->setMotionValidator(std::make_shared<CylinderValidator>(si_, clearance, cfg.step));
    ob::ScopedState<> s(space), g(space);
    for (int i = 0; i < 3; ++i) s[i] = start[i], g[i] = goal[i];
    // Start and goal before setup() (reference-notes.md).
    ss_->setStartAndGoalStates(s, g, cfg.goal_radius);
    auto objective = std::make_shared<ob::PathLengthOptimizationObjective>(si_);
    objective->setCostThreshold(ob::Cost(std::numeric_limits<double>::max()));  // the first solution is good enough
    ss_->setOptimizationObjective(objective);
    planner_ = std::make_shared<SeededInformedRRTstar>(si_, seed_(2));
    // Informed sampling only changes anything once a solution exists (it samples the ellipse
    // that can improve it), and the search stops at the first one; off, every sample comes from
    // the seeded sampler above (the informed sampler draws its own from OMPL's global sequence).
    planner_->setInformedSampling(false);
    ss_->setPlanner(planner_);
    ss_->setup();
  }
  bool holds(const Vec3& p) const {
    for (int i = 0; i < 3; ++i)
      if (p[i] < bounds_.low[std::size_t(i)] || p[i] > bounds_.high[std::size_t(i)]) return false;
    return true;
  }
  /// A path to `goal` after `iterations` more iterations at most; nullopt when none.
  std::optional<std::vector<Vec3>> solve(const Vec3& goal, int iterations) {
    if (solves_ > 0) {
      ob::ScopedState<> g(ss_->getStateSpace());
      for (int i = 0; i < 3; ++i) g[i] = goal[i];
      ss_->getProblemDefinition()->clearSolutionPaths();  // an approximate one of the last goal
      ss_->setGoalState(g, cfg_.goal_radius);
    }
    const std::uint64_t k = solves_++;
    planner_->setRange((goal - start_).norm() > 2 ? 1.5 : 1.0);
    // OMPL 1.5 has no iteration condition: the planner evaluates the condition once per iteration.
    auto count = std::make_shared<int>(0);
    const ob::PlannerTerminationCondition by_count([count, iterations] { return ++*count > iterations; });
    const auto ptc = ob::plannerOrTerminationCondition(ob::timedPlannerTerminationCondition(cfg_.max_seconds), by_count);
    const ob::PlannerStatus status = ss_->solve(ptc);
    if (status != ob::PlannerStatus::EXACT_SOLUTION) return std::nullopt;  // solve() is true for approximate ones too
    og::PathGeometric& path = ss_->getSolutionPath();
    SeededSimplifier simplifier(si_, seed_(3 + 4 * k));
    simplifier.reduceVertices(path);
    simplifier.collapseCloseVertices(path);
    std::vector<Vec3> out;
    for (std::size_t i = 0; i < path.getStateCount(); ++i) out.push_back(toVec(path.getState(i)));
    if (!validPath(clearance_.view, out, cfg_.radius)) return std::nullopt;  // simplification re-checks motions; be sure
    out.front() = start_;
    return out;
  }

 private:
  PathConfig cfg_;
  Clearance clearance_;
  Vec3 start_;
  std::function<std::uint_fast32_t(std::uint64_t)> seed_;
  ob::RealVectorBounds bounds_{3};
  std::unique_ptr<og::SimpleSetup> ss_;
  ob::SpaceInformationPtr si_;
  std::shared_ptr<SeededInformedRRTstar> planner_;
  std::uint64_t solves_ = 0;
};

namespace {
// The seeds of query q's generators.
std::function<std::uint_fast32_t(std::uint64_t)> querySeeds(std::uint64_t seed, std::uint64_t q) {
  return [seed, q](std::uint64_t k) { return std::uint_fast32_t((seed * 0x9E3779B97F4A7C15ull + q * 1000003ull + k) % 4294967291ull + 1); };
}
}  // namespace

std::optional<std::vector<Vec3>> PathPlanner::search(const MapView& view, const Vec3& start, const Vec3& goal,
                                                     const Eigen::AlignedBox3d& bounds, double preferred, int max_iterations) const {
  const Clearance clearance{view, cfg_.radius, preferred, cfg_.preferred_free_zone, start};
  if (clearance.motion(start, goal)) return ++counts_.straight, std::vector<Vec3>{start, goal};
  if (bounds.isEmpty()) return std::nullopt;
  Session::Tree tree(cfg_, clearance, searchBounds(cfg_, bounds, start, &goal), start, goal, querySeeds(cfg_.seed, queries_++));
  ++counts_.searched;
  auto path = tree.solve(goal, max_iterations);
  counts_.found += path.has_value();
  return path;
}

PathPlanner::Session::Session(const PathPlanner& planner, const MapView& view, const Vec3& start, const Eigen::AlignedBox3d& bounds)
    : planner_(&planner), view_(&view), start_(start), bounds_(bounds) {}
PathPlanner::Session::Session(Session&&) noexcept = default;
PathPlanner::Session::~Session() = default;

std::optional<std::vector<Vec3>> PathPlanner::Session::search(const Vec3& goal, double clearance, int iterations) {
  const PathConfig& cfg = planner_->cfg_;
  const Clearance c{*view_, cfg.radius, clearance, cfg.preferred_free_zone, start_};
  if (c.motion(start_, goal)) return ++planner_->counts_.straight, std::vector<Vec3>{start_, goal};
  if (bounds_.isEmpty()) return std::nullopt;
  auto& tree = trees_[clearance > 0 ? 1 : 0];
  if (tree && !tree->holds(goal)) tree.reset();  // a goal outside its box: a fresh search
  if (!tree) {
    tree = std::make_unique<Tree>(cfg, c, searchBounds(cfg, bounds_, start_, nullptr), start_, goal, querySeeds(cfg.seed, planner_->queries_++));
    if (!tree->holds(goal)) {  // outside the box of the start: a search of its own, as plan()
      tree.reset();
      return planner_->search(*view_, start_, goal, bounds_, clearance, iterations);
    }
  } else {
    ++reused_;
    ++planner_->counts_.on_kept_tree;
    iterations = std::max(1, int(std::lround(cfg.reuse_share * iterations)));
  }
  ++planner_->counts_.searched;
  auto path = tree->solve(goal, iterations);
  planner_->counts_.found += path.has_value();
  if (path) tree.reset();  // its goal motions answer that goal only
  return path;
}

std::optional<std::vector<Vec3>> PathPlanner::Session::plan(const Vec3& goal) {
  return planner_->planWith(*view_, start_, goal, [&](double clearance, int iterations) { return search(goal, clearance, iterations); });
}

}  // namespace fa::explore
