#include "fa/explore/path_clearance.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

#include <nanoflann.hpp>

#include "fa/explore/path_planner.hpp"

namespace fa::explore {

namespace {

struct Cloud {
  std::vector<Vec3> pts;
  std::size_t kdtree_get_point_count() const { return pts.size(); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const { return pts[i][int(d)]; }
  template <class B>
  bool kdtree_get_bbox(B&) const { return false; }
};
using KdTree = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Cloud>, Cloud, 3>;

// 16 horizontal directions, unit length. Only horizontal: a climb that may also rise ratchets
// the flight up over the replannings (each path starts where the last one's moved point
// was; the furniture below pushes up) until the robot flies at z_max, above the doors' lintels
// (measured: a SLAM mission held in one room).
std::array<Vec3, 16> directions() {
  std::array<Vec3, 16> d;
  for (int k = 0; k < 16; ++k) d[std::size_t(k)] = Vec3(std::cos(k * M_PI / 8), std::sin(k * M_PI / 8), 0);
  return d;
}

// The path's first `reach` metres resampled every `spacing` or less (its start and the point
// at `reach` included), and the index of the first vertex after that point.
std::size_t resampleStart(const std::vector<Vec3>& path, double reach, double spacing, std::vector<Vec3>& out) {
  out.assign(1, path[0]);
  double done = 0;
  for (std::size_t i = 1; i < path.size(); ++i) {
    const Vec3 a = path[i - 1], b = path[i];
    const double L = (b - a).norm();
    const double take = std::min(L, reach - done);
    const int n = std::max(1, int(std::ceil(take / spacing)));
    for (int k = 1; k <= n; ++k) out.push_back(a + (b - a) * (take / std::max(L, 1e-12) * double(k) / n));
    done += take;
    if (take < L) return i;  // the rest starts inside segment i
    if (done >= reach - 1e-9) return i + 1;
  }
  return path.size();
}

// Along a polyline, sampled every `step`: the least clearance, and the clearance missing to
// `target` integrated over its length (m^2).
struct Deficit {
  double least = std::numeric_limits<double>::infinity(), missing = 0;
};
template <class C>
Deficit deficit(const std::vector<Vec3>& pts, double step, C&& clearance, double target) {
  Deficit d;
  for (std::size_t i = 1; i < pts.size(); ++i) {
    const double L = (pts[i] - pts[i - 1]).norm();
    const int n = std::max(1, int(std::ceil(L / step)));
    for (int k = 0; k <= n; ++k) {
      const double c = clearance(pts[i - 1] + (pts[i] - pts[i - 1]) * (double(k) / n));
      d.least = std::min(d.least, c);
      d.missing += (target - c) * L / n * ((k == 0 || k == n) ? 0.5 : 1.0);
    }
  }
  return d;
}

}  // namespace

struct PathClearer::Index {
  Cloud cloud;
  std::unique_ptr<KdTree> tree;
  std::vector<Vec3> points, original, moved, head;  // refine()'s buffers, kept across calls
  std::vector<double> reached;                      // clearance per point
};

PathClearer::PathClearer(const ClearanceConfig& cfg) : cfg_(cfg), index_(std::make_unique<Index>()) {
  if (!(cfg.radius > 0) || !(cfg.target >= cfg.radius) || !(cfg.shift >= 0) || !(cfg.reach > 0) || !(cfg.spacing > 0) || !(cfg.step > 0))
    throw std::invalid_argument("path clearance: radius, reach, spacing and step must be positive, target >= radius, shift >= 0");
}
PathClearer::~PathClearer() = default;
PathClearer::PathClearer(PathClearer&&) noexcept = default;

void PathClearer::gather(const MapView& view, const std::vector<Vec3>& polyline) {
  // Every cell a point within `shift` of the polyline needs to know its clearance up to the
  // target (and a step beyond it: the climb compares capped values).
  half_diagonal_ = view.checkCell() * std::sqrt(3.0) / 2;
  auto& pts = index_->cloud.pts;
  pts.clear();
  const double r = cfg_.target + cfg_.step + cfg_.shift + cfg_.spacing;
  if (polyline.size() == 1) view.blockedCells(polyline[0], polyline[0], r, pts);
  for (std::size_t i = 1; i < polyline.size(); ++i) view.blockedCells(polyline[i - 1], polyline[i], r, pts);
  index_->tree.reset();
  if (pts.empty()) return;
  index_->tree = std::make_unique<KdTree>(3, index_->cloud, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  index_->tree->buildIndex();
}

double PathClearer::clearance(const Vec3& p) const {
  const double cap = cfg_.target + cfg_.step;
  if (!index_->tree) return cap;
  std::size_t idx = 0;
  double d2 = 0;
  nanoflann::KNNResultSet<double> res(1);
  res.init(&idx, &d2);
  index_->tree->findNeighbors(res, p.data(), nanoflann::SearchParams());
  return std::min(cap, std::sqrt(d2) - half_diagonal_);
}

std::vector<Vec3> PathClearer::refine(const MapView& view, const std::vector<Vec3>& path) {
  if (path.size() < 2 || cfg_.shift <= 0) {
    ++counts_.unchanged;
    return path;
  }
  auto& pts = index_->points;
  const std::size_t rest = resampleStart(path, cfg_.reach, cfg_.spacing, pts);
  // The cells near the original beginning (its vertices, not the resampled points: the same capsules).
  auto& head = index_->head;
  head.assign(path.begin(), path.begin() + std::ptrdiff_t(std::min(rest, path.size())));
  head.push_back(pts.back());
  gather(view, head);
  auto& original = index_->original;
  original = pts;
  auto capped = [&](const Vec3& p) { return std::min(clearance(p), cfg_.target); };
  const Deficit was = deficit(original, cfg_.step, capped, cfg_.target);
  if (was.least >= cfg_.target) {
    ++counts_.unchanged;
    return path;
  }
  // Climb: every interior point moves to the neighbour (a horizontal step in one of 16
  // directions) with the most clearance, while that gains and stays within `shift` of where it was.
  static const std::array<Vec3, 16> dirs = directions();
  auto& c = index_->reached;
  c.resize(pts.size());
  for (std::size_t i = 0; i < pts.size(); ++i) c[i] = capped(pts[i]);
  // The last point is fixed when it is the path's end, free to move when the path goes on.
  const std::size_t movable_end = rest < path.size() ? pts.size() : pts.size() - 1;
  bool any_moved = false;
  for (int pass = 0; pass < cfg_.passes; ++pass) {
    bool moved = false;
    for (std::size_t i = 1; i < movable_end; ++i) {
      if (c[i] >= cfg_.target) continue;
      Vec3 best = pts[i];
      double best_c = c[i];
      for (const Vec3& d : dirs) {
        const Vec3 q = pts[i] + cfg_.step * d;
        if ((q - original[i]).norm() > cfg_.shift + 1e-9) continue;
        const double cq = capped(q);
        if (cq > best_c + 1e-6) best = q, best_c = cq;
      }
      if (best_c > c[i]) pts[i] = best, c[i] = best_c, moved = true;
    }
    any_moved |= moved;
    if (!moved) break;
  }
  if (!any_moved) {  // the clearance missing lies at the fixed ends, or no step gains
    ++counts_.unchanged;
    return path;
  }
  // Join the points again by the longest chords whose samples keep the least clearance of
  // the points they replace and stay within `shift` of the original (where the cells were
  // gathered); the MAV rests at every vertex.
  auto near_original = [&](const Vec3& p) {
    for (const Vec3& o : original)
      if ((p - o).squaredNorm() <= (cfg_.shift + cfg_.spacing) * (cfg_.shift + cfg_.spacing)) return true;
    return false;
  };
  auto chord_keeps = [&](const Vec3& a, const Vec3& b, double need) {
    const int n = std::max(1, int(std::ceil((b - a).norm() / cfg_.step)));
    for (int k = 1; k < n; ++k) {
      const Vec3 p = a + (b - a) * (double(k) / n);
      if (capped(p) < need - cfg_.step / 2 || !near_original(p)) return false;  // a chord may dip between cell centres
    }
    return true;
  };
  auto& out = index_->moved;
  out.assign(1, pts[0]);
  for (std::size_t a = 0; a + 1 < pts.size();) {
    std::size_t j = a + 1;
    double least = c[a];
    for (std::size_t k = a + 1; k < pts.size(); ++k) {
      least = std::min(least, c[k]);
      if (k == a + 1) continue;
      if (!chord_keeps(pts[a], pts[k], least)) break;  // the first chord that does not keep it ends the run
      j = k;
    }
    out.push_back(pts[j]);
    a = j;
  }
  // Kept only when valid at the bare radius (the real checks), nowhere closer than the
  // original's closest point, and clearer in all (less clearance missing, summed along it).
  const Deficit now = deficit(out, cfg_.step, capped, cfg_.target);
  if (!(now.least >= was.least - 1e-6 && now.missing < was.missing - 1e-6)) {
    ++counts_.not_clearer;
    return path;
  }
  for (std::size_t i = rest; i < path.size(); ++i) out.push_back(path[i]);
  if (!validPath(view, out, cfg_.radius)) {
    ++counts_.invalid;
    return path;
  }
  ++counts_.refined;
  return out;
}

}  // namespace fa::explore
