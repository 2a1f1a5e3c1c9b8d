#include "fa/explore/map_view.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

namespace fa::explore {

using map::Occupancy;

CellCache::CellCache(int log2_slots)
    : table_(std::size_t(1) << std::max(2, log2_slots - 3)),
      bricks_(new Brick[std::size_t(1) << std::max(1, log2_slots - 4)]),
      max_bricks_(std::size_t(1) << std::max(1, log2_slots - 4)),
      shift_(64 - std::max(2, log2_slots - 3)) {}

void CellCache::clear() {
  used_ = bricks_used_ = 0;
  hits_ = misses_ = 0;
  if (++generation_ == 0) {  // wrapped: every stamp could match again
    for (auto& s : table_) s.generation = 0;
    generation_ = 1;
  }
}

std::int64_t CellCache::findBrick(std::uint64_t bk) const {
  if (last_generation_ == generation_ && last_key_ == bk) return last_brick_;
  const std::size_t mask = table_.size() - 1;
  for (std::size_t i = slot(bk);; i = (i + 1) & mask) {
    const Slot& s = table_[i];
    if (s.generation != generation_) return -1;
    if (s.key == bk) {
      last_key_ = bk, last_brick_ = s.brick, last_generation_ = generation_;
      return s.brick;
    }
  }
}

std::int64_t CellCache::brick(std::uint64_t bk, bool create) {
  const std::int64_t b = findBrick(bk);
  if (b >= 0 || !create || full()) return b;
  const std::size_t mask = table_.size() - 1;
  std::size_t i = slot(bk);
  while (table_[i].generation == generation_) i = (i + 1) & mask;
  const auto nb = std::uint32_t(bricks_used_++);
  table_[i] = {bk, nb, generation_};
  bricks_[nb].present = 0;
  last_key_ = bk, last_brick_ = nb, last_generation_ = generation_;
  return nb;
}

const std::uint64_t* CellCache::find(std::uint64_t key) const {
  const std::int64_t b = findBrick(key & kBrickMask);
  const int l = local(key);
  if (b >= 0 && ((bricks_[std::size_t(b)].present >> l) & 1)) {
    ++hits_;
    return &bricks_[std::size_t(b)].values[l];
  }
  ++misses_;
  return nullptr;
}

void CellCache::insert(std::uint64_t key, std::uint64_t value) {
  const std::int64_t b = brick(key & kBrickMask, true);
  if (b < 0) return;
  Brick& br = bricks_[std::size_t(b)];
  const int l = local(key);
  used_ += !((br.present >> l) & 1);
  br.present |= std::uint64_t(1) << l;
  br.values[l] = value;
}

namespace {

// A cell of the W grid at `scale`, with what is kept for it (kind: 0 the state, 1 the log-odds).
std::uint64_t cellKey(const Eigen::Vector3i& c, int scale, int kind) {
  const auto u = [](int v) { return std::uint64_t(std::uint32_t(v + (1 << 19)) & 0xFFFFFu); };
  return (std::uint64_t(kind) << 63) | (std::uint64_t(scale & 7) << 60) | (u(c.x()) << 40) | (u(c.y()) << 20) | u(c.z());
}

// One submap's part of a cell's combined state (MapView::state): occupied in any submap,
// free in a trusted one. Returns false once settled (occupied).
struct StateFold {
  bool free = false, occupied = false;
};
bool foldState(const submap::Submap& s, const Vec3& p_W, int scale, std::uint64_t trust_from, StateFold& f);

// One submap's part of a cell's log-odds (MapView::logOdds). Returns false once settled.
struct LogOddsFold {
  bool occupied = false;
  std::optional<float> best;
};
bool foldLogOdds(const submap::Submap& s, const Vec3& p_W, int scale, std::uint64_t trust_from, LogOddsFold& f) {
  const auto d = s.map.data(s.T_KW * p_W, scale);
  if (!d || !d->weight) return true;
  if (d->occupancy > s.map.config().occupied_threshold) {
    f.occupied = true;
    f.best = d->occupancy;
    return false;
  }
  if (!d->observed) return true;                // partly observed and not occupied: counted as unknown
  if (s.keyframe_id < trust_from) return true;  // free space from before a loss: counted as unknown
  const float l = d->mean_occupancy;
  if (!f.best || l > *f.best) f.best = l;
  return true;
}

Occupancy stateOf(const StateFold& f) { return f.occupied ? Occupancy::Occupied : f.free ? Occupancy::Free : Occupancy::Unknown; }

// The static table's entries: the fold over the first n members, n in bits 40-55.
constexpr int kMembersShift = 40;
std::size_t foldedMembers(std::uint64_t v) { return std::size_t((v >> kMembersShift) & 0xFFFFu); }

// A fold kept in 64 bits (below the members' bits): the state as bit 0 free, bit 1 occupied;
// the log-odds as bits 0-31 the float, bit 32 known, bit 33 occupied.
std::uint64_t packFold(const StateFold& f) { return (std::uint64_t(f.occupied) << 1) | std::uint64_t(f.free); }
void unpackFold(std::uint64_t v, StateFold& f) { f.free = v & 1, f.occupied = (v >> 1) & 1; }
std::uint64_t packFold(const LogOddsFold& f) {
  std::uint32_t bits = 0;
  if (f.best) std::memcpy(&bits, &*f.best, sizeof bits);
  return (std::uint64_t(f.occupied) << 33) | (std::uint64_t(f.best.has_value()) << 32) | bits;
}
void unpackFold(std::uint64_t v, LogOddsFold& f) {
  f.occupied = (v >> 33) & 1;
  f.best.reset();
  if ((v >> 32) & 1) {
    const auto bits = std::uint32_t(v);
    float l;
    std::memcpy(&l, &bits, sizeof l);
    f.best = l;
  }
}

}  // namespace

void StaticCells::reset() {
  if (!order_.empty() || cells_.size()) ++resets_;
  order_.clear();
  is_static_.clear();
  cells_.clear();
}

double StaticCells::displacement(const submap::SubmapManager& m, std::size_t i, const Transform& T_join) {
  // A point's displacement is affine in the point, so its largest over the box is at a corner.
  const Eigen::AlignedBox3d& b_K = m.knownBoundsK(i);
  const Transform& T_now = m.submap(i).T_WK;
  if (b_K.isEmpty()) return (T_now.translation() - T_join.translation()).norm();
  double d = 0;
  for (int c = 0; c < 8; ++c) {
    const Vec3 p_K = b_K.corner(Eigen::AlignedBox3d::CornerType(c));
    d = std::max(d, (T_now * p_K - T_join * p_K).norm());
  }
  return d;
}

void StaticCells::refresh(const submap::SubmapManager& m, std::uint64_t trust_from) {
  const std::size_t n = m.size();
  const auto seenOf = [&m](std::size_t i) {
    const submap::Submap& s = m.submap(i);
    return Seen{s.keyframe_id, s.content_version, s.pose_version};
  };
  bool keep = trust_from == trust_ && order_.size() < 0xFFFF && !cells_.full() && is_static_.size() <= n;
  // A member unchanged since it joined is unchanged since the last refresh (which checked it);
  // a moved one is kept while it stays within half the tolerance of where it joined, so any
  // two of its poses since lie within the tolerance of each other.
  bool moved = false;
  for (std::size_t k = 0; keep && k < order_.size(); ++k) {
    const std::size_t i = order_[k];
    const Seen now = seenOf(i);
    keep = now.sameContent(seen_[i]);
    if (keep && now.pose != seen_[i].pose) {
      keep = !exact() && 2 * displacement(m, i, T_join_[i]) <= move_tolerance_;
      moved = true;
    }
  }
  if (!keep) reset();
  else if (moved) ++moves_kept_;
  trust_ = trust_from;
  is_static_.resize(n, 0);
  T_join_.resize(n);
  // Join: not the active submap (the newest: it changes at every integrated frame), and its
  // content unchanged over the last join_after refreshes (a move does not count: a member
  // folds in at the pose it has when it joins).
  seen_.resize(n), stable_.resize(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    const Seen now = seenOf(i);
    stable_[i] = now.sameContent(seen_[i]) ? stable_[i] + 1 : 0;
    seen_[i] = now;
    if (is_static_[i] || i + 1 == n || stable_[i] < join_after_ || order_.size() >= 0xFFFF) continue;
    order_.push_back(i);
    is_static_[i] = 1;
    T_join_[i] = m.submap(i).T_WK;
  }
}

map::Occupancy cellState(const map::OccupancyMap& m, const Vec3& p_K, int scale) {
  const auto d = m.data(p_K, scale);
  if (!d || !d->weight) return Occupancy::Unknown;
  if (d->occupancy > m.config().occupied_threshold) return Occupancy::Occupied;  // max-pooled: any voxel
  if (d->observed && d->occupancy < m.config().free_threshold) return Occupancy::Free;
  return Occupancy::Unknown;
}

MapView::MapView(const submap::SubmapManager& submaps) : submaps_(submaps), voxel_(submaps.mapConfig().voxel_size) {
  // Culling (with the SLAM in the loop a mission holds a hundred submaps): a query looks only
  // at the submaps whose known box (W) may hold its cell. The test keeps the unculled
  // reference (MapView.CullingAgreesWithEverySubmap).
  boxes_W_.reserve(submaps.size());
  for (std::size_t i = 0; i < submaps.size(); ++i) {
    const Eigen::AlignedBox3d& b_K = submaps.knownBoundsK(i);
    Eigen::AlignedBox3d b_W;
    if (!b_K.isEmpty())
      for (int c = 0; c < 8; ++c) b_W.extend(submaps.submap(i).T_WK * b_K.corner(Eigen::AlignedBox3d::CornerType(c)));
    boxes_W_.push_back(b_W);
  }
}

namespace {

bool foldState(const submap::Submap& s, const Vec3& p_W, int scale, std::uint64_t trust_from, StateFold& f) {
  const Occupancy o = cellState(s.map, s.T_KW * p_W, scale);
  f.occupied |= o == Occupancy::Occupied;
  f.free |= o == Occupancy::Free && s.keyframe_id >= trust_from;
  return !f.occupied;
}

}  // namespace

bool MapView::mayHold(std::size_t i, const Vec3& p_W, int scale) const {
  // The cell holding p_W at `scale` holds data only if it meets the submap's known box; it
  // lies within one cell edge of p_W along the submap's axes, so within two along W's.
  const double pad = 2 * voxel_ * double(1 << scale);
  const auto& b = boxes_W_[i];
  return !b.isEmpty() && !(p_W.array() < b.min().array() - pad).any() && !(p_W.array() > b.max().array() + pad).any();
}

template <class F>
void MapView::forSubmapsAt(const Vec3& p_W, int scale, F&& f) const {
  for (std::size_t i = 0; i < submaps_.size(); ++i)
    if (mayHold(i, p_W, scale) && !f(submaps_.submap(i))) return;
}

void MapView::setStatic(StaticCells* statics) {
  static_ = statics;
  dynamic_.clear();
  if (statics)
    for (std::size_t i = 0; i < submaps_.size(); ++i)
      if (!statics->isStatic(i)) dynamic_.push_back(i);
}

map::Occupancy MapView::state(const Vec3& p_W, int scale) const {
  StateFold f;
  forSubmapsAt(p_W, scale, [&](const submap::Submap& s) { return foldState(s, p_W, scale, trust_from_, f); });
  return stateOf(f);
}

template <class Fold, class Step>
void MapView::foldThroughStatic(const Eigen::Vector3i& c, const Vec3& p_W, int scale, int kind, Fold& f, Step&& step) const {
  // The static members: what the table holds, with the members that joined since folded in.
  const auto& members = static_->members();
  CellCache& table = static_->cells();
  const std::uint64_t key = cellKey(c, scale, kind);
  std::size_t folded = 0;
  if (const std::uint64_t* v = table.find(key)) {
    folded = foldedMembers(*v);
    unpackFold(*v, f);
  }
  if (folded < members.size()) {
    for (std::size_t k = folded; k < members.size() && !f.occupied; ++k)
      if (mayHold(members[k], p_W, scale)) step(submaps_.submap(members[k]));
    table.insert(key, (std::uint64_t(members.size()) << kMembersShift) | packFold(f));
  }
  // The others, directly.
  for (std::size_t k = 0; k < dynamic_.size() && !f.occupied; ++k)
    if (mayHold(dynamic_[k], p_W, scale)) step(submaps_.submap(dynamic_[k]));
}

map::Occupancy MapView::cellStateUncached(const Eigen::Vector3i& c, const Vec3& p_W) const {
  if (!useStatic()) return state(p_W, check_scale_);
  StateFold f;
  foldThroughStatic(c, p_W, check_scale_, 0, f, [&](const submap::Submap& s) { foldState(s, p_W, check_scale_, trust_from_, f); });
  return stateOf(f);
}

bool MapView::freeOf(map::Occupancy o, const Vec3& p_W) const {
  return o == Occupancy::Free || (o == Occupancy::Unknown && free_radius_ > 0 && (p_W - free_centre_).norm() <= free_radius_);
}

bool MapView::freePoint(const Vec3& p_W) const { return freeOf(state(p_W, check_scale_), p_W); }

bool MapView::freeCell(const Eigen::Vector3i& c, const Vec3& centre_W) const {
  // The check-scale cell c (centre centre_W): its state, memoised.
  Occupancy o;
  const std::uint64_t key = cellKey(c, check_scale_, 0);
  if (const std::uint64_t* v = cache_ ? cache_->find(key) : nullptr) {
    o = Occupancy(*v);
  } else {
    o = cellStateUncached(c, centre_W);
    if (cache_) cache_->insert(key, std::uint64_t(o));
  }
  return freeOf(o, centre_W);
}

template <class F>
bool MapView::everyCapsuleCell(const Vec3& a, const Vec3& b, double r, F&& f) const {
  // Every cell of the check scale whose centre lies within r + half its diagonal of the
  // segment a-b, while f(cell, centre) holds.
  const double cell = checkCell();
  const double reach = r + cell * std::sqrt(3.0) / 2;
  const Vec3 lo = a.cwiseMin(b) - Vec3::Constant(reach), hi = a.cwiseMax(b) + Vec3::Constant(reach);
  const Eigen::Vector3i i0 = (lo / cell).array().floor().cast<int>(), i1 = (hi / cell).array().floor().cast<int>();
  const Vec3 ab = b - a;
  const double L2 = ab.squaredNorm();
  for (int z = i0.z(); z <= i1.z(); ++z)
    for (int y = i0.y(); y <= i1.y(); ++y)
      for (int x = i0.x(); x <= i1.x(); ++x) {
        const Vec3 p = (Vec3(x, y, z) + Vec3::Constant(0.5)) * cell;
        const double u = L2 > 0 ? std::clamp((p - a).dot(ab) / L2, 0.0, 1.0) : 0.0;
        if ((p - (a + u * ab)).squaredNorm() > reach * reach) continue;
        if (!f(Eigen::Vector3i(x, y, z), p)) return false;
      }
  return true;
}

bool MapView::freeCapsule(const Vec3& a, const Vec3& b, double r) const {
  // Every cell of the check scale whose centre lies within r + half its diagonal of the
  // segment must be free: an occupied (or unknown) voxel within r of the segment lies in such
  // a cell (max-pooled: the cell is occupied when any voxel in it is). No sampling gaps, so
  // no thin plate (a tabletop's edge) can slip between samples.
  const Vec3 ab = b - a;
  // Leaving the robot's own body (assumeBodyFree): cells in it not ahead of the motion are left behind.
  const bool from_body = body_radius_ > 0 && (a - body_centre_).squaredNorm() < 1e-18;
  return everyCapsuleCell(a, b, r, [&](const Eigen::Vector3i& c, const Vec3& p) {
    if (from_body && (p - a).norm() <= body_radius_ && ab.dot(p - a) <= 0) return true;
    return freeCell(c, p);
  });
}

void MapView::blockedCells(const Vec3& a, const Vec3& b, double r, std::vector<Vec3>& out) const {
  everyCapsuleCell(a, b, r, [&](const Eigen::Vector3i& c, const Vec3& p) {
    if (!freeCell(c, p)) out.push_back(p);
    return true;
  });
}

std::optional<float> MapView::logOdds(const Vec3& p_W, int scale, bool& occupied) const {
  LogOddsFold f;
  forSubmapsAt(p_W, scale, [&](const submap::Submap& s) { return foldLogOdds(s, p_W, scale, trust_from_, f); });
  occupied = f.occupied;
  return f.best;
}

std::optional<float> MapView::logOddsUncached(const Eigen::Vector3i& c, const Vec3& p_W, int scale, bool& occupied) const {
  if (!useStatic()) return logOdds(p_W, scale, occupied);
  LogOddsFold f;
  foldThroughStatic(c, p_W, scale, 1, f, [&](const submap::Submap& s) { foldLogOdds(s, p_W, scale, trust_from_, f); });
  occupied = f.occupied;
  return f.best;
}

std::optional<float> MapView::cellLogOdds(const Vec3& p_W, int scale, bool& occupied) const {
  const double edge = voxel_ * double(1 << scale);
  const Eigen::Vector3i c = (p_W / edge).array().floor().cast<int>();
  const std::uint64_t key = cellKey(c, scale, 1);
  LogOddsFold f;
  if (const std::uint64_t* v = cache_ ? cache_->find(key) : nullptr) {
    unpackFold(*v, f);
  } else {
    f.best = logOddsUncached(c, (c.cast<double>() + Vec3::Constant(0.5)) * edge, scale, f.occupied);
    if (cache_) cache_->insert(key, packFold(f));
  }
  occupied = f.occupied;
  return f.best;
}

}  // namespace fa::explore
