#include "fa/explore/planner.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/query/query.hpp"

namespace fa::explore {

namespace {
using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }
double yawDiff(double a, double b) { return std::abs(std::remainder(a - b, 2 * M_PI)); }
}  // namespace

void PlannerConfig::validate() const {
  if (planner != "semantic" && planner != "geometric" && planner != "nearest-frontier")
    throw std::invalid_argument(fmt::format("planner.planner must be semantic, geometric or nearest-frontier, not '{}'", planner));
  if (candidates < 1 || max_tries_factor < 1) throw std::invalid_argument("planner.candidates and max_tries_factor must be >= 1");
  if (gain_azimuth < 1 || gain_polar < 1 || !(gain_step > 0) || !(gain_range > 0))
    throw std::invalid_argument("planner.gain_* must be positive");
  if (!(beta > 0 && beta < 1)) throw std::invalid_argument("planner.beta must be in (0, 1)");
  if (!(path_clear_shift >= 0) || !(path_clear_reach > 0)) throw std::invalid_argument("planner.path_clear_shift must be >= 0, path_clear_reach positive");
  if (!(cube_size > 0) || !(replan_period > 0) || !(path_step > 0) || !(goal_tolerance > 0))
    throw std::invalid_argument("planner.cube_size, replan_period, path_step and goal_tolerance must be positive");
  if (!(static_move_tolerance >= 0)) throw std::invalid_argument("planner.static_move_tolerance must be >= 0");
  if (!(rrt_reuse_share > 0 && rrt_reuse_share <= 1)) throw std::invalid_argument("planner.rrt_reuse_share must be in (0, 1]");
  if (explored_after < 1) throw std::invalid_argument("planner.explored_after must be >= 1");
  if (!(cube_frontier_share >= 0 && cube_frontier_share <= 1) || !(cube_frontier_reach >= 0))
    throw std::invalid_argument("planner.cube_frontier_share must be in [0, 1] and cube_frontier_reach >= 0");
}

double boxIoU(const Eigen::AlignedBox3d& a, const Eigen::AlignedBox3d& b) {
  const Eigen::AlignedBox3d i = a.intersection(b);
  if (i.isEmpty()) return 0;
  const double vi = i.volume(), vu = a.volume() + b.volume() - vi;
  return vu > 0 ? vi / vu : 0;
}

std::vector<SemanticCube> cubeNms(std::vector<SemanticCube> cubes, double iou) {
  std::stable_sort(cubes.begin(), cubes.end(), [](const auto& a, const auto& b) { return a.score > b.score; });
  std::vector<SemanticCube> kept;
  for (const auto& c : cubes) {
    bool drop = false;
    for (const auto& k : kept)
      if (boxIoU(c.box_W, k.box_W) > iou) {
        drop = true;
        break;
      }
    if (!drop) kept.push_back(c);
  }
  return kept;
}

Eigen::AlignedBox3d segmentCube(const Vec3& centroid_W, double cube_size, double z_lo, double z_hi) {
  Vec3 c = centroid_W;
  c.z() = std::clamp(c.z(), z_lo, std::max(z_lo, z_hi));
  const Vec3 half = Vec3::Constant(cube_size / 2);
  return Eigen::AlignedBox3d(c - half, c + half);
}

std::vector<SemanticCube> semanticCubes(const submap::SubmapManager& submaps, const std::vector<float>& query, double beta,
                                        double cube_size, double nms_iou, std::uint32_t min_voxels, double z_lo, double z_hi) {
  std::vector<SemanticCube> cubes;
  if (query.empty()) return cubes;
  for (std::size_t i = 0; i < submaps.size(); ++i) {
    const auto& s = submaps.submap(i);
    const auto act = query::activations(s.segments, query);
    for (std::size_t r = 0; r < act.size(); ++r) {
      if (act[r] < beta) continue;
      const auto& info = s.segments.segments()[r];
      if (info.voxels < min_voxels) continue;
      cubes.push_back({segmentCube(s.T_WK * info.centroid_K, cube_size, z_lo, z_hi), act[r], i, info.id, info.voxels});
    }
  }
  return cubeNms(std::move(cubes), nms_iou);
}

std::vector<std::size_t> frontiersNearCubes(const std::vector<FrontierCell>& frontiers, const std::vector<SemanticCube>& cubes,
                                            double reach) {
  std::vector<std::size_t> near;
  const double reach2 = reach * reach;
  for (std::size_t f = 0; f < frontiers.size(); ++f)
    for (const auto& cube : cubes)
      if (cube.box_W.squaredExteriorDistance(frontiers[f].centre_W) <= reach2) {
        near.push_back(f);
        break;
      }
  return near;
}

double semanticWeight(const Vec3& p, const std::vector<SemanticCube>& cubes, double beta) {
  double best = -1;
  for (const auto& c : cubes)
    if (c.box_W.contains(p)) best = std::max(best, double(c.score));
  return best >= beta ? best : beta / 2;
}

ExplorationPlanner::ExplorationPlanner(const PlannerConfig& cfg, const MavConfig& mav, const GainConfig& gain, std::uint64_t seed,
                                       bool estimated_poses)
    : cfg_(cfg), mav_(mav), gain_(gain), paths_([&] {
        PathConfig p;
        p.radius = mav.radius + mav.safety_margin;
        if (estimated_poses) p.preferred_radius = p.radius + mav.slam_clearance;
        p.step = cfg.path_step;
        p.goal_radius = 1.5 * mav.radius;
        p.z_min = mav.z_min;
        p.z_max = mav.z_max;
        p.seed = seed;
        p.max_iterations = cfg.rrt_iterations;
        p.max_seconds = cfg.rrt_time;
        p.reuse_share = cfg.rrt_reuse_share;
        return p;
      }()),
      rng_(seed) {
  cfg_.validate();
  mav_.validate();
  // `gain.settled_bits` is the map's settled entropy; only candidates in a cube count from it.
  gain_cube_ = gain_;
  if (!cfg_.cube_gain_from_settled) gain_cube_.settled_bits = 0;
  gain_.settled_bits = 0;
  seedOmpl(seed);
  if (estimated_poses && cfg_.path_clear_shift > 0) {
    ClearanceConfig c;
    c.radius = paths_.config().radius;
    c.target = paths_.config().preferred_radius;
    c.shift = cfg_.path_clear_shift;
    c.reach = cfg_.path_clear_reach;
    c.step = cfg_.path_step;
    clearer_.emplace(c);
  }
}

Vec3 ExplorationPlanner::roomier(const MapView& view, const Vec3& q) {
  // A goal is where the robot stops, next to what it looks at: with a preferred clearance
  // (the SLAM in the loop) a goal without it moves up to 0.2 m to a point that has it, when
  // one of a few tries finds one. Without a preferred clearance nothing is drawn.
  const double preferred = paths_.config().preferred_radius;
  if (preferred <= paths_.config().radius || view.freeSphere(q, preferred)) return q;
  std::uniform_real_distribution<double> U(-0.2, 0.2);
  for (int k = 0; k < 8; ++k) {
    Vec3 p = q + Vec3(U(rng_), U(rng_), U(rng_));
    p.z() = std::clamp(p.z(), mav_.z_min, mav_.z_max);
    if (view.freeSphere(p, preferred)) return p;
  }
  return q;
}

std::optional<Vec3> ExplorationPlanner::sampleNear(const MapView& view, const Vec3& p, double spread) {
  // A point up to `spread` from p, in the flight band, whose robot sphere is free.
  std::uniform_real_distribution<double> U(-1, 1), Z(mav_.z_min, mav_.z_max);
  const Vec3 q(p.x() + spread * U(rng_), p.y() + spread * U(rng_), std::clamp(p.z() + 0.5 * spread * U(rng_), mav_.z_min, mav_.z_max));
  if (view.freeSphere(q, paths_.config().radius)) return roomier(view, q);
  return std::nullopt;
}

std::function<std::optional<std::vector<Vec3>>(const Vec3&)> ExplorationPlanner::pathSession(const MapView& view, const Vec3& start) const {
  if (!cfg_.rrt_shared_tree) return [this, &view, start](const Vec3& goal) { return paths_.plan(view, start, goal, view.bounds()); };
  auto session = std::make_shared<PathPlanner::Session>(paths_.session(view, start, view.bounds()));
  return [session](const Vec3& goal) { return session->plan(goal); };
}

Plan ExplorationPlanner::plan(const MapView& view, const std::vector<FrontierCell>& frontiers, const Vec3& start, double yaw,
                              const std::vector<float>* query) {
  const auto t0 = Clock::now();
  Plan p = cfg_.planner == "nearest-frontier" ? planNearest(view, frontiers, start, yaw)
                                              : planUtility(view, frontiers, start, yaw, cfg_.planner == "semantic" ? query : nullptr);
  p.stats.frontiers = frontiers.size();
  if (clearer_ && p.best && !p.best->in_place && p.best->path.size() >= 2) {
    const auto tc = Clock::now();
    p.best->path = clearer_->refine(view, p.best->path);
    p.best->path_length = pathLength(p.best->path);
    p.stats.clear_ms = msSince(tc);
  }
  p.stats.total_ms = msSince(t0);
  return p;
}

double ExplorationPlanner::flightTime(double length, double yaw_change) const {
  // The utility's time (reference-notes.md, "Exploration"): the slower of flying and turning,
  // at least min_time (a candidate next to the robot is not worth infinitely much).
  return std::max({length / mav_.v_max, yaw_change / mav_.yaw_rate_max, cfg_.min_time});
}

Plan ExplorationPlanner::planUtility(const MapView& view, const std::vector<FrontierCell>& frontiers, const Vec3& start, double yaw,
                                     const std::vector<float>* query) {
  Plan plan;
  const double beta = cfg_.beta;
  const bool semantic = query && !query->empty();
  auto t = Clock::now();
  // The cubes' centres within the flight band: a candidate is a place the robot can be, and a
  // segment on the floor (a bathroom's tiles) would otherwise make a cube wholly below z_min.
  if (semantic) plan.cubes = semanticCubes(view.submaps(), *query, beta, cfg_.cube_size, cfg_.cube_nms_iou, std::uint32_t(std::max(1, cfg_.cube_min_voxels)),
                                            mav_.z_min, mav_.z_max);
  plan.stats.semantic_ms = msSince(t);

  // Sampling: candidate 0 turns in place; then inside the cubes (semantic), then near frontiers.
  t = Clock::now();
  std::vector<Candidate> cands;
  Candidate stay;
  stay.p_W = start;
  stay.in_place = true;
  cands.push_back(stay);
  const int n_c = cfg_.candidates, max_tries = cfg_.max_tries_factor * n_c;
  int tries = 0;
  if (semantic && !plan.cubes.empty()) {
    std::uniform_int_distribution<std::size_t> pick(0, plan.cubes.size() - 1);
    std::uniform_real_distribution<double> U(0, 1);
    while (int(cands.size()) - 1 < n_c && tries < max_tries) {
      ++tries;
      const auto& cube = plan.cubes[pick(rng_)];
      // Uniform in the cube's part within the flight band (segmentCube keeps its centre there).
      const Vec3 lo = cube.box_W.min(), sz = cube.box_W.sizes();
      const double z0 = std::max(lo.z(), mav_.z_min), z1 = std::max(z0, std::min(cube.box_W.max().z(), mav_.z_max));
      const Vec3 q(lo.x() + U(rng_) * sz.x(), lo.y() + U(rng_) * sz.y(), z0 + U(rng_) * (z1 - z0));
      if (!view.freeSphere(q, paths_.config().radius)) continue;
      Candidate c;
      c.p_W = roomier(view, q);
      c.semantic = true;
      cands.push_back(c);
    }
  }
  // Frontier candidates: up to `quota` more, each near a frontier drawn uniformly from the
  // first `count` of `index` (at most max_tries draws); returns the draws made.
  auto drawNearFrontiers = [&](std::size_t count, auto&& index, int quota) {
    int drawn = 0, accepted = 0;
    if (count == 0) return drawn;
    std::uniform_int_distribution<std::size_t> pick(0, count - 1);
    while (int(cands.size()) - 1 < n_c && accepted < quota && drawn < max_tries) {
      ++drawn;
      const auto q = sampleNear(view, frontiers[index(pick(rng_))].centre_W, 1.0);
      if (!q) continue;
      Candidate c;
      c.p_W = *q;
      cands.push_back(c);
      ++accepted;
    }
    return drawn;
  };
  // Beyond the paper (planner.cube_frontier_share): a cube seen from afar (through a door) is
  // unknown inside, so none of the samples drawn in it is free, and nothing there is
  // reachable yet. Up to a share of n_c frontier candidates are therefore drawn first from
  // the frontiers near any cube: the unknown boundary that stands between the robot and it.
  // Their weight is eq. 2's as for any candidate (beta / 2 outside the cubes): they win on
  // their gain and time, not on the query. (Restricting this to cubes that gave no candidate
  // was measured and dropped: "bed" median completeness 12.7 % against 32.7 %, see the README.)
  if (semantic && !plan.cubes.empty() && cfg_.cube_frontier_share > 0) {
    const auto near = frontiersNearCubes(frontiers, plan.cubes, cfg_.cube_frontier_reach);
    drawNearFrontiers(near.size(), [&](std::size_t k) { return near[k]; }, int(std::lround(cfg_.cube_frontier_share * n_c)));
  }
  // The paper's: the rest near any frontier.
  tries = drawNearFrontiers(frontiers.size(), [](std::size_t k) { return k; }, n_c);
  plan.stats.tried = std::size_t(tries);
  plan.stats.accepted = cands.size() - 1;
  plan.stats.sample_ms = msSince(t);

  // Gain, weight and the utility's upper bound of every candidate. The gain (a 36 x 10 ray fan
  // reading every overlapping submap) is the replanning's main cost, so it is computed lazily
  // (planner.lazy_gain): a candidate's bound is at most w / max(d / v, min_time) before its
  // gain is known (the gain is a mean entropy in bits, <= 1; the yaw change only lengthens the
  // time), and a candidate whose optimistic bound cannot beat a known bound or the best utility
  // found is never evaluated. Candidates are visited in the same order (decreasing bound, ties
  // by index) as when every gain is computed first, so the winner is the same.
  double gain_ms = 0;
  const std::size_t n = cands.size();
  std::vector<double> bound(n, -1), optimistic(n);
  for (std::size_t i = 0; i < n; ++i) {
    Candidate& c = cands[i];
    c.weight = semantic ? semanticWeight(c.p_W, plan.cubes, beta) : 1.0;
    optimistic[i] = (1 + 1e-9) * c.weight / flightTime((c.p_W - start).norm(), 0.0);
  }
  auto evaluate = [&](std::size_t i) {
    const auto tg = Clock::now();
    Candidate& c = cands[i];
    const Gain g = informationGain(view, c.p_W, semantic && c.weight > beta / 2 ? gain_cube_ : gain_);
    c.gain = g.gain;
    c.yaw = g.yaw;
    c.evaluated = true;
    const double t_lb = flightTime((c.p_W - start).norm(), yawDiff(c.yaw, yaw));
    bound[i] = c.gain < cfg_.min_gain ? -1 : c.gain * c.weight / t_lb;
    // Turning in place is a candidate only when it turns to a new view: what the camera sees
    // now it integrates every frame, so the gain left in that window is out of its reach.
    if (c.in_place && yawDiff(c.yaw, yaw) < gain_.hfov / 4) bound[i] = -1;
    ++plan.stats.gains;
    gain_ms += msSince(tg);
  };
  if (!cfg_.lazy_gain)
    for (std::size_t i = 0; i < n; ++i) evaluate(i);
  std::vector<std::size_t> pending;  // not evaluated yet, by decreasing optimistic bound
  for (std::size_t i = 0; i < n; ++i)
    if (!cands[i].evaluated) pending.push_back(i);
  std::stable_sort(pending.begin(), pending.end(), [&](auto a, auto b) { return optimistic[a] > optimistic[b]; });
  std::size_t next_pending = 0;
  std::vector<char> visited(n, 0);
  // The unvisited candidate of highest bound (lowest index among equals), evaluating pending
  // ones while one of them could still have a higher bound; nullopt when none can beat `floor`.
  auto next = [&](double floor) -> std::optional<std::size_t> {
    for (;;) {
      std::optional<std::size_t> top;
      for (std::size_t i = 0; i < n; ++i)
        if (cands[i].evaluated && !visited[i] && (!top || bound[i] > bound[*top])) top = i;
      if (next_pending < pending.size()) {
        const double o = optimistic[pending[next_pending]];
        if (o > floor && (!top || o >= bound[*top])) {
          evaluate(pending[next_pending++]);
          continue;
        }
      }
      return top;
    }
  };

  // Paths by decreasing bound; stop when no bound beats the best utility found.
  std::optional<std::size_t> best;
  int failed = 0;
  double path_ms = 0;
  auto paths = pathSession(view, start);
  for (;;) {
    if (best && failed >= cfg_.max_failed_paths) break;  // the budget: the best reachable so far
    const auto i_next = next(best ? cands[*best].utility : -1.0);
    if (!i_next) break;
    const std::size_t i = *i_next;
    visited[i] = 1;
    if (bound[i] < 0) break;
    if (best && bound[i] <= cands[*best].utility) break;
    const auto tp = Clock::now();
    Candidate& c = cands[i];
    if (c.in_place) {
      c.path = {start};
    } else {
      const auto path = paths(c.p_W);
      ++plan.stats.paths;
      if (!path) {
        ++failed;
        path_ms += msSince(tp);
        continue;
      }
      c.path = *path;
      c.p_W = c.path.back();
    }
    c.reachable = true;
    c.path_length = pathLength(c.path);
    c.time = flightTime(c.path_length, yawDiff(c.yaw, yaw));
    c.utility = c.gain * c.weight / c.time;
    if (!best || c.utility > cands[*best].utility) best = i;
    path_ms += msSince(tp);
  }
  plan.stats.gain_ms = gain_ms;
  plan.stats.path_ms = path_ms;
  if (best) plan.best = cands[*best];
  plan.candidates = std::move(cands);
  return plan;
}

Plan ExplorationPlanner::planNearest(const MapView& view, const std::vector<FrontierCell>& frontiers, const Vec3& start, double yaw) {
  Plan plan;
  auto t = Clock::now();
  auto clusters = clusterFrontiers(frontiers, cfg_.frontier_cell, 3);
  // Closest cluster first (straight distance to its nearest member).
  std::vector<std::pair<double, std::size_t>> order;
  for (std::size_t k = 0; k < clusters.size(); ++k) {
    double d = 1e18;
    for (auto m : clusters[k].members) d = std::min(d, (frontiers[m].centre_W - start).norm());
    order.push_back({d, k});
  }
  std::stable_sort(order.begin(), order.end());
  plan.stats.sample_ms = msSince(t);
  t = Clock::now();
  int tries = 0;
  const int max_tries = cfg_.max_tries_factor * cfg_.candidates;
  auto paths = pathSession(view, start);
  for (const auto& [d, k] : order) {
    if (tries >= max_tries) break;
    const auto& cl = clusters[k];
    // The member nearest to the start, and a free point near it.
    std::size_t nearest = cl.members.front();
    for (auto m : cl.members)
      if ((frontiers[m].centre_W - start).norm() < (frontiers[nearest].centre_W - start).norm()) nearest = m;
    for (int attempt = 0; attempt < 5 && tries < max_tries; ++attempt, ++tries) {
      const auto q = sampleNear(view, frontiers[nearest].centre_W, 0.6);
      if (!q || (*q - start).norm() < 0.3) continue;
      const auto path = paths(*q);
      ++plan.stats.paths;
      if (!path) continue;
      Candidate c;
      c.p_W = path->back();
      c.path = *path;
      c.reachable = true;
      c.path_length = pathLength(c.path);
      const Vec3 look = cl.centroid_W - c.p_W;
      c.yaw = look.head<2>().norm() > 1e-6 ? std::atan2(look.y(), look.x()) : yaw;
      c.gain = informationGain(view, c.p_W, gain_).gain;
      c.time = std::max(c.path_length / mav_.v_max, yawDiff(c.yaw, yaw) / mav_.yaw_rate_max);
      c.utility = c.gain / std::max(c.time, 1e-3);
      plan.candidates.push_back(c);
      plan.best = c;
      break;
    }
    if (plan.best) break;
  }
  plan.stats.tried = std::size_t(tries);
  plan.stats.accepted = plan.candidates.size();
  plan.stats.path_ms = msSince(t);
  return plan;
}

}  // namespace fa::explore
