// The map file: round trips that preserve every query, and every way a file can be bad.
#include "fa/map/map_io.hpp"

#include <unistd.h>

#include <cstring>
#include <fstream>
#include <random>
#include <sstream>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "fa/core/error.hpp"
#include "fa/map/map_test_util.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/map_folder.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace fa::map {
namespace {

namespace fs = std::filesystem;
using Bytes = std::vector<unsigned char>;

/// A scratch folder removed at the end of the test.
struct ScratchDir {
  fs::path path;
  ScratchDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path = fs::temp_directory_path() / fmt::format("fa_map_io_{}_{}_{}", info->test_suite_name(), info->name(), ::getpid());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~ScratchDir() { fs::remove_all(path); }
  fs::path operator/(const std::string& name) const { return path / name; }
};

Bytes readBytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return Bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void writeBytes(const fs::path& file, const Bytes& b) {
  std::ofstream out(file, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(b.data()), std::streamsize(b.size()));
}

template <class T>
T getField(const Bytes& b, std::size_t offset) {
  T v;
  std::memcpy(&v, b.data() + offset, sizeof(T));
  return v;
}

template <class T>
void setField(Bytes& b, std::size_t offset, T v) {
  std::memcpy(b.data() + offset, &v, sizeof(T));
}

/// Rewrites the trailing checksum so that only the deliberate change is wrong.
void fixChecksum(Bytes& b) {
  setField(b, b.size() - map_file::kChecksumBytes, crc32(b.data(), b.size() - map_file::kChecksumBytes));
}

/// Asserts that loading `file` throws fa::InputError naming the file and containing `problem`.
void expectLoadError(const fs::path& file, const std::string& problem) {
  try {
    (void)OccupancyMap::load(file);
    ADD_FAILURE() << "loading " << file << " did not throw (expected \"" << problem << "\")";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(file.filename().string()), std::string::npos) << what;
    EXPECT_EQ(e.file(), file);
    EXPECT_NE(what.find(problem), std::string::npos) << "message: " << what << "\nexpected: " << problem;
  }
}

/// The analytic scene integrated at several scales (neighbouring blocks differ), with colour
/// and ids; saved once.
struct SavedScene {
  test::AnalyticScene scene;
  OccupancyMap map{config()};
  static MapConfig config() {
    MapConfig cfg = test::testMapConfig();
    cfg.scale_1_footprint = 0.25;  // voxels per pixel (fx = 80 px): scale 1 from 1 m, 2 from 2 m, 3 from 3 m
    cfg.scale_2_footprint = 0.5;
    cfg.scale_3_footprint = 0.75;
    return cfg;
  }
  SavedScene() { test::integrateScene(map, scene); }
};

const SavedScene& saved() {
  static SavedScene s;
  return s;
}

/// Points on a grid over the allocated blocks plus a margin, and random points.
std::vector<Vec3> probePoints(const OccupancyMap& map) {
  Eigen::AlignedBox3d box;
  const double v = map.voxelSize(), half = map.config().map_size / 2;
  map.forEachBlock([&](const BlockView& b) {
    const Vec3 lo = (b.coord.cast<double>() * kBlockSize - Vec3::Constant(half)) * v;
    box.extend(lo);
    box.extend(lo + Vec3::Constant(kBlockSize * v));
  });
  box.min() -= Vec3::Constant(0.5);
  box.max() += Vec3::Constant(0.5);
  std::vector<Vec3> points;
  const Vec3 step = box.sizes() / 40.0;
  for (int z = 0; z <= 40; ++z)
    for (int y = 0; y <= 40; ++y)
      for (int x = 0; x <= 40; ++x) points.push_back(box.min() + Vec3(x * step.x(), y * step.y(), z * step.z()));
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> U(0, 1);
  for (int i = 0; i < 20000; ++i) points.push_back(box.min() + Vec3(U(rng), U(rng), U(rng)).cwiseProduct(box.sizes()));
  return points;
}

void expectSameData(const std::optional<VoxelData>& a, const std::optional<VoxelData>& b, const Vec3& p, int s) {
  ASSERT_EQ(a.has_value(), b.has_value()) << "at " << p.transpose() << " scale " << s;
  if (!a) return;
  EXPECT_EQ(a->occupancy, b->occupancy);
  EXPECT_EQ(a->weight, b->weight);
  EXPECT_EQ(a->observed, b->observed);
  EXPECT_EQ(a->segment, b->segment);
  EXPECT_EQ(a->scale, b->scale);
  EXPECT_TRUE(a->r == b->r && a->g == b->g && a->b == b->b) << "colour at " << p.transpose();
}

/// Every query of the public API agrees between the two maps.
void expectSameMap(const OccupancyMap& a, const OccupancyMap& b) {
  ASSERT_EQ(a.blockCount(), b.blockCount());
  ASSERT_EQ(a.nodeCount(), b.nodeCount());
  EXPECT_EQ(a.checkInvariants(), b.checkInvariants());
  EXPECT_EQ(a.voxelSize(), b.voxelSize());
  for (const Vec3& p : probePoints(a)) {
    for (int s = 0; s <= kBlockMaxScale; ++s) {  // scales above 3 on a scale-3 block read past its (empty) pyramid
      expectSameData(a.data(p, s), b.data(p, s), p, s);
      ASSERT_EQ(a.state(p, s), b.state(p, s));
    }
    ASSERT_EQ(a.segmentAt(p), b.segmentAt(p));
    ASSERT_EQ(a.interpOccupancy(p), b.interpOccupancy(p));
  }
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> U(-3, 3), S(0.05, 1.0);
  for (int i = 0; i < 500; ++i) {
    const Vec3 lo(U(rng), U(rng), U(rng) / 3);
    const Eigen::AlignedBox3d box(lo, lo + Vec3(S(rng), S(rng), S(rng)));
    ASSERT_EQ(a.maxOccupancy(box), b.maxOccupancy(box));
  }
  // Same blocks, in the same order, with the same cells.
  std::vector<std::string> ca, cb;
  auto dump = [](std::vector<std::string>& out) {
    return [&out](const BlockView& v) {
      std::string s = fmt::format("{} {} {} s{}:", v.coord.x(), v.coord.y(), v.coord.z(), v.scale);
      for (int z = 0; z < v.cells_per_edge; ++z)
        for (int y = 0; y < v.cells_per_edge; ++y)
          for (int x = 0; x < v.cells_per_edge; ++x) {
            const VoxelData d = v.cell(x, y, z);
            s += fmt::format(" {}/{}/{}/{}", d.occupancy, d.weight, d.observed, d.segment);
          }
      out.push_back(std::move(s));
    };
  };
  a.forEachBlock(dump(ca));
  b.forEachBlock(dump(cb));
  EXPECT_EQ(ca, cb);
}

// ---- the checksum --------------------------------------------------------------------------

TEST(MapIo, Crc32MatchesTheStandardCheckValue) {
  const char* check = "123456789";
  EXPECT_EQ(crc32(check, 9), 0xCBF43926u);
  EXPECT_EQ(crc32(nullptr, 0), 0u);
  // Against the bitwise definition on arbitrary bytes.
  std::mt19937 rng(3);
  Bytes data(1000);
  for (auto& b : data) b = static_cast<unsigned char>(rng());
  std::uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : data) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
  }
  EXPECT_EQ(crc32(data.data(), data.size()), c ^ 0xFFFFFFFFu);
}

// ---- round trips ---------------------------------------------------------------------------

TEST(MapIo, RoundTripIsByteIdenticalAndPreservesQueries) {
  const auto& s = saved();
  ASSERT_TRUE(s.map.checkInvariants().empty());
  ASSERT_GT(s.map.blockCount(), 50u);
  std::set<int> scales;
  s.map.forEachBlock([&](const BlockView& b) { scales.insert(b.scale); });
  EXPECT_GE(scales.size(), 3u) << "the scene should produce blocks at several scales";

  ScratchDir dir;
  s.map.save(dir / "a.famap");
  const OccupancyMap loaded = OccupancyMap::load(dir / "a.famap");
  loaded.save(dir / "b.famap");
  const Bytes a = readBytes(dir / "a.famap"), b = readBytes(dir / "b.famap");
  ASSERT_GT(a.size(), 1000u);
  EXPECT_TRUE(a == b) << "re-saved file differs (" << a.size() << " vs " << b.size() << " bytes)";
  EXPECT_TRUE(loaded.checkInvariants().empty());
  expectSameMap(s.map, loaded);
}

TEST(MapIo, LoadedMapKeepsTheConfiguration) {
  // Every MapConfig field, set away from its default, survives.
  MapConfig cfg;
  cfg.voxel_size = 0.04;
  cfg.map_size = 512;
  cfg.near_plane = 0.3;
  cfg.far_plane = 5.5;
  cfg.log_odd_min = -4.5f;
  cfg.log_odd_max = 4.25f;
  cfg.max_weight = 17;
  cfg.uncertainty_model = "linear";
  cfg.k_sigma = 0.02f;
  cfg.sigma_min_factor = 2.5f;
  cfg.sigma_max_factor = 11;
  cfg.k_tau = 0.015f;
  cfg.tau_min_factor = 2.75f;
  cfg.tau_max_factor = 10;
  cfg.prune_threshold = -90;
  cfg.free_threshold = -0.25f;
  cfg.occupied_threshold = 0.125f;
  cfg.scale_1_footprint = 1.25;
  cfg.scale_2_footprint = 2.5;
  cfg.scale_3_footprint = 5;
  cfg.surface_band = 1.5f;
  cfg.id_vote_max = 9;
  cfg.threads = 3;
  ScratchDir dir;
  OccupancyMap(cfg).save(dir / "cfg.famap");
  MapConfig got = OccupancyMap::load(dir / "cfg.famap").config();
  std::vector<std::string> want, have;
  cfg.visit([&](const char* name, const auto& v, auto&&...) { want.push_back(fmt::format("{}={}", name, v)); });
  got.visit([&](const char* name, const auto& v, auto&&...) { have.push_back(fmt::format("{}={}", name, v)); });
  EXPECT_EQ(want, have);
  EXPECT_EQ(MapConfig().uncertainty_model, "quadratic") << "the test sets every field away from its default";
}

TEST(MapIo, LoadedMapMeshesIdentically) {
  const auto& s = saved();
  ScratchDir dir;
  s.map.save(dir / "m.famap");
  const Mesh a = extractMesh(s.map), b = extractMesh(OccupancyMap::load(dir / "m.famap"));
  ASSERT_GT(a.triangles.size(), 0u);
  EXPECT_EQ(a.vertices_K, b.vertices_K);
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(a.segments, b.segments);
}

TEST(MapIo, LoadedMapIntegratesLikeTheOriginal) {
  // Integration after loading continues exactly as without the round trip.
  test::AnalyticScene scene;
  OccupancyMap a(test::testMapConfig());
  test::integrateScene(a, scene);
  ScratchDir dir;
  a.save(dir / "i.famap");
  OccupancyMap b = OccupancyMap::load(dir / "i.famap");
  scene.box.translate(Vec3(0.2, 0.1, 0));  // the box moved
  test::integrateScene(a, scene);
  test::integrateScene(b, scene);
  EXPECT_TRUE(b.checkInvariants().empty());
  expectSameMap(a, b);
  a.save(dir / "a2.famap");
  b.save(dir / "b2.famap");
  EXPECT_TRUE(readBytes(dir / "a2.famap") == readBytes(dir / "b2.famap"));
}

TEST(MapIo, SimulatedBuildingRoundTrip) {
  sim::SimConfig sc;
  sc.width = 160;
  sc.height = 120;
  const sim::Scene scene = sim::generateBuilding(sc);
  const sim::Trajectory traj(scene.path_xy, sc);
  const sim::Renderer renderer(scene, 1);
  const PinholeCamera cam = sim::simCamera(sc);
  OccupancyMap map;
  cv::Mat ids;
  for (double t : {1.0, 1.5, 2.0, 2.5, 3.0}) {
    sim::RenderBuffers buf;
    const Transform T_WC = traj.T_WC(t);
    renderer.render(cam, T_WC, buf);
    buf.instance.convertTo(ids, CV_32S);
    IntegrationInput in;
    in.depth = &buf.depth;
    in.depth_camera = cam;
    in.colour = &buf.colour;
    in.colour_camera = cam;
    in.segments = &ids;
    in.segment_camera = cam;
    in.T_KC = T_WC;
    map.integrate(in);
  }
  ScratchDir dir;
  map.save(dir / "sim.famap");
  const OccupancyMap loaded = OccupancyMap::load(dir / "sim.famap");
  loaded.save(dir / "sim2.famap");
  EXPECT_TRUE(readBytes(dir / "sim.famap") == readBytes(dir / "sim2.famap"));
  EXPECT_TRUE(loaded.checkInvariants().empty());
  expectSameMap(map, loaded);
  const Mesh a = extractMesh(map), b = extractMesh(loaded);
  ASSERT_GT(a.triangles.size(), 1000u);
  EXPECT_EQ(a.vertices_K, b.vertices_K);
  EXPECT_EQ(a.triangles, b.triangles);
}

TEST(MapIo, EmptyMapRoundTrip) {
  ScratchDir dir;
  const OccupancyMap empty(test::testMapConfig());
  empty.save(dir / "e.famap");
  const OccupancyMap loaded = OccupancyMap::load(dir / "e.famap");
  EXPECT_EQ(loaded.blockCount(), 0u);
  EXPECT_EQ(loaded.nodeCount(), 1u);
  EXPECT_EQ(loaded.state(Vec3(0.3, 0.2, 0.1)), Occupancy::Unknown);
}

TEST(MapIo, SavingOverAMapReplacesItAtomically) {
  const auto& s = saved();
  ScratchDir dir;
  const fs::path file = dir / "over.famap";
  OccupancyMap(test::testMapConfig()).save(file);  // an empty map first
  s.map.save(file);
  std::vector<fs::path> entries;
  for (const auto& e : fs::directory_iterator(dir.path)) entries.push_back(e.path().filename());
  EXPECT_EQ(entries, std::vector<fs::path>{"over.famap"}) << "a temporary file was left behind";
  const OccupancyMap loaded = OccupancyMap::load(file);
  EXPECT_EQ(loaded.blockCount(), s.map.blockCount());
  EXPECT_EQ(loaded.nodeCount(), s.map.nodeCount());
}

// ---- bad files -----------------------------------------------------------------------------

class MapIoBadFile : public ::testing::Test {
 protected:
  void SetUp() override {
    saved().map.save(dir_ / "good.famap");
    good_ = readBytes(dir_ / "good.famap");
    ASSERT_GT(good_.size(), 1000u);
  }
  fs::path write(const std::string& name, const Bytes& b) {
    writeBytes(dir_ / name, b);
    return dir_ / name;
  }
  ScratchDir dir_;
  Bytes good_;
};

TEST_F(MapIoBadFile, MissingFile) { expectLoadError(dir_ / "absent.famap", "does not exist"); }

TEST_F(MapIoBadFile, TruncatedFile) {
  const Bytes half(good_.begin(), good_.begin() + std::ptrdiff_t(good_.size() / 2));
  expectLoadError(write("half.famap", half),
                  fmt::format("truncated: expected {} bytes, got {}", good_.size(), half.size()));
  // Shorter than the fixed header, or than the magic itself.
  expectLoadError(write("head.famap", Bytes(good_.begin(), good_.begin() + 20)), "truncated: expected at least");
  expectLoadError(write("magic.famap", Bytes(good_.begin(), good_.begin() + 3)), "truncated");
  expectLoadError(write("empty.famap", Bytes()), "bad magic");
}

TEST_F(MapIoBadFile, ForeignFiles) {
  std::vector<unsigned char> png;
  ASSERT_TRUE(cv::imencode(".png", cv::Mat(4, 4, CV_8UC3, cv::Scalar(1, 2, 3)), png));
  expectLoadError(write("image.png", png), "not a FindAnything map (bad magic)");
  const std::string text = "voxel_size: 0.05\nmap_size: 1024\n";
  expectLoadError(write("config.yaml", Bytes(text.begin(), text.end())), "not a FindAnything map (bad magic)");
}

TEST_F(MapIoBadFile, FlippedByteFailsTheChecksum) {
  Bytes bad = good_;
  bad[bad.size() / 2] ^= 0x10;
  expectLoadError(write("flipped.famap", bad), "checksum mismatch (corrupt file)");
  Bytes bad_crc = good_;
  bad_crc.back() ^= 0x01;
  expectLoadError(write("crc.famap", bad_crc), "checksum mismatch (corrupt file)");
}

TEST_F(MapIoBadFile, NewerVersion) {
  Bytes bad = good_;
  ASSERT_EQ(getField<std::uint32_t>(bad, map_file::kVersionOffset), map_file::kVersion);
  setField<std::uint32_t>(bad, map_file::kVersionOffset, map_file::kVersion + 1);
  fixChecksum(bad);
  expectLoadError(write("v2.famap", bad), fmt::format("format version {} is newer than this build ({})",
                                                      map_file::kVersion + 1, map_file::kVersion));
}

TEST_F(MapIoBadFile, TrailingBytes) {
  Bytes bad = good_;
  bad.push_back(0);
  expectLoadError(write("long.famap", bad), "1 bytes after the end of the map");
}

TEST_F(MapIoBadFile, InconsistentIndices) {
  const auto header = getField<std::uint32_t>(good_, map_file::kHeaderSizeOffset);
  const auto nodes = getField<std::uint32_t>(good_, map_file::kNodeCountOffset);
  // The root's first child slot points past the node pool.
  constexpr std::size_t kChildOffset = 5 * 4;  // after corner[3], size, parent
  Bytes bad = good_;
  setField<std::int32_t>(bad, header + kChildOffset, std::int32_t(nodes + 5));
  setField<std::uint8_t>(bad, header + kChildOffset + 8 * 4, 0);  // child_is_block: all nodes
  fixChecksum(bad);
  expectLoadError(write("child.famap", bad), "inconsistent map file");
  // A node count that does not match the records.
  Bytes count = good_;
  setField<std::uint32_t>(count, map_file::kNodeCountOffset, nodes + 1);
  fixChecksum(count);
  expectLoadError(write("count.famap", count), "inconsistent map file");
  // The root given a parent.
  Bytes parent = good_;
  setField<std::int32_t>(parent, header + 4 * 4, 1);
  fixChecksum(parent);
  expectLoadError(write("parent.famap", parent), "inconsistent map file: node 0 is not the root");
}

TEST_F(MapIoBadFile, InvalidConfiguration) {
  Bytes bad = good_;
  setField<std::int32_t>(bad, map_file::kConfigOffset + 8, 1000);  // map_size, not a power of two
  fixChecksum(bad);
  expectLoadError(write("cfg.famap", bad), "invalid map configuration");
}

}  // namespace
}  // namespace fa::map
