// Tests of the exploration stage: frontiers against a brute-force scan, the entropy gain
// against hand-computed cases, w_j and the cube NMS, path validity, the MAV's limits, and a
// short deterministic mission that finds a visible object.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <unordered_map>

#include <gtest/gtest.h>

#include "fa/dataset/test_util.hpp"
#include "fa/explore/frontiers.hpp"
#include "fa/explore/gain.hpp"
#include "fa/explore/mav.hpp"
#include "fa/explore/map_view.hpp"
#include "fa/explore/path_clearance.hpp"
#include "fa/explore/path_planner.hpp"
#include "fa/explore/planner.hpp"
#include "fa/map/map_test_util.hpp"
#include "fa/pipeline/mission.hpp"
#include "fa/sim/test_scene.hpp"

namespace fa::explore {
namespace {

using map::test::AnalyticScene;

// A map of the analytic scene (floor and a box) seen from views all around the box.
std::vector<Transform> aroundPoses(const AnalyticScene& s) {
  const Vec3 c = s.box.center();
  std::vector<Transform> poses;
  for (int k = 0; k < 8; ++k) {
    const double a = 2 * M_PI * k / 8;
    poses.push_back(map::test::lookAt(c + Vec3(1.6 * std::cos(a), 1.6 * std::sin(a), 0.9), c));
  }
  return poses;
}

submap::SubmapManager managerOf(const map::OccupancyMap& m) {
  submap::SubmapManager mgr(submap::SubmapConfig{}, m.config(), 0);
  mgr.addSubmap(0, Transform::Identity(), map::OccupancyMap(m), features::SegmentTable(0, features::FusionConfig{}));
  return mgr;
}

TEST(Frontiers, IncrementalUpdateMatchesBruteForceScan) {
  const AnalyticScene scene;
  map::OccupancyMap m(map::test::testMapConfig());
  m.trackChanges(true);
  const auto cam = map::test::testCamera();
  FrontierMap fm(0.05, 0.2, 0.2);
  cv::Mat depth, colour, ids;
  Eigen::AlignedBox3i all;
  for (const auto& T : aroundPoses(scene)) {
    scene.render(cam, T, m.config().far_plane, depth, colour, ids);
    m.integrate(map::IntegrationInput::registered(depth, &colour, &ids, cam, T));
    submap::SubmapChanges ch;
    ch.voxels[0] = m.lastChangedVoxels();
    all.extend(ch.voxels[0]);
    const auto mgr = managerOf(m);
    // The reach box (what this frame could change) clips the update, as the mission does.
    const Eigen::AlignedBox3d reach(T.translation() - Vec3::Constant(4.5), T.translation() + Vec3::Constant(4.5));
    fm.update(mgr, ch, reach);
  }
  // Brute force over the whole observed box (in cells), grown by a cell.
  const int half = m.config().map_size / 2;
  Eigen::AlignedBox3i cells;
  cells.min() = ((all.min().cast<double>() - Vec3::Constant(half)) * 0.05 / 0.2).array().floor().cast<int>().matrix() - Eigen::Vector3i::Ones();
  cells.max() = ((all.max().cast<double>() - Vec3::Constant(half)) * 0.05 / 0.2).array().ceil().cast<int>().matrix() + Eigen::Vector3i::Ones();
  const auto ref = scanFrontiers(m, 0.2, cells);
  const auto inc = fm.local(0);
  ASSERT_GT(ref.size(), 50u);
  ASSERT_EQ(inc.size(), ref.size());
  for (std::size_t i = 0; i < ref.size(); ++i) EXPECT_EQ(inc[i], ref[i]) << i;
  // A frontier is free with an unknown face neighbour.
  const auto mgr = managerOf(m);
  for (const auto& f : fm.global(mgr)) {
    EXPECT_EQ(cellState(m, f.centre_W, 2), map::Occupancy::Free);
    bool unknown = false;
    for (int a = 0; a < 3; ++a)
      for (int sgn : {-1, 1}) {
        Vec3 q = f.centre_W;
        q[a] += sgn * 0.2;
        unknown |= cellState(m, q, 2) == map::Occupancy::Unknown;
      }
    EXPECT_TRUE(unknown);
  }
  // Clusters partition the frontier cells.
  const auto g = fm.global(mgr);
  std::size_t n = 0;
  for (const auto& c : clusterFrontiers(g, 0.2)) n += c.members.size();
  EXPECT_EQ(n, g.size());
}

TEST(Frontiers, ACellSizeThatIsNoMapScaleIsRefused) { EXPECT_THROW(FrontierMap(0.05, 0.3, 1.0), std::invalid_argument); }

TEST(Gain, EntropyOfLogOdds) {
  EXPECT_NEAR(entropyBits(0), 1.0, 1e-12);
  EXPECT_NEAR(entropyBits(std::log(3.0)), 0.811278124459, 1e-9);  // p = 3/4
  EXPECT_NEAR(entropyBits(-std::log(3.0)), 0.811278124459, 1e-9);
  EXPECT_NEAR(entropyBits(-5.015), 0.0573, 1e-3);
}

TEST(Gain, UnknownSpaceIsOneBitPerStep) {
  GainConfig cfg;
  const OccupancyField unknown = [](const Vec3&, int, bool& occ) -> std::optional<float> {
    occ = false;
    return std::nullopt;
  };
  const Gain g = informationGain(unknown, 0.05, Vec3::Zero(), cfg);
  EXPECT_NEAR(g.gain, 1.0, 1e-12);
  for (double c : g.columns) EXPECT_NEAR(c, 1.0, 1e-12);
}

TEST(Gain, HandComputedWallAndFreeSpace) {
  // Free space of log-odds -2 everywhere, an occupied wall at x >= 2 m. One ray per column
  // (polar = 1) at elevation 0; steps of 0.1 m from the near plane 0.4 m to 4 m: 37 steps.
  GainConfig cfg;
  cfg.polar = 1;
  cfg.vfov = 1e-6;
  cfg.pitch = 0;
  const OccupancyField field = [](const Vec3& p, int, bool& occ) -> std::optional<float> {
    occ = p.x() >= 2.0 - 1e-9;
    return occ ? 5.0f : -2.0f;
  };
  const Gain g = informationGain(field, 0.05, Vec3::Zero(), cfg);
  const double H = entropyBits(-2);  // 0.5270
  // Azimuth 0: steps k = 4..19 (0.4..1.9 m) before the wall at 2.0 m: 16 of 37.
  EXPECT_NEAR(g.columns[0], 16 * H / 37, 1e-9);
  // Azimuth 180: no wall, all 37 steps.
  EXPECT_NEAR(g.columns[18], H, 1e-9);
  // The best 80-degree window (8 columns) faces away from the wall: its centre is the yaw.
  EXPECT_NEAR(g.gain, H, 1e-9);
  EXPECT_GT(std::abs(g.yaw), M_PI / 2);
}

TEST(Semantic, WeightIsTheCubesCosineOrHalfBeta) {
  const double beta = 0.5;
  std::vector<SemanticCube> cubes(2);
  cubes[0].box_W = Eigen::AlignedBox3d(Vec3(0, 0, 0), Vec3(1, 1, 1));
  cubes[0].score = 0.7f;
  cubes[1].box_W = Eigen::AlignedBox3d(Vec3(0.5, 0, 0), Vec3(1.5, 1, 1));
  cubes[1].score = 0.6f;
  EXPECT_NEAR(semanticWeight(Vec3(0.2, 0.5, 0.5), cubes, beta), 0.7, 1e-6);
  EXPECT_NEAR(semanticWeight(Vec3(0.8, 0.5, 0.5), cubes, beta), 0.7, 1e-6);  // in both: the best
  EXPECT_NEAR(semanticWeight(Vec3(1.2, 0.5, 0.5), cubes, beta), 0.6, 1e-6);
  EXPECT_NEAR(semanticWeight(Vec3(3, 3, 3), cubes, beta), 0.25, 1e-12);
  // A cube below beta does not count (equation (2): cos >= beta).
  cubes[0].score = 0.4f;
  EXPECT_NEAR(semanticWeight(Vec3(0.2, 0.5, 0.5), cubes, beta), 0.25, 1e-12);
}

TEST(Semantic, CubeNmsKeepsTheBestOfOverlappingCubes) {
  auto cube = [](double x, float s) {
    SemanticCube c;
    c.box_W = Eigen::AlignedBox3d(Vec3(x, 0, 0), Vec3(x + 1, 1, 1));
    c.score = s;
    return c;
  };
  // IoU of cubes shifted by 0.2 m: 0.8 / 1.2 = 0.667; by 0.7 m: 0.3 / 1.7 = 0.176.
  EXPECT_NEAR(boxIoU(cube(0, 1).box_W, cube(0.2, 1).box_W), 0.8 / 1.2, 1e-12);
  const auto kept = cubeNms({cube(0, 0.6f), cube(0.2, 0.8f), cube(0.9, 0.7f), cube(5, 0.55f)}, 0.3);
  ASSERT_EQ(kept.size(), 3u);
  EXPECT_FLOAT_EQ(kept[0].score, 0.8f);  // the best first; the 0.6 one (IoU 0.667 with it) dropped
  EXPECT_FLOAT_EQ(kept[1].score, 0.7f);  // IoU with the best: 0.3 / 1.7 < 0.3, kept
  EXPECT_FLOAT_EQ(kept[2].score, 0.55f);
}

TEST(Semantic, ACubeLiesInTheFlightBandSoViewsCanBeSampledInIt) {
  // A floor segment (centroid at z = 0) with the flight band [0.7, 1.9]: the paper's 1 m cube
  // would span z -0.5..0.5, wholly below any position of the robot; its centre is lifted to
  // the band's bottom, its size kept.
  const auto floor = segmentCube(Vec3(2, 4, 0), 1.0, 0.7, 1.9);
  EXPECT_TRUE(floor.min().isApprox(Vec3(1.5, 3.5, 0.2)));
  EXPECT_TRUE(floor.max().isApprox(Vec3(2.5, 4.5, 1.2)));
  EXPECT_TRUE(floor.contains(Vec3(2, 4, 0.7)));
  // A ceiling lamp comes down to the band's top; a segment in the band keeps its cube.
  EXPECT_NEAR(segmentCube(Vec3(0, 0, 2.6), 1.0, 0.7, 1.9).center().z(), 1.9, 1e-12);
  EXPECT_TRUE(segmentCube(Vec3(1, 1, 1.2), 1.0, 0.7, 1.9).center().isApprox(Vec3(1, 1, 1.2)));
  // Without a band (the defaults) it is the paper's cube.
  EXPECT_TRUE(segmentCube(Vec3(2, 4, 0), 1.0).center().isApprox(Vec3(2, 4, 0)));
}

TEST(Semantic, TheFrontiersNearACubeAreTheOnesWithinReachOfIt) {
  std::vector<SemanticCube> cubes(2);
  cubes[0].box_W = Eigen::AlignedBox3d(Vec3(0, 0, 0), Vec3(1, 1, 1));
  cubes[1].box_W = Eigen::AlignedBox3d(Vec3(5, 0, 0), Vec3(6, 1, 1));
  std::vector<FrontierCell> f;
  for (double x : {0.5, 1.9, 2.1, 3.0, 4.2, 6.5, 7.1}) f.push_back({Vec3(x, 0.5, 0.5), 0, Eigen::Vector3i::Zero()});
  // The slow reference: the distance to the nearest point of each box, by clamping.
  const double reach = 1.0;
  std::vector<std::size_t> expected;
  for (std::size_t i = 0; i < f.size(); ++i)
    for (const auto& c : cubes) {
      const Vec3 q = f[i].centre_W.cwiseMax(c.box_W.min()).cwiseMin(c.box_W.max());
      if ((q - f[i].centre_W).norm() <= reach) {
        expected.push_back(i);
        break;
      }
    }
  EXPECT_EQ(frontiersNearCubes(f, cubes, reach), expected);
  EXPECT_EQ(expected, (std::vector<std::size_t>{0, 1, 4, 5}));  // inside, 0.9 m, 0.8 m, 0.5 m away
  EXPECT_TRUE(frontiersNearCubes(f, {}, reach).empty());
}

class PathsInAMap : public ::testing::Test {
 protected:
  void SetUp() override {
    m_ = map::OccupancyMap(map::test::testMapConfig());
    const auto cam = map::test::testCamera();
    cv::Mat depth, colour, ids;
    for (const auto& T : aroundPoses(scene_)) {
      scene_.render(cam, T, m_.config().far_plane, depth, colour, ids);
      m_.integrate(map::IntegrationInput::registered(depth, &colour, &ids, cam, T));
    }
    mgr_ = std::make_unique<submap::SubmapManager>(managerOf(m_));
    cfg_.radius = 0.1;
    cfg_.z_min = 0.25;
    cfg_.z_max = 0.45;
  }
  /// In front of the box and behind it, low enough that the straight line between crosses it,
  /// and a sampling box around it.
  Vec3 frontOfBox() const { return scene_.box.center() - Vec3(0.9, 0, scene_.box.center().z() - 0.35); }
  Vec3 behindBox() const { return scene_.box.center() + Vec3(0.9, 0, 0.35 - scene_.box.center().z()); }
  Eigen::AlignedBox3d aroundBox() const { return {scene_.box.center() - Vec3(2, 2, 1), scene_.box.center() + Vec3(2, 2, 1)}; }
  /// Every point of `path`, 1 cm apart, is known free and at least `radius` from the true
  /// surfaces (less a voxel's half diagonal: the map's surface is quantised), except within
  /// `skip` of `skip_centre`.
  void expectClear(const MapView& view, const std::vector<Vec3>& path, double radius, const Vec3& skip_centre = Vec3::Zero(),
                   double skip = 0) const {
    for (std::size_t i = 1; i < path.size(); ++i) {
      const Vec3 a = path[i - 1], b = path[i];
      const int n = int(std::ceil((b - a).norm() / 0.01));
      for (int k = 0; k <= n; ++k) {
        const Vec3 p = a + (b - a) * (double(k) / n);
        if ((p - skip_centre).norm() < skip) continue;
        EXPECT_TRUE(view.freePoint(p));
        EXPECT_GE(scene_.distance(p), radius - 0.0433) << p.transpose();
      }
    }
  }
  /// The MAV of the paths' settings (radius and flight band).
  MavConfig mav() const {
    MavConfig m;
    m.radius = cfg_.radius;
    m.z_min = cfg_.z_min;
    m.z_max = cfg_.z_max;
    return m;
  }
  /// 30 frontier cells at free points within 1.8 m of the box (x, y), 0.35 m high, seeded.
  std::vector<FrontierCell> freeFrontiers(const MapView& view, std::uint64_t seed) const {
    const Vec3 c = scene_.box.center();
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(-1.8, 1.8);
    std::vector<FrontierCell> frontiers;
    while (frontiers.size() < 30) {
      const Vec3 p(c.x() + U(rng), c.y() + U(rng), 0.35);
      if (view.freeSphere(p, cfg_.radius)) frontiers.push_back({p, 0, Eigen::Vector3i::Zero()});
    }
    return frontiers;
  }
  AnalyticScene scene_;
  map::OccupancyMap m_;
  std::unique_ptr<submap::SubmapManager> mgr_;
  PathConfig cfg_;
};

TEST_F(PathsInAMap, NoPathEntersOccupiedOrUnknownSpace) {
  seedOmpl(7);
  const MapView view(*mgr_);
  const PathPlanner planner(cfg_);
  const Vec3 c = scene_.box.center();
  const Vec3 start = frontOfBox(), goal = behindBox();
  ASSERT_TRUE(view.freeSphere(start, cfg_.radius));
  ASSERT_TRUE(view.freeSphere(goal, cfg_.radius));
  EXPECT_FALSE(view.freeSegment(start, goal, cfg_.radius));  // through the box
  const Eigen::AlignedBox3d bounds = aroundBox();
  const auto path = planner.plan(view, start, goal, bounds);
  ASSERT_TRUE(path.has_value());
  EXPECT_GT(pathLength(*path), (goal - start).norm() + 0.1);  // it went round
  EXPECT_LE((path->back() - goal).norm(), cfg_.goal_radius + 1e-9);
  expectClear(view, *path, cfg_.radius);
  // A goal in unknown space (inside the box, or far outside the observed map) has no path.
  EXPECT_FALSE(planner.plan(view, start, c, bounds).has_value());
  EXPECT_FALSE(planner.plan(view, start, Vec3(6, 6, 0.35), bounds).has_value());
  // Segments into unknown space are refused.
  EXPECT_FALSE(view.freeSegment(start, Vec3(6, 0, 0.35), cfg_.radius));
}

/// n submaps of the analytic scene, submap k from every n-th view starting at k, anchored at
/// a pose rotated by k * angle about `axis` and moved by k * step + offset.
submap::SubmapManager rotatedSubmaps(const AnalyticScene& scene, int n, double angle, const Vec3& axis, const Vec3& step, const Vec3& offset) {
  const auto cam = map::test::testCamera();
  const auto cfg = map::test::testMapConfig();
  const auto views = aroundPoses(scene);
  submap::SubmapManager mgr(submap::SubmapConfig{}, cfg, 0);
  for (int k = 0; k < n; ++k) {
    const Transform T_WK = makeTransform(Eigen::AngleAxisd(angle * k, axis.normalized()).toRotationMatrix(), step * k + offset);
    map::OccupancyMap m(cfg);
    cv::Mat depth, colour, ids;
    for (int v = k; v < int(views.size()); v += n) {
      scene.render(cam, views[std::size_t(v)], cfg.far_plane, depth, colour, ids);
      m.integrate(map::IntegrationInput::registered(depth, &colour, &ids, cam, T_WK.inverse() * views[std::size_t(v)]));
    }
    mgr.addSubmap(std::uint64_t(k), T_WK, std::move(m), features::SegmentTable(0, features::FusionConfig{}));
  }
  return mgr;
}

TEST(MapView, CullingAgreesWithEverySubmap) {
  // Three submaps of the analytic scene, each from a few of the views, anchored at different
  // (rotated) poses: MapView's culled state and log-odds against the plain combination over
  // every submap, at random points and every scale from a voxel to four blocks.
  const AnalyticScene scene;
  const auto cfg = map::test::testMapConfig();
  const submap::SubmapManager mgr = rotatedSubmaps(scene, 3, 0.4, Vec3(0.2, 0.3, 1), Vec3(0.3, -0.2, 0), Vec3(0, 0, 0.1));
  const MapView view(mgr);
  std::mt19937 rng(5);
  const Vec3 c = scene.box.center();
  std::uniform_real_distribution<double> U(-3, 3);
  std::size_t known = 0;
  for (int i = 0; i < 20000; ++i) {
    const Vec3 p = c + Vec3(U(rng), U(rng), U(rng) / 2);
    const int scale = i % 6;
    bool occupied = false, free = false;
    std::optional<float> best;
    bool best_occupied = false;
    for (std::size_t k = 0; k < mgr.size(); ++k) {
      const auto& sm = mgr.submap(k);
      const auto o = cellState(sm.map, sm.T_KW * p, scale);
      occupied |= o == map::Occupancy::Occupied;
      free |= o == map::Occupancy::Free;
      const auto d = sm.map.data(sm.T_KW * p, scale);
      if (best_occupied || !d || !d->weight) continue;
      if (d->occupancy > cfg.occupied_threshold) {
        best = d->occupancy, best_occupied = true;
      } else if (d->observed && (!best || d->mean_occupancy > *best)) {
        best = d->mean_occupancy;
      }
    }
    const auto want = occupied ? map::Occupancy::Occupied : free ? map::Occupancy::Free : map::Occupancy::Unknown;
    ASSERT_EQ(view.state(p, scale), want) << p.transpose() << " scale " << scale;
    bool occ = false;
    const auto l = view.logOdds(p, scale, occ);
    ASSERT_EQ(occ, best_occupied) << p.transpose() << " scale " << scale;
    ASSERT_EQ(l.has_value(), best.has_value()) << p.transpose() << " scale " << scale;
    if (l) {
      ASSERT_FLOAT_EQ(*l, *best);
    }
    known += want != map::Occupancy::Unknown;
  }
  EXPECT_GT(known, 2000u);  // the points probe known space, not only empty space
}

// After an unrecovered tracking loss, free space counts only in submaps anchored at or after
// the keyframe the planner is told (LiveSlamPoses::connectedSince); occupied space still
// counts everywhere.
TEST_F(PathsInAMap, FreeSpaceFromBeforeALossIsNotTrusted) {
  // Two submaps of the same views: keyframe 0 (before the loss) and keyframe 7 (after it),
  // the second holding only the views of the box's -x side.
  submap::SubmapManager mgr(submap::SubmapConfig{}, m_.config(), 0);
  const auto cam = map::test::testCamera();
  map::OccupancyMap before(m_.config()), after(m_.config());
  cv::Mat depth, colour, ids;
  const auto poses = aroundPoses(scene_);
  for (const auto& T : poses) {
    scene_.render(cam, T, m_.config().far_plane, depth, colour, ids);
    before.integrate(map::IntegrationInput::registered(depth, &colour, &ids, cam, T));
  }
  scene_.render(cam, poses.front(), m_.config().far_plane, depth, colour, ids);
  after.integrate(map::IntegrationInput::registered(depth, &colour, &ids, cam, poses.front()));
  const submap::Submap* s_after = nullptr;
  mgr.addSubmap(0, Transform::Identity(), std::move(before), features::SegmentTable(0, features::FusionConfig{}));
  mgr.addSubmap(7, Transform::Identity(), std::move(after), features::SegmentTable(0, features::FusionConfig{}));
  s_after = &mgr.submap(1);
  MapView view(mgr);
  std::mt19937 rng(3);
  const Vec3 c = scene_.box.center();
  std::uniform_real_distribution<double> U(-2, 2);
  std::size_t free_before = 0, free_after = 0, occupied = 0;
  for (int i = 0; i < 4000; ++i) {
    const Vec3 p = c + Vec3(U(rng), U(rng), U(rng) / 4);
    view.trustFreeFrom(0);
    const auto all = view.state(p, 1);
    view.trustFreeFrom(7);
    const auto trusted = view.state(p, 1);
    const auto in_after = cellState(s_after->map, p, 1);
    if (all == map::Occupancy::Occupied) {
      ASSERT_EQ(trusted, map::Occupancy::Occupied) << "occupied space counts in every submap";
      ++occupied;
    } else if (all == map::Occupancy::Free) {
      ++free_before;
      ASSERT_EQ(trusted == map::Occupancy::Free, in_after == map::Occupancy::Free) << p.transpose();
      free_after += trusted == map::Occupancy::Free;
      bool occ = false;
      if (in_after != map::Occupancy::Free) ASSERT_FALSE(view.logOdds(p, 1, occ).has_value()) << "the gain sees it as unknown";
    }
  }
  EXPECT_GT(occupied, 20u);
  EXPECT_GT(free_before, free_after + 100) << "the views after the loss saw less";
  EXPECT_GT(free_after, 50u);
}

// The memo of the planner's lookups (CellCache) changes no answer: the collision checks and
// the gain's cells against the same view without it, on rotated submaps, asked twice (the
// second time from the memo), and with a table too small to keep everything.
TEST(MapView, TheCacheChangesNoAnswer) {
  const AnalyticScene scene;
  const auto cfg = map::test::testMapConfig();
  const submap::SubmapManager mgr = rotatedSubmaps(scene, 2, 0.5, Vec3(0.1, 0.2, 1), Vec3(0.2, 0, 0), Vec3(0, 0.1, 0));
  const Vec3 c = scene.box.center();
  for (int log2_slots : {16, 6}) {
    MapView plain(mgr), memo(mgr);
    CellCache cache(log2_slots);
    memo.setCache(&cache);
    for (MapView* v : {&plain, &memo}) v->assumeFree(c + Vec3(-1.5, 0, 0), 0.4);
    std::mt19937 rng(11);
    std::uniform_real_distribution<double> U(-2, 2);
    std::size_t free_capsules = 0;
    for (int pass = 0; pass < 2; ++pass) {
      std::mt19937 r = rng;
      for (int i = 0; i < 400; ++i) {
        const Vec3 a = c + Vec3(U(r), U(r), U(r) / 4), b = a + Vec3(U(r), U(r), U(r) / 8) / 4;
        const bool want = plain.freeCapsule(a, b, 0.1);
        ASSERT_EQ(memo.freeCapsule(a, b, 0.1), want) << a.transpose() << " -> " << b.transpose();
        free_capsules += want;
        const int scale = i % 3;
        bool occ_plain = false, occ_memo = false;
        const double edge = cfg.voxel_size * double(1 << scale);
        const Vec3 centre = ((a / edge).array().floor().matrix() + Vec3::Constant(0.5)) * edge;
        const auto want_l = plain.logOdds(centre, scale, occ_plain);  // the reference: the cell's centre
        const auto got_l = memo.cellLogOdds(a, scale, occ_memo);
        ASSERT_EQ(occ_memo, occ_plain);
        ASSERT_EQ(got_l.has_value(), want_l.has_value());
        if (got_l) ASSERT_EQ(*got_l, *want_l);
      }
    }
    EXPECT_GT(free_capsules, 50u);
    if (log2_slots == 16) EXPECT_GT(cache.hits(), cache.misses()) << "the second pass reads the memo";
    EXPECT_LE(cache.size(), cache.capacity()) << "bounded";
    if (log2_slots == 6) {
      EXPECT_TRUE(cache.full()) << "the small table ran out of bricks: the answers did not change";
    }
    cache.clear();
    EXPECT_EQ(cache.size(), 0u);
  }
}

TEST(CellCache, KeepsWhatAHashMapKeeps) {
  // The bricked memo against std::unordered_map: random cell keys (kind, scale and three
  // 20-bit coordinates) in a few metres, so many share bricks; re-inserts overwrite; a clear
  // forgets all; a table too small for them keeps a bounded part, every kept value right.
  const auto key = [](int kind, int scale, int x, int y, int z) {
    const auto u = [](int v) { return std::uint64_t(std::uint32_t(v + (1 << 19)) & 0xFFFFFu); };
    return (std::uint64_t(kind) << 63) | (std::uint64_t(scale) << 60) | (u(x) << 40) | (u(y) << 20) | u(z);
  };
  for (int log2_slots : {16, 7}) {
    CellCache cache(log2_slots);
    std::mt19937 rng(3);
    std::uniform_int_distribution<int> C(-20, 20), K(0, 1), S(0, 2);
    for (int round = 0; round < 2; ++round) {
      std::unordered_map<std::uint64_t, std::uint64_t> want;
      for (int i = 0; i < 6000; ++i) {
        const std::uint64_t k = key(K(rng), S(rng), C(rng), C(rng), C(rng) / 4);
        const std::uint64_t v = rng();
        cache.insert(k, v);
        want[k] = v;
      }
      std::size_t found = 0;
      for (const auto& [k, v] : want)
        if (const std::uint64_t* got = cache.find(k)) {
          ASSERT_EQ(*got, v);
          ++found;
        }
      EXPECT_EQ(found, cache.size());
      EXPECT_LE(cache.size(), cache.capacity());
      EXPECT_EQ(cache.find(key(0, 0, 300, 300, 300)), nullptr) << "never inserted";
      if (log2_slots == 16) {
        EXPECT_EQ(found, want.size()) << "room for all";
      } else {
        EXPECT_TRUE(cache.full());
      }
      EXPECT_GT(found, 0u);
      cache.clear();
      EXPECT_EQ(cache.size(), 0u);
      for (const auto& [k, v] : want) ASSERT_EQ(cache.find(k), nullptr) << "forgotten by clear()";
    }
  }
}

TEST(MapView, StaticCellsChangeNoAnswer) {
  // Submaps join the static set once unchanged over a refresh; the answers read through its
  // table (a cell's state at the check scale, as the capsule checks read it, and the gain's
  // log-odds) are those of the plain view at every step: before anything joined, after, read
  // again from the table, with a new (dynamic) submap, after it joined (folded into the kept
  // cells), after a member moved (everything forgotten) and with another trust.
  const AnalyticScene scene;
  const auto cfg = map::test::testMapConfig();
  submap::SubmapManager mgr = rotatedSubmaps(scene, 3, 0.5, Vec3(0.1, 0.2, 1), Vec3(0.2, 0, 0), Vec3(0, 0.1, 0));
  StaticCells statics(16, 1);  // joining after one refresh unchanged
  const Vec3 c = scene.box.center();
  struct Answer {
    bool free = false, occupied = false;
    std::optional<float> l;
  };
  // Every query, through the static table (with and without the per-view memo) and plainly.
  const auto compare = [&](const char* step, std::uint64_t trust, std::vector<Answer>* answers) {
    SCOPED_TRACE(step);
    statics.refresh(mgr, trust);
    MapView plain(mgr), fast(mgr), both(mgr);
    CellCache memo(16);
    both.setCache(&memo);
    for (MapView* v : {&plain, &fast, &both}) v->trustFreeFrom(trust);
    fast.setStatic(&statics), both.setStatic(&statics);
    std::mt19937 r(11);
    std::uniform_real_distribution<double> U(-2, 2);
    if (answers) answers->clear();
    for (int i = 0; i < 400; ++i) {
      const Vec3 a = c + Vec3(U(r), U(r), U(r) / 4), b = a + Vec3(U(r), U(r), U(r) / 8) / 4;
      Answer want;
      want.free = plain.freeCapsule(a, b, 0.1);
      ASSERT_EQ(fast.freeCapsule(a, b, 0.1), want.free) << a.transpose() << " -> " << b.transpose();
      ASSERT_EQ(both.freeCapsule(a, b, 0.1), want.free) << a.transpose() << " -> " << b.transpose();
      const int scale = i % 3;
      want.l = plain.cellLogOdds(a, scale, want.occupied);
      for (const MapView* v : {&fast, &both}) {
        bool occ = false;
        const auto l = v->cellLogOdds(a, scale, occ);
        ASSERT_EQ(occ, want.occupied) << a.transpose() << " scale " << scale;
        ASSERT_EQ(l.has_value(), want.l.has_value()) << a.transpose() << " scale " << scale;
        if (l && !occ) {
          ASSERT_EQ(*l, *want.l);  // occupied: the value of some occupied submap
        }
      }
      if (answers) answers->push_back(want);
    }
  };
  const auto differing = [](const std::vector<Answer>& x, const std::vector<Answer>& y) {
    std::size_t n = 0;
    for (std::size_t i = 0; i < x.size(); ++i) n += x[i].free != y[i].free || x[i].occupied != y[i].occupied || x[i].l != y[i].l;
    return n;
  };
  compare("first refresh: nothing joined", 0, nullptr);
  EXPECT_TRUE(statics.members().empty());
  std::vector<Answer> three, four;
  compare("the two older unchanged submaps joined (not the active one)", 0, &three);
  EXPECT_EQ(statics.members().size(), 2u);
  const std::size_t misses = statics.cells().misses();
  compare("read again from the table", 0, nullptr);
  EXPECT_GT(statics.cells().hits(), misses) << "the second pass reads the kept cells";
  // A fourth submap from two views, anchored elsewhere: dynamic at first.
  {
    const auto cam = map::test::testCamera();
    const auto views = aroundPoses(scene);
    const Transform T_WK = makeTransform(Eigen::AngleAxisd(-0.3, Vec3::UnitZ()).toRotationMatrix(), Vec3(-0.2, 0.1, 0));
    map::OccupancyMap m(cfg);
    cv::Mat depth, colour, ids;
    for (std::size_t v : {std::size_t(1), views.size() / 2}) {
      scene.render(cam, views[v], cfg.far_plane, depth, colour, ids);
      m.integrate(map::IntegrationInput::registered(depth, &colour, &ids, cam, T_WK.inverse() * views[v]));
    }
    mgr.addSubmap(7, T_WK, std::move(m), features::SegmentTable(0, features::FusionConfig{}));
  }
  compare("a new active submap, looked up directly; the one before it joined, folded into the kept cells", 0, &four);
  EXPECT_EQ(statics.members().size(), 3u);
  EXPECT_GT(differing(three, four), 0u) << "the new submap changes answers";
  compare("the active submap never joins", 0, nullptr);
  EXPECT_EQ(statics.members().size(), 3u);
  EXPECT_EQ(statics.resets(), 0u);
  const std::map<std::uint64_t, Transform> moved{{1, makeTransform(Eigen::Matrix3d::Identity(), Vec3(0.15, -0.1, 0.05))}};
  ASSERT_EQ(mgr.updateKeyframePoses(moved), 1u);
  compare("a member moved: everything forgotten, the three joined again (a move leaves the content unchanged)", 0, nullptr);
  EXPECT_EQ(statics.resets(), 1u);
  EXPECT_EQ(statics.members().size(), 3u);
  compare("another trust", 2, nullptr);
  EXPECT_EQ(statics.resets(), 2u);
}

TEST(MapView, StaticCellsKeepSmallMovesOnly) {
  // With a move tolerance (2 cm here), a member moved by at most half of it anywhere in its
  // known box keeps what the table holds: the answers stay those from before the move (the
  // plain view's at the join poses). Small moves adding up beyond it, or a small rotation
  // that moves the box's far side beyond it while the anchor stays put, forget the table;
  // then the answers are the plain view's at the current poses again.
  const AnalyticScene scene;
  submap::SubmapManager mgr = rotatedSubmaps(scene, 3, 0.5, Vec3(0.1, 0.2, 1), Vec3(0.2, 0, 0), Vec3(0, 0.1, 0));
  StaticCells statics(16, 1, 0.02);
  const Vec3 c = scene.box.center();
  struct Answers {
    std::vector<char> free, occupied;
    std::vector<std::optional<float>> l;
    bool operator==(const Answers&) const = default;
  };
  const auto ask = [&](const MapView& v) {
    std::mt19937 r(11);
    std::uniform_real_distribution<double> U(-2, 2);
    Answers a;
    for (int i = 0; i < 400; ++i) {
      const Vec3 p = c + Vec3(U(r), U(r), U(r) / 4), q = p + Vec3(U(r), U(r), U(r) / 8) / 4;
      a.free.push_back(v.freeCapsule(p, q, 0.1));
      bool occ = false;
      auto l = v.cellLogOdds(p, i % 3, occ);
      a.occupied.push_back(occ);
      a.l.push_back(occ ? std::optional<float>() : l);  // occupied: the value of some occupied submap
    }
    return a;
  };
  const auto through = [&] {
    statics.refresh(mgr, 0);
    MapView v(mgr);
    v.setStatic(&statics);
    return ask(v);
  };
  const auto plain = [&] { return ask(MapView(mgr)); };
  through();  // nothing joined yet
  const Answers before = through();
  ASSERT_EQ(statics.members().size(), 2u);
  EXPECT_EQ(before, plain());
  const Transform T0 = mgr.submap(0).T_WK;
  const auto moveTo = [&](const Transform& T) { ASSERT_EQ(mgr.updateKeyframePoses({{0, T}}), 1u); };
  Transform T = T0;
  T.pretranslate(Vec3(0.004, 0, 0));
  moveTo(T);
  EXPECT_EQ(through(), before) << "4 mm from where it joined: the kept lookups";
  EXPECT_EQ(statics.resets(), 0u);
  EXPECT_EQ(statics.movesKept(), 1u);
  T.pretranslate(Vec3(0.004, 0, 0));
  moveTo(T);
  EXPECT_EQ(through(), before) << "8 mm";
  EXPECT_EQ(statics.resets(), 0u);
  T.pretranslate(Vec3(0.004, 0, 0));
  moveTo(T);
  EXPECT_EQ(through(), plain()) << "12 mm from where it joined, 4 mm from the last pose: forgotten";
  EXPECT_EQ(statics.resets(), 1u);
  EXPECT_EQ(statics.members().size(), 2u);
  // A rotation about the anchor: the anchor stays, the box's far side moves more than 1 cm.
  const Transform T1 = mgr.submap(0).T_WK;
  const Transform R = T1 * makeTransform(Eigen::AngleAxisd(0.01, Vec3::UnitZ()).toRotationMatrix(), Vec3::Zero());
  const auto& b_K = mgr.knownBoundsK(0);
  double far = 0;
  for (int k = 0; k < 8; ++k) far = std::max(far, (R * b_K.corner(Eigen::AlignedBox3d::CornerType(k)) - T1 * b_K.corner(Eigen::AlignedBox3d::CornerType(k))).norm());
  ASSERT_GT(far, 0.01) << "the test's rotation must move the box by more than half the tolerance";
  ASSERT_LT((R.translation() - T1.translation()).norm(), 1e-12);
  moveTo(R);
  EXPECT_EQ(through(), plain());
  EXPECT_EQ(statics.resets(), 2u);
}

TEST_F(PathsInAMap, TheStartSphereIsFreeAtLaunchOnly) {
  MapView view(*mgr_);
  const Vec3 far(-3, 0, 0.35);  // never observed
  EXPECT_FALSE(view.freePoint(far));
  view.assumeFree(far, 0.3);
  EXPECT_TRUE(view.freePoint(far));
  EXPECT_FALSE(view.freePoint(far + Vec3(0.5, 0, 0)));
}

TEST_F(PathsInAMap, TheRobotMayLeaveWhatTheMapPutsInItsBodyButNeverApproachIt) {
  MapView view(*mgr_);
  const Vec3 c = scene_.box.center();
  // Beside the box's -x face, 5 cm off it: the body (0.1 m) overlaps the box in the map.
  const Vec3 body(scene_.box.min().x() - 0.05, c.y(), 0.35);
  const double r = cfg_.radius;
  ASSERT_FALSE(view.freeSphere(body, r));
  const Vec3 away = body - Vec3(0.4, 0, 0), towards = body + Vec3(0.02, 0, 0), along = body + Vec3(0, 0.3, 0);
  ASSERT_TRUE(view.freeSphere(away, r));
  EXPECT_FALSE(view.freeSegment(body, away, r)) << "not before assumeBodyFree";
  view.assumeBodyFree(body, r);
  EXPECT_TRUE(view.freeSphere(body, r));
  EXPECT_TRUE(view.freeSegment(body, away, r)) << "backing away";
  EXPECT_FALSE(view.freeSegment(body, towards, r)) << "2 cm towards the box";
  EXPECT_FALSE(view.freeSegment(body, along, r)) << "along the face: cells ahead of the motion are in the body";
  EXPECT_FALSE(view.freeSegment(away, body, r)) << "coming back in is checked as usual";
  EXPECT_FALSE(view.freeSphere(body + Vec3(-0.01, 0, 0), r)) << "only the centre is the body";
}

TEST_F(PathsInAMap, ASessionGrowsOneTreeAcrossGoalsItDidNotReach) {
  // One iteration cannot go round the box (one new node, joined straight to the start, would
  // have to lie within the goal region behind it): a fresh search per goal never succeeds. A
  // session keeps the tree of each failed search and adds an iteration per goal, so asking
  // again and again grows one tree until it goes round; a success drops its tree.
  seedOmpl(7);
  const MapView view(*mgr_);
  const Vec3 c = scene_.box.center();
  const Vec3 start = frontOfBox(), goal = behindBox();
  const Eigen::AlignedBox3d bounds = aroundBox();
  PathConfig cfg = cfg_;
  cfg.max_iterations = 1;
  cfg.reuse_share = 1;
  const PathPlanner fresh(cfg);
  for (int k = 0; k < 200; ++k) ASSERT_FALSE(fresh.plan(view, start, goal, bounds).has_value()) << "query " << k;

  const PathPlanner planner(cfg);
  auto session = planner.session(view, start, bounds);
  std::optional<std::vector<Vec3>> path;
  int asked = 0;
  while (!path && asked < 3000) path = session.plan(goal), ++asked;
  ASSERT_TRUE(path.has_value()) << "no path after " << asked << " goals";
  EXPECT_GT(asked, 1);
  EXPECT_EQ(session.reused(), std::size_t(asked - 1));
  EXPECT_TRUE(planner.valid(view, *path));
  EXPECT_EQ(path->front(), start);
  EXPECT_LE((path->back() - goal).norm(), cfg.goal_radius + 1e-9);
  EXPECT_GT(pathLength(*path), (goal - start).norm() + 0.1);  // round the box
  expectClear(view, *path, cfg.radius);
  // The success dropped its tree: the next goal starts a fresh one (one iteration, no path).
  EXPECT_FALSE(session.plan(goal).has_value());
  EXPECT_EQ(session.reused(), std::size_t(asked - 1));
  // A goal in line of sight is joined straight; one in unknown space has no path.
  const Vec3 near = start + Vec3(0, 0.3, 0);
  EXPECT_EQ(session.plan(near), (std::vector<Vec3>{start, near}));
  EXPECT_FALSE(session.plan(c).has_value());
}

TEST_F(PathsInAMap, APreferredClearanceIsKeptWhereThereIsRoomAndDroppedWhereThereIsNot) {
  seedOmpl(7);
  const MapView view(*mgr_);
  const Vec3 start = frontOfBox(), goal = behindBox();
  const Eigen::AlignedBox3d bounds = aroundBox();
  PathConfig cfg = cfg_;
  cfg.preferred_radius = 0.2;
  cfg.preferred_free_zone = 0.3;
  ASSERT_TRUE(view.freeSphere(goal, cfg.preferred_radius));
  const PathPlanner planner(cfg);
  const auto path = planner.plan(view, start, goal, bounds);
  ASSERT_TRUE(path.has_value());
  EXPECT_EQ(planner.preferredPaths(), 1u);
  EXPECT_TRUE(planner.valid(view, *path));
  // Outside the start's zone every point keeps the preferred clearance from the true surfaces
  // (less the map's quantisation, as above), where the bare radius alone would let it pass closer.
  expectClear(view, *path, cfg.preferred_radius, start, cfg.preferred_free_zone);
  // A clearance there is no room for anywhere in the flight band (the floor is 0.35 m below):
  // the path falls back to the bare radius.
  cfg.preferred_radius = 0.6;
  const PathPlanner tight(cfg);
  const auto fallback = tight.plan(view, start, goal, bounds);
  ASSERT_TRUE(fallback.has_value());
  EXPECT_EQ(tight.preferredPaths(), 0u);
  EXPECT_EQ(tight.fallbackPaths(), 1u);
  EXPECT_TRUE(tight.valid(view, *fallback));
}

TEST_F(PathsInAMap, LazyGainsPickTheSameWinnerAsEveryGain) {
  // planner.lazy_gain against the reference that computes every candidate's gain first: the
  // same candidates visited in the same order, so the same winner, path and utility, from
  // fewer gains.
  const Vec3 c = scene_.box.center();
  MapView view(*mgr_);
  view.setBounds(Eigen::AlignedBox3d(c - Vec3(2, 2, 0.5), c + Vec3(2, 2, 0.5)));
  const MavConfig mav = this->mav();
  GainConfig gain;
  gain.range = 2.0;
  const auto frontiers = freeFrontiers(view, 5);
  PlannerConfig eager_cfg;
  eager_cfg.rrt_time = 10;  // paths bounded by their iteration count only: the same paths however loaded the machine
  eager_cfg.planner = "geometric";
  eager_cfg.lazy_gain = false;
  PlannerConfig lazy_cfg = eager_cfg;
  lazy_cfg.lazy_gain = true;
  ExplorationPlanner eager(eager_cfg, mav, gain, 11), lazy(lazy_cfg, mav, gain, 11);
  std::size_t eager_gains = 0, lazy_gains = 0;
  int plans = 0;
  for (const auto& f : frontiers) {
    const Plan a = eager.plan(view, frontiers, f.centre_W, 0.3, nullptr), b = lazy.plan(view, frontiers, f.centre_W, 0.3, nullptr);
    ASSERT_EQ(a.best.has_value(), b.best.has_value());
    ASSERT_EQ(a.candidates.size(), b.candidates.size());
    EXPECT_EQ(a.stats.paths, b.stats.paths);
    eager_gains += a.stats.gains, lazy_gains += b.stats.gains;
    EXPECT_EQ(a.stats.gains, a.candidates.size());
    if (!a.best) continue;
    ++plans;
    EXPECT_EQ(a.best->p_W, b.best->p_W);
    EXPECT_EQ(a.best->yaw, b.best->yaw);
    EXPECT_EQ(a.best->utility, b.best->utility);
    EXPECT_EQ(a.best->path, b.best->path);
    for (std::size_t i = 0; i < b.candidates.size(); ++i) {
      if (b.candidates[i].evaluated) {
        EXPECT_EQ(a.candidates[i].gain, b.candidates[i].gain);
      }
    }
  }
  EXPECT_GE(plans, 20);
  EXPECT_LT(lazy_gains, eager_gains) << "lazy " << lazy_gains << " of " << eager_gains;
}

TEST_F(PathsInAMap, TheClearanceFieldIsTheLargestFreeSphere) {
  // PathClearer::clearance against its slow, obviously correct reference: the largest radius
  // for which MapView::freeSphere holds, found by bisection, at random points beside the box.
  const MapView view(*mgr_);
  ClearanceConfig cc;
  cc.radius = 0.1, cc.target = 0.3, cc.shift = 0.15;
  PathClearer clearer(cc);
  const Vec3 a = frontOfBox(), b = behindBox();
  clearer.gather(view, {a, b});
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> U(-0.1, 0.1);
  int checked = 0;
  for (int k = 0; k < 60; ++k) {
    const Vec3 p = a + (b - a) * (k / 59.0) + Vec3(U(rng), U(rng), U(rng));
    const double c = clearer.clearance(p);
    if (c >= cc.target + cc.step - 1e-9 || c <= 0.01) continue;  // capped, or inside what is not free
    EXPECT_TRUE(view.freeSphere(p, c - 2e-3)) << p.transpose() << " c " << c;
    EXPECT_FALSE(view.freeSphere(p, c + 2e-3)) << p.transpose() << " c " << c;
    ++checked;
  }
  EXPECT_GT(checked, 20);
}

TEST_F(PathsInAMap, ARefinedPathKeepsFartherFromSurfacesAndStaysValid) {
  // A path along the box's side, close to it (valid at the bare radius): the refinement moves
  // it away towards the target clearance. The result starts and ends where it did, is valid,
  // and is farther from the true surfaces at its closest; a path that already has the target
  // clearance comes back as it was.
  const MapView view(*mgr_);
  const Eigen::AlignedBox3d& box = scene_.box;
  const double y = box.min().y() - 0.25, z = 0.42;
  const std::vector<Vec3> path{Vec3(box.min().x() - 0.3, y, z), Vec3(box.max().x() + 0.3, y, z)};
  const PathPlanner check(cfg_);
  ASSERT_TRUE(check.valid(view, path));
  ClearanceConfig cc;
  cc.radius = cfg_.radius, cc.target = 0.25, cc.shift = 0.15, cc.reach = 3.0;
  PathClearer clearer(cc);
  const auto refined = clearer.refine(view, path);
  EXPECT_EQ(clearer.counts().refined, 1u);
  EXPECT_EQ(refined.front(), path.front());
  EXPECT_EQ(refined.back(), path.back());
  EXPECT_TRUE(check.valid(view, refined));
  auto closest = [&](const std::vector<Vec3>& pts) {
    double least = 1e9;
    for (std::size_t i = 1; i < pts.size(); ++i)
      for (int k = 0; k <= 100; ++k) least = std::min(least, scene_.distance(pts[i - 1] + (pts[i] - pts[i - 1]) * (k / 100.0)));
    return least;
  };
  // Between the ends (fixed, as close as before) the refined path keeps farther away.
  auto closest_inside = [&](const std::vector<Vec3>& pts) {
    double least = 1e9;
    for (std::size_t i = 1; i < pts.size(); ++i)
      for (int k = 0; k <= 100; ++k) {
        const Vec3 p = pts[i - 1] + (pts[i] - pts[i - 1]) * (k / 100.0);
        if (p.x() > box.min().x() && p.x() < box.max().x()) least = std::min(least, scene_.boxDistance(p));
      }
    return least;
  };
  EXPECT_GE(closest(refined), closest(path) - 1e-9);
  EXPECT_GT(closest_inside(refined), closest_inside(path) + 0.05);  // the target: the map's clearance (quantised) 0.25 m
  for (std::size_t i = 1; i + 1 < refined.size(); ++i) {
    const Vec3 o = path.front() + (path.back() - path.front()) * std::clamp((refined[i] - path.front()).dot(path.back() - path.front()) /
                                                                                 (path.back() - path.front()).squaredNorm(), 0.0, 1.0);
    EXPECT_LE((refined[i] - o).norm(), cc.shift + 1e-6);  // within `shift` of the original
    EXPECT_NEAR(refined[i].z(), z, 1e-9);                  // moved horizontally only
  }
  EXPECT_LE(refined.size(), 6u);  // few vertices: the MAV rests at each
  // In the open, in the middle of the band, nothing to gain.
  const std::vector<Vec3> open{Vec3(box.min().x() - 0.5, -0.25, 0.45), Vec3(box.min().x() - 0.5, 0.25, 0.45)};
  ASSERT_TRUE(view.freeSegment(open[0], open[1], cc.target + 0.01));
  PathClearer roomy(cc);
  EXPECT_EQ(roomy.refine(view, open), open);
  EXPECT_EQ(roomy.counts().unchanged, 1u);
}

TEST_F(PathsInAMap, ASharedTreePlansValidPaths) {
  // planner.rrt_shared_tree (off by default): every winner's path is valid in the view, from
  // the start to its goal, as with a fresh search per goal.
  const Vec3 c = scene_.box.center();
  MapView view(*mgr_);
  view.setBounds(Eigen::AlignedBox3d(c - Vec3(2, 2, 0.5), c + Vec3(2, 2, 0.5)));
  GainConfig gain;
  gain.range = 2.0;
  const auto frontiers = freeFrontiers(view, 5);
  PlannerConfig cfg;
  cfg.rrt_time = 10;
  cfg.planner = "geometric";
  cfg.rrt_shared_tree = true;
  ExplorationPlanner planner(cfg, mav(), gain, 11);
  int plans = 0;
  for (const auto& f : frontiers) {
    const Plan p = planner.plan(view, frontiers, f.centre_W, 0.3, nullptr);
    if (!p.best) continue;
    ++plans;
    EXPECT_EQ(p.best->path.front(), f.centre_W);
    EXPECT_EQ(p.best->path.back(), p.best->p_W);
    EXPECT_TRUE(planner.paths().valid(view, p.best->path));
  }
  EXPECT_GE(plans, 20);
  const auto& n = planner.paths().counts();
  EXPECT_LE(n.found, n.searched);
  EXPECT_LE(n.on_kept_tree, n.searched);
}

TEST(Gain, SettledFreeSpaceIsWorthNothing) {
  // gain.hpp: with settled_bits a cell counts (H - settled) / (1 - settled), at least 0. Free
  // space observed as well as the map allows (log_odd_min) is worth nothing, unknown space 1,
  // and a cell of log-odds -2 its share of the bits above the settled entropy.
  GainConfig cfg;
  cfg.settled_bits = entropyBits(-5.015);
  const auto uniform = [&](float l) {
    const OccupancyField field = [l](const Vec3&, int, bool& occ) -> std::optional<float> {
      occ = false;
      return l;
    };
    return informationGain(field, 0.05, Vec3::Zero(), cfg).gain;
  };
  EXPECT_NEAR(uniform(-5.015f), 0.0, 1e-6);
  EXPECT_NEAR(uniform(-6.0f), 0.0, 1e-12) << "never negative";
  EXPECT_NEAR(uniform(-2.0f), (entropyBits(-2) - cfg.settled_bits) / (1 - cfg.settled_bits), 1e-9);
  const OccupancyField unknown = [](const Vec3&, int, bool& occ) -> std::optional<float> {
    occ = false;
    return std::nullopt;
  };
  EXPECT_NEAR(informationGain(unknown, 0.05, Vec3::Zero(), cfg).gain, 1.0, 1e-12);
  cfg.settled_bits = 0;
  EXPECT_NEAR(uniform(-5.015f), entropyBits(-5.015), 1e-6) << "the raw entropy";
}

TEST_F(PathsInAMap, ViewsInsideACubeCountTheirGainAboveSettledFreeSpace) {
  // planner.cube_gain_from_settled: the box is the query's segment (feature [1, 0], cosine 1),
  // so its 1 m cube holds candidates. Two semantic planners with the same seed draw the same
  // candidates; with the option, those in the cube (weight above beta / 2) have a gain
  // counted above the settled entropy, lower than the raw one, and the others the raw gain.
  features::SegmentTable table(2, features::FusionConfig{});
  const auto cam = map::test::testCamera();
  cv::Mat depth, colour, ids;
  scene_.render(cam, aroundPoses(scene_).front(), m_.config().far_plane, depth, colour, ids);
  cv::Mat K = ids.clone();
  K.setTo(0, ids != std::int32_t(scene_.box_id));
  ASSERT_GT(cv::countNonZero(K), 0);
  features::PatchFeatures F;
  F.rows = F.cols = 1, F.dim = 2, F.image_width = cam.width, F.image_height = cam.height;
  F.data = {1.f, 0.f};
  table.fuse(K, F, 0);
  table.updateGeometry(m_);
  submap::SubmapManager mgr(submap::SubmapConfig{}, m_.config(), 2);
  mgr.addSubmap(0, Transform::Identity(), map::OccupancyMap(m_), std::move(table));
  const Vec3 c = scene_.box.center();
  MapView view(mgr);
  view.setBounds(Eigen::AlignedBox3d(c - Vec3(2, 2, 0.5), c + Vec3(2, 2, 0.5)));
  const MavConfig mav = this->mav();
  GainConfig gain;
  gain.range = 2.0;
  gain.settled_bits = entropyBits(m_.config().log_odd_min);
  const auto frontiers = freeFrontiers(view, 3);
  PlannerConfig on;
  on.rrt_time = 10;  // paths bounded by their iteration count only (the comparisons below need the same paths)
  on.planner = "semantic";
  on.lazy_gain = false;  // every candidate's gain
  on.cube_size = 1.4;        // room around the box for candidates
  on.max_tries_factor = 1;   // n_c draws in the cube: the rest near frontiers
  PlannerConfig off = on;
  off.cube_gain_from_settled = false;
  const std::vector<float> query{1.f, 0.f};
  ExplorationPlanner a(on, mav, gain, 5), b(off, mav, gain, 5);
  const Vec3 start(c.x() - 0.9, c.y(), 0.35);
  const Plan pa = a.plan(view, frontiers, start, 0.0, &query), pb = b.plan(view, frontiers, start, 0.0, &query);
  ASSERT_FALSE(pa.cubes.empty());
  ASSERT_EQ(pa.candidates.size(), pb.candidates.size());
  int in_cube = 0, outside = 0;
  for (std::size_t i = 0; i < pa.candidates.size(); ++i) {
    const Candidate &x = pa.candidates[i], &y = pb.candidates[i];
    ASSERT_EQ(x.weight, y.weight);
    if (x.weight > on.beta / 2) {
      ++in_cube;
      EXPECT_LT(x.gain, y.gain - 1e-3) << "known free space in view is worth less above the settled floor";
      EXPECT_GT(x.gain, 0.0);
    } else {
      ++outside;
      EXPECT_EQ(x.gain, y.gain) << "outside the cubes the raw entropy";
    }
  }
  EXPECT_GE(in_cube, 5);
  EXPECT_GE(outside, 5);
  // planner.cube_min_voxels: a segment with fewer voxels makes no cube.
  const auto& box_segment = mgr.submap(0).segments.segments().at(0);
  ASSERT_GT(box_segment.voxels, 30u);
  PlannerConfig few = on;
  few.cube_min_voxels = int(box_segment.voxels) + 1;
  EXPECT_TRUE(ExplorationPlanner(few, mav, gain, 5).plan(view, frontiers, start, 0.0, &query).cubes.empty());
  few.cube_min_voxels = int(box_segment.voxels);
  EXPECT_FALSE(ExplorationPlanner(few, mav, gain, 5).plan(view, frontiers, start, 0.0, &query).cubes.empty());
  // The geometric planner never counts from the settled floor.
  PlannerConfig geo = on;
  geo.planner = "geometric";
  ExplorationPlanner g(geo, mav, gain, 5);
  GainConfig raw = gain;
  raw.settled_bits = 0;
  const Plan pg = g.plan(view, frontiers, start, 0.0, nullptr);
  for (const auto& x : pg.candidates)
    if (!x.reachable) EXPECT_EQ(x.gain, informationGain(view, x.p_W, raw).gain);
}

TEST(Mav, RespectsItsLimitsAndFollowsThePath) {
  MavConfig cfg;
  Mav mav(cfg, Vec3(0, 0, 1), 0);
  const std::vector<Vec3> path{Vec3(0, 0, 1), Vec3(3, 0, 1), Vec3(3, 0.2, 1), Vec3(3, 4, 1.5)};
  mav.setPath(path, 2.5);
  const double dt = 0.005;
  Vec3 v_prev = Vec3::Zero();
  double t = 0;
  while (!mav.idle() && t < 60) {
    mav.advance(dt);
    t += dt;
    const auto& s = mav.state();
    EXPECT_LE(s.v_W.norm(), cfg.v_max + 1e-9);
    EXPECT_LE(s.a_W.norm(), cfg.a_max + 1e-9);
    EXPECT_LE(std::abs(s.yaw_rate), cfg.yaw_rate_max + 1e-9);
    EXPECT_LE((s.v_W - v_prev).norm() / dt, cfg.a_max + 1e-6);  // finite differences agree
    v_prev = s.v_W;
    // On the polyline.
    double d = 1e9;
    for (std::size_t i = 1; i < path.size(); ++i) {
      const Vec3 ab = path[i] - path[i - 1];
      const double u = std::clamp((s.p_W - path[i - 1]).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
      d = std::min(d, (s.p_W - (path[i - 1] + u * ab)).norm());
    }
    EXPECT_LT(d, 1e-9);
  }
  EXPECT_TRUE(mav.idle());
  EXPECT_NEAR((mav.state().p_W - path.back()).norm(), 0, 1e-9);
  EXPECT_NEAR(std::remainder(mav.state().yaw - 2.5, 2 * M_PI), 0, 1e-9);
  // It took the trapezoidal profiles' time, rest to rest at each vertex.
  EXPECT_NEAR(t, Mav::flightTime(path, cfg.v_max, cfg.a_max), double(path.size()) * dt);  // each segment ends on a step
  // A path must start where the MAV rests.
  EXPECT_THROW(mav.setPath({Vec3(9, 9, 9), Vec3(0, 0, 0)}, 0), std::invalid_argument);
}

TEST(Mav, ANewPathWaitsForTheCurrentSegmentsEnd) {
  Mav mav(MavConfig{}, Vec3::Zero(), 0);
  mav.setPath({Vec3::Zero(), Vec3(2, 0, 0)}, 0);
  for (int i = 0; i < 100; ++i) mav.advance(0.01);  // mid-segment
  EXPECT_EQ(mav.nextStop(), Vec3(2, 0, 0));
  mav.setPath({Vec3(2, 0, 0), Vec3(2, 1, 0)}, 0);
  for (int i = 0; i < 1000 && !mav.idle(); ++i) mav.advance(0.01);
  EXPECT_NEAR((mav.state().p_W - Vec3(2, 1, 0)).norm(), 0, 1e-9);
}

TEST(Mav, BrakesOnTheSegmentWithinItsLimits) {
  MavConfig cfg;
  for (const double t_brake : {0.3, 1.5, 3.0}) {  // accelerating, cruising, braking already
    Mav mav(cfg, Vec3::Zero(), 0);
    mav.setPath({Vec3::Zero(), Vec3(4, 0, 0), Vec3(4, 3, 0)}, 1.0);
    const double dt = 0.005;
    for (double t = 0; t < t_brake; t += dt) mav.advance(dt);
    const double v0 = mav.state().v_W.norm(), x0 = mav.state().p_W.x();
    mav.brake();
    const Vec3 stop = mav.nextStop();
    EXPECT_NEAR(stop.x(), std::min(4.0, x0 + v0 * v0 / (2 * cfg.a_max)), 1e-9) << t_brake;
    EXPECT_LE(stop.x(), 4.0 + 1e-12);
    Vec3 v_prev = mav.state().v_W;
    for (int i = 0; i < 4000 && !mav.idle(); ++i) {
      mav.advance(dt);
      const auto& s = mav.state();
      EXPECT_LE((s.v_W - v_prev).norm() / dt, cfg.a_max + 1e-6);
      EXPECT_LE(s.p_W.x(), stop.x() + 1e-9);
      EXPECT_NEAR(s.p_W.y(), 0, 1e-12);  // the rest of the path was dropped
      v_prev = s.v_W;
    }
    EXPECT_TRUE(mav.idle());
    EXPECT_NEAR((mav.state().p_W - stop).norm(), 0, 1e-9);
    mav.setPath({stop, Vec3(0, 0, 0)}, 0);  // a new path starts where it rests
  }
}

/// 20 s of sim time in the demo building at w x h, querying the first-aid kit on the
/// corridor's south wall (in view from the start), seed 3, into dir/a (dir emptied).
pipeline::MissionOptions kitMission(const std::filesystem::path& dir, int w, int h) {
  std::filesystem::remove_all(dir);
  pipeline::MissionOptions o;
  o.sim = sim::test::smallScene(w, h, 0);
  o.sim_from_scene = false;
  o.scene_dir = dir / "scene";
  o.queries = {"first-aid kit"};
  o.minutes = 20.0 / 60;
  o.seed = 3;
  o.progress = false;
  o.write_map = false;
  o.mission.checkpoint_s = 0;
  o.planner.found_min_voxels = 10;
  o.planner.rrt_time = 10;  // paths bounded by their iteration count only: the same flight however loaded the machine
  o.out = dir / "a";
  return o;
}

// An operator's commands while the mission flies (what POST /api/mission/* queue): a new
// query at 2 s, return at 8 s. The MAV flies back to the launch point along known free space
// and hovers there; every command and its outcome is an event, told at once.
TEST(Mission, AnOperatorChangesTheQueryThenCallsTheMavBack) {
  const dataset::test::TempDir scratch("mission_control");
  const auto& dir = scratch.path();
  auto o = kitMission(dir, 160, 120);
  o.minutes = 30.0 / 60;
  o.control = std::make_shared<pipeline::MissionControl>();
  bool asked = false, called_back = false;
  o.on_status = [&](const nlohmann::json& st) {
    const double t = st["t_s"].get<double>();
    if (!asked && t >= 2) o.control->setQuery("kitchen"), asked = true;
    if (!called_back && t >= 8) o.control->returnHome(), called_back = true;
  };
  std::vector<std::string> told;
  o.on_event = [&](const nlohmann::json& e) { told.push_back(e["event"].get<std::string>()); };
  const auto r = pipeline::runMission(o);
  ASSERT_TRUE(called_back);
  std::vector<std::string> events;
  for (const auto& e : r["events"]) events.push_back(e["event"].get<std::string>());
  EXPECT_EQ(told, events) << "every event told the moment it happened";
  const auto at = [&](const std::string& name) { return std::find(events.begin(), events.end(), name) - events.begin(); };
  ASSERT_LT(at("query"), std::ptrdiff_t(events.size()));
  ASSERT_LT(at("return"), std::ptrdiff_t(events.size()));
  ASSERT_LT(at("home"), std::ptrdiff_t(events.size())) << r["events"].dump(1);
  EXPECT_LT(at("query"), at("return"));
  EXPECT_LT(at("return"), at("home"));
  EXPECT_EQ(r["mode"], "home");
  ASSERT_EQ(r["targets"].size(), 2u) << "the operator's query is scored too";
  EXPECT_EQ(r["targets"][1]["query"], "kitchen");
  EXPECT_EQ(r["collisions"].get<int>(), 0);
  // Home: the true trajectory ends within the goal region of the launch point.
  const Vec3 first(r["start_W"][0], r["start_W"][1], r["start_W"][2]), last(r["end_W"][0], r["end_W"][1], r["end_W"][2]);
  EXPECT_LT((last - first).norm(), 0.6) << first.transpose() << " -> " << last.transpose();
  EXPECT_GT(r["path_m"].get<double>(), 1.0) << "it went somewhere first";
}

TEST(Mission, AShortMissionFindsAVisibleObjectDeterministically) {
  // The demo building at 160 x 120; the first-aid kit on the corridor's south wall is in view
  // from the start. 20 s of sim time, twice with the same seed.
  const dataset::test::TempDir scratch("mission");
  const auto& dir = scratch.path();
  auto o = kitMission(dir, 160, 120);
  const auto a = pipeline::runMission(o);
  o.out = dir / "b";
  const auto b = pipeline::runMission(o);
  ASSERT_EQ(a["targets"].size(), 1u);
  const auto& t = a["targets"][0];
  ASSERT_FALSE(t["found_s"].is_null()) << a.dump(1);
  EXPECT_TRUE(t["found_on_target"].get<bool>());
  EXPECT_FALSE(t["first_seen_s"].is_null());
  EXPECT_EQ(a["collisions"].get<int>(), 0);
  EXPECT_GT(a["min_clearance_m"].get<double>(), o.mav.radius);
  EXPECT_GT(a["path_m"].get<double>(), 0.5);
  EXPECT_TRUE(std::filesystem::exists(dir / "a" / "explore.json"));
  EXPECT_TRUE(std::filesystem::exists(dir / "a" / "topdown.png"));
  // The same seed gives the same flight.
  EXPECT_EQ(a["path_m"].get<double>(), b["path_m"].get<double>());
  EXPECT_EQ(a["frames"], b["frames"]);
  EXPECT_EQ(a["targets"][0]["found_s"], b["targets"][0]["found_s"]);
  EXPECT_EQ(a["explored_m3"], b["explored_m3"]);
}

TEST(Mission, TheSlamInTheLoopTracksAndMapsTheVisibleObjectWhereItIs) {
  // The same 20 s in the demo building at 320 x 240 (the SLAM's features need more than
  // 160 x 120), with our RGB-D + IMU SLAM in the loop at 10 Hz: the map is a set of submaps in
  // the navigation frame, the MAV flies through the estimate's error, the mesh is scored after
  // the Sim(3) alignment; tracking must hold, the estimate stay close, nothing collide.
  // Named by the pid, not a TempDir: the output stays for a look when the test fails.
  const auto dir = std::filesystem::temp_directory_path() / ("fa_mission_slam_test_" + std::to_string(::getpid()));
  auto o = kitMission(dir, 320, 240);
  o.poses = "slam";
  const auto a = pipeline::runMission(o);
  EXPECT_EQ(a["poses"], "slam");
  ASSERT_TRUE(a.contains("slam")) << a.dump(1);
  const auto& s = a["slam"];
  EXPECT_EQ(a["frames"].get<int>(), 201);  // 10 Hz
  EXPECT_LE(s["frames_lost"].get<int>(), 10) << s.dump(1);
  ASSERT_FALSE(s["ate_rmse_m"].is_null());
  EXPECT_LT(s["ate_rmse_m"].get<double>(), 0.10);
  EXPECT_GE(s["submaps"].get<int>(), 1);
  EXPECT_LT(a["nav_error_m"]["median"].get<double>(), 0.15);
  EXPECT_EQ(a["collisions"].get<int>(), 0);
  EXPECT_GT(a["path_m"].get<double>(), 0.5);
  // The kit, in view from the start, is reconstructed where it truly is: the mesh after the
  // Sim(3) alignment covers most of its surface, within the RMSE of a ground-truth map. (Which
  // segment is "found" first is the sim encoder's: at 320 x 240 a 17-voxel patch near the
  // ceiling scores 0.59 before the kit's own segment passes found_min_voxels.)
  const auto& t = a["targets"][0];
  ASSERT_FALSE(t["completeness"].is_null());
  EXPECT_GT(t["completeness"].get<double>(), 50.0);
  ASSERT_FALSE(t["rmse_m"].is_null());
  EXPECT_LT(t["rmse_m"].get<double>(), 0.04);
  EXPECT_FALSE(t["first_seen_s"].is_null());
  EXPECT_TRUE(std::filesystem::exists(dir / "a" / "trajectory.txt"));
  EXPECT_TRUE(std::filesystem::exists(dir / "a" / "trajectory_true.txt"));
  // A bad pose mode is refused.
  o.poses = "odometry";
  EXPECT_THROW(pipeline::runMission(o), std::invalid_argument);
  if (!::testing::Test::HasFailure()) std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fa::explore
