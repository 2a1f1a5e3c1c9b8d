// The occupancy octree against a slow dense reference and against ground truth.
#include "fa/map/occupancy_map.hpp"

#include <random>

#include <set>
#include <tuple>

#include <gtest/gtest.h>

#include "fa/dataset/dataset.hpp"
#include "fa/map/map_impl.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::map {
namespace {

// ---- a synthetic sequence rendered on the fly (exact depth) --------------------------------

using sim::test::SimSequence;

const SimSequence& seq() {
  static SimSequence s;
  return s;
}

IntegrationInput inputFor(const PinholeCamera& cam, const cv::Mat& depth, const cv::Mat& colour, const cv::Mat& ids,
                          const Transform& T_KC) {
  return IntegrationInput::registered(depth, &colour, &ids, cam, T_KC);
}

std::vector<double> sequenceTimes() { return {1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5}; }

// Integrates the whole test sequence; the buffers hold the last frame afterwards.
void integrateSequence(OccupancyMap& map, cv::Mat& depth, cv::Mat& colour, cv::Mat& ids, Transform& T_WC) {
  for (double t : sequenceTimes()) {
    seq().frame(t, depth, colour, ids, T_WC);
    map.integrate(inputFor(seq().cam, depth, colour, ids, T_WC));
  }
}

/// A map with the whole sequence integrated, and the last frame's images and pose.
struct IntegratedSequence {
  OccupancyMap map;
  cv::Mat depth, colour, ids;
  Transform T_WC;
  explicit IntegratedSequence(const MapConfig& cfg = {}) : map(cfg) { integrateSequence(map, depth, colour, ids, T_WC); }
};

// ---- slow reference: dense per-voxel integration of the same sensor model -----------------

struct DenseReference {
  MapConfig cfg;
  Eigen::Vector3i lo, dims;  // voxel index range (map voxel indices)
  std::vector<float> occ;
  std::vector<int> weight;
  DenseReference(const MapConfig& c, const Eigen::AlignedBox3d& box) : cfg(c) {
    const int half = c.map_size / 2;
    lo = Eigen::Vector3i(int(std::floor(box.min().x() / c.voxel_size)) + half, int(std::floor(box.min().y() / c.voxel_size)) + half,
                         int(std::floor(box.min().z() / c.voxel_size)) + half);
    const Eigen::Vector3i hi(int(std::floor(box.max().x() / c.voxel_size)) + half, int(std::floor(box.max().y() / c.voxel_size)) + half,
                             int(std::floor(box.max().z() / c.voxel_size)) + half);
    dims = hi - lo + Eigen::Vector3i::Ones();
    occ.assign(std::size_t(dims.prod()), 0.f);
    weight.assign(std::size_t(dims.prod()), 0);
  }
  Vec3 centre(const Eigen::Vector3i& i) const {
    return ((i.cast<double>() - Vec3::Constant(cfg.map_size / 2)) + Vec3::Constant(0.5)) * cfg.voxel_size;
  }
  // The inverse sensor model applied to every voxel centre independently, scale 0.
  void integrate(const PinholeCamera& cam, const cv::Mat& depth, const Transform& T_KC) {
    const Transform T_CK = T_KC.inverse();
    const float v = float(cfg.voxel_size);
    for (int z = 0; z < dims.z(); ++z)
      for (int y = 0; y < dims.y(); ++y)
        for (int x = 0; x < dims.x(); ++x) {
          const Vec3 p = T_CK * centre(lo + Eigen::Vector3i(x, y, z));
          if (p.z() < cfg.near_plane) continue;
          const int u = int(std::lround(cam.fx * p.x() / p.z() + cam.cx)), w = int(std::lround(cam.fy * p.y() / p.z() + cam.cy));
          if (u < 0 || w < 0 || u >= cam.width || w >= cam.height) continue;
          const float d = depth.at<float>(w, u);
          if (!(d >= cfg.near_plane && d <= cfg.far_plane)) continue;
          const float r = float((p.z() - d) * p.norm() / p.z());
          const float s3 = 3.f * std::clamp(cfg.k_sigma * d * d, cfg.sigma_min_factor * v, cfg.sigma_max_factor * v);
          const float t = std::clamp(cfg.k_tau * d, cfg.tau_min_factor * v, cfg.tau_max_factor * v);
          float sample;
          if (r < -s3) sample = cfg.log_odd_min;
          else if (r < t / 2) sample = std::min(cfg.log_odd_min - cfg.log_odd_min / s3 * (r + s3), cfg.log_odd_max);
          else if (r < t) sample = std::min(-cfg.log_odd_min * t / (2 * s3), cfg.log_odd_max);
          else continue;
          const std::size_t i = std::size_t(x + dims.x() * (y + dims.y() * z));
          occ[i] = (occ[i] * weight[i] + sample) / float(weight[i] + 1);
          weight[i] = std::min(weight[i] + 1, cfg.max_weight);
        }
  }
};

TEST(OccupancyMap, InvariantsHoldAfterSyntheticFrames) {
  const auto& s = seq();
  OccupancyMap map;
  cv::Mat depth, colour, ids;
  Transform T_WC;
  for (double t : sequenceTimes()) {
    s.frame(t, depth, colour, ids, T_WC);
    const auto stats = map.integrate(inputFor(s.cam, depth, colour, ids, T_WC));
    EXPECT_GT(stats.blocks_updated, 0u);
    const auto errors = map.checkInvariants();
    ASSERT_TRUE(errors.empty()) << "after t=" << t << ": " << errors.front() << " (" << errors.size() << " errors)";
  }
  EXPECT_GT(map.blockCount(), 10u);
}

TEST(OccupancyMap, AgreesWithDenseReferenceOnOccupancySign) {
  const auto& s = seq();
  MapConfig cfg;
  OccupancyMap map(cfg);
  cv::Mat depth, colour, ids;
  Transform T_WC;
  // The reference covers the region the first frames see.
  s.frame(1.0, depth, colour, ids, T_WC);
  const Vec3 c = T_WC.translation();
  DenseReference ref(cfg, Eigen::AlignedBox3d(c - Vec3(4, 4, 1.5), c + Vec3(4, 4, 1.5)));
  for (double t : {1.0, 1.5, 2.0, 2.5}) {
    s.frame(t, depth, colour, ids, T_WC);
    map.integrate(inputFor(s.cam, depth, colour, ids, T_WC));
    ref.integrate(s.cam, depth, T_WC);
  }
  std::size_t observed = 0, agree = 0, missing = 0;
  for (int z = 0; z < ref.dims.z(); ++z)
    for (int y = 0; y < ref.dims.y(); ++y)
      for (int x = 0; x < ref.dims.x(); ++x) {
        const std::size_t i = std::size_t(x + ref.dims.x() * (y + ref.dims.y() * z));
        if (!ref.weight[i]) continue;
        ++observed;
        const auto d = map.data(ref.centre(ref.lo + Eigen::Vector3i(x, y, z)), 0);
        if (!d || !d->weight) {
          ++missing;
          continue;
        }
        agree += (d->occupancy > 0) == (ref.occ[i] > 0);
      }
  ASSERT_GT(observed, 10000u);
  const double ratio = double(agree) / double(observed);
  std::printf("dense reference: %zu observed voxels, %.4f sign agreement, %zu unknown in the map\n", observed, ratio, missing);
  EXPECT_GE(ratio, 0.99);
}

TEST(OccupancyMap, SurfaceMatchesGroundTruthAndFreeSpaceIsSafe) {
  const auto& s = seq();
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  sim::Renderer& r = *s.renderer;
  const double v = map.voxelSize();
  // Precision: every surface voxel (occupied, with an observed non-occupied face neighbour,
  // i.e. the boundary the free space sees) lies within one voxel of the true surface. The
  // occupied band behind a surface is tau thick by design (the sensor model's plateau).
  std::size_t occupied = 0, near_surface = 0;
  map.forEachBlock([&](const BlockView& b) {
    for (int z = 0; z < b.cells_per_edge; ++z)
      for (int y = 0; y < b.cells_per_edge; ++y)
        for (int x = 0; x < b.cells_per_edge; ++x) {
          const VoxelData d = b.cell(x, y, z);
          if (!d.weight || d.occupancy <= 0) continue;
          const double cell = v * (1 << b.scale);
          const Vec3 p = ((b.coord * kBlockSize).cast<double>() - Vec3::Constant(map.config().map_size / 2)) * v +
                         (Vec3(x, y, z) + Vec3::Constant(0.5)) * cell;
          bool boundary = false;
          for (int a = 0; a < 6 && !boundary; ++a) {
            Vec3 q = p;
            q[a / 2] += (a % 2 ? -1 : 1) * cell;
            const auto n = map.data(q, 0);
            boundary = n && n->weight && n->occupancy <= 0;
          }
          if (!boundary) continue;
          ++occupied;
          double dist = 1e9;
          for (const Vec3& dir : {Vec3(1, 0, 0), Vec3(-1, 0, 0), Vec3(0, 1, 0), Vec3(0, -1, 0), Vec3(0, 0, 1), Vec3(0, 0, -1)})
            dist = std::min(dist, r.castRay(p, dir).distance);
          near_surface += dist <= v + 0.5 * std::sqrt(3.0) * cell;
        }
  });
  ASSERT_GT(occupied, 1000u);
  const double precision = double(near_surface) / double(occupied);
  // Recall and safety: surface points seen in the last frame are occupied, never free.
  std::size_t seen = 0, recalled = 0, free_on_surface = 0;
  for (int vv = 0; vv < depth.rows; vv += 3)
    for (int u = 0; u < depth.cols; u += 3) {
      const float z = depth.at<float>(vv, u);
      if (!(z > 0.5f && z < 3.5f)) continue;
      const Vec3 p = T_WC * s.cam.backProject(u, vv, z);
      ++seen;
      bool occ = false, fr = false;
      for (int k = 0; k < 27 && !occ; ++k) {
        const Vec3 q = p + v * Vec3(k % 3 - 1, (k / 3) % 3 - 1, k / 9 - 1);
        occ = map.state(q) == Occupancy::Occupied;
      }
      fr = map.state(p) == Occupancy::Free;
      recalled += occ;
      free_on_surface += fr;
    }
  const double recall = double(recalled) / double(seen);
  std::printf("surface voxels: precision %.4f (%zu occupied), recall %.4f (%zu points), free on surface %zu\n", precision,
              occupied, recall, seen, free_on_surface);
  EXPECT_GT(precision, 0.95);
  EXPECT_GT(recall, 0.95);
  EXPECT_LT(double(free_on_surface) / double(seen), 0.01);
  // Behind a wall stays unknown: 0.5 m past the surface along the ray of the image centre.
  const float zc = depth.at<float>(depth.rows / 2, depth.cols / 2);
  ASSERT_GT(zc, 0.5f);
  const Vec3 ray = (T_WC.linear() * s.cam.ray(depth.cols / 2, depth.rows / 2)).normalized();
  const Vec3 behind = T_WC.translation() + ray * (zc * s.cam.ray(depth.cols / 2, depth.rows / 2).norm() + 0.5);
  EXPECT_EQ(map.state(behind), Occupancy::Unknown);
}

TEST(OccupancyMap, SegmentLookupReadsTheIntegratedIds) {
  const auto& s = seq();
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  cv::Mat looked;
  // Look up the last frame's ids before integrating the next one: most pixels read their own instance.
  s.frame(5.0, depth, colour, ids, T_WC);
  map.lookupSegments(depth, s.cam, T_WC, looked);
  std::size_t valid = 0, same = 0;
  for (int v = 0; v < depth.rows; ++v)
    for (int u = 0; u < depth.cols; ++u) {
      const auto id = std::uint32_t(looked.at<std::int32_t>(v, u));
      if (id == kNotMapped || id == kNoId) continue;
      ++valid;
      same += id == std::uint32_t(ids.at<std::int32_t>(v, u));
    }
  ASSERT_GT(valid, std::size_t(depth.total() / 4));
  EXPECT_GT(double(same) / double(valid), 0.8);
}

// The fast lookup (SSE2 coordinates, packed keys, block cache, scale tables) against the
// obvious per-pixel version through the public queries: back-project in double, find the
// block, read the voxel's data.
TEST(OccupancyMap, SegmentLookupEqualsPerPixelPointQueries) {
  const auto& s = seq();
  for (const int threads : {1, 2}) {
    MapConfig cfg;
    cfg.threads = threads;
    IntegratedSequence last(cfg);
    auto& [map, depth, colour, ids, T_WC] = last;
    std::set<std::tuple<int, int, int>> blocks;
    map.forEachBlock([&](const BlockView& b) { blocks.emplace(b.coord.x(), b.coord.y(), b.coord.z()); });
    const int half = cfg.map_size / 2;
    s.frame(5.0, depth, colour, ids, T_WC);
    cv::Mat looked;
    map.lookupSegments(depth, s.cam, T_WC, looked);
    std::size_t differ = 0, with_id = 0, no_id = 0, not_mapped = 0, on_face = 0;
    for (int v = 0; v < depth.rows; ++v)
      for (int u = 0; u < depth.cols; ++u) {
        const double d = depth.at<float>(v, u);
        std::uint32_t expect = kNotMapped;
        if (d >= cfg.near_plane && d <= cfg.far_plane) {
          const Vec3 p = T_WC * (s.cam.ray(u, v) * d);
          // Points within rounding of a voxel face (the synthetic floor lies exactly on
          // z = 0) may fall either side in float: not compared.
          const Vec3 q = p / cfg.voxel_size;
          if (((q.array() - q.array().round()).abs() < 1e-3).any()) {
            ++on_face;
            continue;
          }
          const Eigen::Vector3i voxel(int(std::floor(p.x() / cfg.voxel_size)) + half, int(std::floor(p.y() / cfg.voxel_size)) + half,
                                      int(std::floor(p.z() / cfg.voxel_size)) + half);
          const bool in_block = blocks.count({voxel.x() >> 3, voxel.y() >> 3, voxel.z() >> 3}) > 0;
          const auto data = map.data(p);
          if (in_block && data) expect = data->segment != kNoId ? data->segment : (data->weight ? kNoId : kNotMapped);
        }
        const auto got = std::uint32_t(looked.at<std::int32_t>(v, u));
        differ += got != expect;
        with_id += expect != kNoId && expect != kNotMapped;
        no_id += expect == kNoId;
        not_mapped += expect == kNotMapped;
      }
    std::printf("threads %d: %zu with id, %zu without, %zu not mapped, %zu on a voxel face, %zu differ\n", threads, with_id,
                no_id, not_mapped, on_face, differ);
    EXPECT_GT(with_id, depth.total() / 4);
    EXPECT_GT(not_mapped, 0u);
    EXPECT_LT(on_face, depth.total() / 4);
    EXPECT_EQ(differ, 0u);
  }
}

TEST(OccupancyMap, CollisionBoxQuery) {
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  // In front of the camera, half way to the surface, is free; a box through the surface is not.
  const float zc = depth.at<float>(depth.rows / 2, depth.cols / 2);
  const Vec3 mid = T_WC * Vec3(0, 0, zc / 2);
  EXPECT_LT(map.maxOccupancy(Eigen::AlignedBox3d(mid - Vec3::Constant(0.1), mid + Vec3::Constant(0.1))), 0.f);
  const Vec3 hit = T_WC * Vec3(0, 0, zc);
  EXPECT_GT(map.maxOccupancy(Eigen::AlignedBox3d(hit - Vec3::Constant(0.1), hit + Vec3::Constant(0.1))), 0.f);
  // Far outside everything seen: unknown, hence not safe.
  EXPECT_EQ(map.maxOccupancy(Eigen::AlignedBox3d(Vec3(20, 20, 1), Vec3(20.2, 20.2, 1.2))), std::numeric_limits<float>::infinity());
}

TEST(OccupancyMap, InvariantsOnRealReplicaFrames) {
  const std::filesystem::path dir = std::filesystem::path(FA_SHARED_DATA_DIR) / "replica-office0-sem";
  if (!std::filesystem::exists(dir)) GTEST_SKIP() << dir << " is absent";
  const auto ds = dataset::openDataset(dir);
  OccupancyMap map;
  RgbdFrame f;
  for (std::size_t i = 0; i < 6; ++i) {
    ds->load(i, f);
    cv::Mat ids = ds->loadInstances(i);
    const auto stats = map.integrate(inputFor(ds->camera(), f.depth, f.colour, ids, *f.T_WC));
    std::printf("office0 frame %zu: %.1f ms (pyramid %.1f, carve %.1f, update %.1f, propagate %.1f), %zu blocks, %.2f MiB\n", i,
                stats.total_ms, stats.pyramid_ms, stats.carve_ms, stats.update_ms, stats.propagate_ms, map.blockCount(),
                map.memoryBytes() / 1048576.0);
    const auto errors = map.checkInvariants();
    ASSERT_TRUE(errors.empty()) << errors.front();
  }
}

}  // namespace
}  // namespace fa::map

namespace fa::map {
namespace {

TEST(OccupancyMap, RenderedDepthMatchesTheScene) {
  const auto& s = seq();
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  RenderOutput out;
  map.render(s.cam, T_WC, out);
  std::vector<double> errors;
  std::size_t in_range = 0, same_id = 0;
  for (int v = 0; v < depth.rows; ++v)
    for (int u = 0; u < depth.cols; ++u) {
      const float z = depth.at<float>(v, u);
      if (!(z > 0.5f && z < 3.5f)) continue;
      ++in_range;
      const float zr = out.depth.at<float>(v, u);
      if (zr <= 0) continue;
      errors.push_back(std::abs(zr - z));
      same_id += std::uint32_t(out.segments.at<std::int32_t>(v, u)) == std::uint32_t(ids.at<std::int32_t>(v, u));
    }
  ASSERT_GT(in_range, 1000u);
  std::nth_element(errors.begin(), errors.begin() + std::ptrdiff_t(errors.size() / 2), errors.end());
  const double coverage = double(errors.size()) / double(in_range);
  std::printf("render: coverage %.3f, median depth error %.4f m, ids equal on %.3f\n", coverage, errors[errors.size() / 2],
              double(same_id) / double(errors.size()));
  EXPECT_GT(coverage, 0.9);
  EXPECT_LT(errors[errors.size() / 2], map.voxelSize());
  EXPECT_GT(double(same_id) / double(errors.size()), 0.8);
}

}  // namespace
}  // namespace fa::map

namespace fa::map {
namespace {

// The fast path rasterises the first layer of occupied cells and resolves each pixel in closed
// form: it must give the march's answer (depth to 1e-4 m and id) from poses inside and outside
// the mapped region, on a voxel corner (the camera on three cell planes), through a map whose
// blocks have several scales (neighbours across blocks of other scales), on one thread and
// on two (the workers read the caller's buffers).
struct FastRenderCase {
  int threads;
  bool mixed_scales;
};
class FastRender : public ::testing::TestWithParam<FastRenderCase> {};

TEST_P(FastRender, EqualsReference) {
  const auto& s = seq();
  MapConfig cfg;
  cfg.threads = GetParam().threads;
  if (GetParam().mixed_scales) cfg.scale_1_footprint = 0.25, cfg.scale_2_footprint = 0.5, cfg.scale_3_footprint = 0.9;
  IntegratedSequence last(cfg);
  auto& [map, depth, colour, ids, T_WC] = last;
  std::array<std::size_t, 4> blocks_at{};
  map.forEachBlock([&](const BlockView& b) { ++blocks_at[std::size_t(b.scale)]; });
  std::printf("blocks per scale: %zu %zu %zu %zu\n", blocks_at[0], blocks_at[1], blocks_at[2], blocks_at[3]);
  if (GetParam().mixed_scales) {
    EXPECT_GT(blocks_at[0], 20u);
    EXPECT_GT(blocks_at[1] + blocks_at[2] + blocks_at[3], 20u);
  }
  std::vector<Transform> poses = {T_WC};
  Transform back = T_WC;
  back.translation() -= T_WC.linear().col(2) * 1.0;  // a metre behind the last camera
  poses.push_back(back);
  Transform turned = T_WC;
  turned.linear() = T_WC.linear() * Eigen::AngleAxisd(0.6, Vec3::UnitY()).toRotationMatrix();
  poses.push_back(turned);
  Transform on_corner = turned;
  const double v = map.voxelSize();
  on_corner.translation() = (turned.translation() / v).array().round().matrix() * v;
  poses.push_back(on_corner);
  for (const auto& T : poses) {
    RenderOutput fast, ref;
    map.render(s.cam, T, fast);
    map.renderReference(s.cam, T, ref);
    std::size_t hits = 0, differ = 0;
    for (int r = 0; r < fast.depth.rows; ++r)
      for (int u = 0; u < fast.depth.cols; ++u) {
        const float a = fast.depth.at<float>(r, u), b = ref.depth.at<float>(r, u);
        hits += b > 0;
        differ += std::abs(a - b) > 1e-4f || fast.segments.at<std::int32_t>(r, u) != ref.segments.at<std::int32_t>(r, u) ||
                  fast.colour.at<cv::Vec3b>(r, u) != ref.colour.at<cv::Vec3b>(r, u);
      }
    std::printf("fast render: %zu hits, %zu pixels differ\n", hits, differ);
    EXPECT_GT(hits, 1000u);
    EXPECT_LE(differ, hits / 10000);
  }
}

INSTANTIATE_TEST_SUITE_P(Cases, FastRender,
                         ::testing::Values(FastRenderCase{1, false}, FastRenderCase{2, false}, FastRenderCase{1, true},
                                           FastRenderCase{2, true}));


// The SSE2 normals against the obvious per-pixel cross product of back-projected neighbours.
TEST(OccupancyMap, RenderedNormalsAreCrossProductsOfNeighbouringPoints) {
  const auto& s = seq();
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  RenderOutput out;
  map.render(s.cam, T_WC, out);
  auto P = [&](int u, int v) { return Eigen::Vector3f(s.cam.ray(u, v).cast<float>() * out.depth.at<float>(v, u)); };
  std::size_t with_normal = 0, differ = 0, facing_camera = 0;
  for (int v = 0; v < out.depth.rows; ++v)
    for (int u = 0; u < out.depth.cols; ++u) {
      Eigen::Vector3f expect = Eigen::Vector3f::Zero();
      if (u + 1 < out.depth.cols && v + 1 < out.depth.rows && out.depth.at<float>(v, u) > 0 &&
          out.depth.at<float>(v, u + 1) > 0 && out.depth.at<float>(v + 1, u) > 0) {
        const Eigen::Vector3f n = (P(u, v + 1) - P(u, v)).cross(P(u + 1, v) - P(u, v));
        if (n.norm() > 1e-12f) expect = n.dot(P(u, v)) > 0 ? -n.normalized() : n.normalized();
      }
      const cv::Vec3f got = out.normals.at<cv::Vec3f>(v, u);
      differ += (Eigen::Vector3f(got[0], got[1], got[2]) - expect).norm() > 1e-3f;
      with_normal += expect.norm() > 0.5f;
      facing_camera += expect.norm() > 0.5f && expect.dot(P(u, v)) < 0;
    }
  std::printf("normals: %zu pixels with one, %zu differ\n", with_normal, differ);
  EXPECT_GT(with_normal, out.depth.total() / 2);
  EXPECT_EQ(facing_camera, with_normal);
  EXPECT_LE(differ, with_normal / 1000);
}

// An independent reference for both: march each ray in steps of 1/16 voxel through the public
// point query and stop at the first observed cell with positive log-odds. The ray cast must
// find the same cell (its id) and a depth within one cell of where the march entered it.
TEST(OccupancyMap, RenderAgreesWithAFineMarchThroughPointQueries) {
  const auto& s = seq();
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  RenderOutput out;
  map.render(s.cam, T_WC, out);
  const double v = map.voxelSize(), near = map.config().near_plane, far = map.config().far_plane;
  std::size_t rays = 0, agree = 0, both_hit = 0;
  for (int row = 0; row < s.cam.height; row += 3)
    for (int u = 0; u < s.cam.width; u += 3) {
      ++rays;
      const Vec3 d_K = T_WC.linear() * s.cam.ray(u, row);
      double t_hit = -1;
      std::optional<VoxelData> hit;
      for (double t = near; t <= far; t += v / 16) {
        const auto data = map.data(T_WC.translation() + d_K * t);
        if (data && data->weight > 0 && data->occupancy > 0 && data->scale < 3) {
          t_hit = t, hit = data;
          break;
        }
      }
      const float z = out.depth.at<float>(row, u);
      if (t_hit < 0) {
        agree += z == 0;
        continue;
      }
      if (z <= 0) continue;
      ++both_hit;
      const double cell = v * (1 << hit->scale) * std::sqrt(3.0);  // a cell's diagonal, in depth units <= this
      agree += std::abs(z - t_hit) <= cell && std::uint32_t(out.segments.at<std::int32_t>(row, u)) == hit->segment;
    }
  std::printf("fine march: %zu rays, %zu hit by both, %.4f agree\n", rays, both_hit, double(agree) / double(rays));
  EXPECT_GT(both_hit, rays / 2);
  EXPECT_GE(double(agree), 0.99 * double(rays));
}

}  // namespace
}  // namespace fa::map

namespace fa::map {
namespace {

// The mean pyramid against a direct average of the observed finest cells under each coarse
// cell (the slow reference).
TEST(OccupancyMap, MeanPyramidIsTheMeanOfObservedChildren) {
  IntegratedSequence last;
  auto& [map, depth, colour, ids, T_WC] = last;
  std::size_t checked = 0;
  map.forEachBlock([&](const BlockView& bv) {
    if (bv.scale != 0 || checked > 20000) return;
    for (int s = 1; s <= kBlockMaxScale; ++s) {
      const int n = kBlockSize >> s, e = 1 << s;
      for (int z = 0; z < n; ++z)
        for (int y = 0; y < n; ++y)
          for (int x = 0; x < n; ++x) {
            // Reference: mean over the observed children one scale finer, recursively = the
            // mean of means; computed here from the finest cells level by level.
            std::function<std::optional<float>(int, int, int, int)> mean = [&](int level, int cx, int cy, int cz) -> std::optional<float> {
              if (level == 0) {
                const VoxelData d = bv.cell(cx, cy, cz);
                return d.weight ? std::optional<float>(d.occupancy) : std::nullopt;
              }
              float sum = 0;
              int seen = 0;
              for (int k = 0; k < 8; ++k)
                if (auto m = mean(level - 1, 2 * cx + (k & 1), 2 * cy + ((k >> 1) & 1), 2 * cz + (k >> 2))) sum += *m, ++seen;
              return seen ? std::optional<float>(sum / float(seen)) : std::nullopt;
            };
            const auto expected = mean(s, x, y, z);
            if (!expected) continue;
            const Vec3 p = (bv.coord.cast<double>() * kBlockSize + Vec3(x, y, z) * e + Vec3::Constant(0.5 * e) -
                            Vec3::Constant(map.config().map_size / 2)) * map.voxelSize();
            const auto got = map.data(p, s);
            ASSERT_TRUE(got.has_value());
            ASSERT_EQ(got->scale, s);
            // Fixed point at every level: a few 1/2048 steps of rounding.
            EXPECT_NEAR(got->mean_occupancy, *expected, 4.f / 2048.f);
            ++checked;
          }
    }
  });
  EXPECT_GT(checked, 100u);
}

}  // namespace
TEST(OccupancyMap, RejectsBadConfig) {
  const auto rejects = [](auto edit) {
    MapConfig cfg;
    edit(cfg);
    EXPECT_THROW(OccupancyMap{cfg}, std::invalid_argument);
  };
  rejects([](MapConfig& c) { c.voxel_size = 0; });
  rejects([](MapConfig& c) { c.map_size = 1000; });      // not a power of two
  rejects([](MapConfig& c) { c.map_size = 16384; });     // above what the id lookup packs
  rejects([](MapConfig& c) { c.far_plane = c.near_plane; });
  rejects([](MapConfig& c) { c.uncertainty_model = "cubic"; });
  EXPECT_NO_THROW(OccupancyMap([] { MapConfig c; c.map_size = 8192; return c; }()));
}

}  // namespace fa::map

