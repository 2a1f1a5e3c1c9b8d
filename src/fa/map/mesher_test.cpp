// Marching cubes on the occupancy map against an analytic floor-and-box scene.
#include "fa/map/mesher.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <limits>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

#include <gtest/gtest.h>

#include "fa/map/map_test_util.hpp"

namespace fa::map {
namespace {

namespace fs = std::filesystem;

struct Meshed {
  test::AnalyticScene scene;
  OccupancyMap map{test::testMapConfig()};
  Mesh mesh;
  Meshed() {
    test::integrateScene(map, scene);
    mesh = extractMesh(map);
  }
};

const Meshed& meshed() {
  static Meshed m;
  return m;
}

Vec3 vertex(const Mesh& mesh, int i) { return mesh.vertices_K[std::size_t(i)].cast<double>(); }

// Distance (m) from p_K to the nearest of the box's 12 edges.
double boxEdgeDistance(const test::AnalyticScene& s, const Vec3& p_K) {
  double best = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 8; ++a)
    for (int axis = 0; axis < 3; ++axis) {
      if (a & (1 << axis)) continue;
      const Vec3 lo = s.box.corner(Eigen::AlignedBox3d::CornerType(a));
      const Vec3 hi = s.box.corner(Eigen::AlignedBox3d::CornerType(a | (1 << axis)));
      const double t = std::clamp((p_K - lo).dot(hi - lo) / (hi - lo).squaredNorm(), 0.0, 1.0);
      best = std::min(best, (p_K - (lo + t * (hi - lo))).norm());
    }
  return best;
}

// Undirected edge -> number of triangles using it.
std::map<std::pair<int, int>, int> edgeUse(const Mesh& mesh) {
  std::map<std::pair<int, int>, int> use;
  for (const auto& t : mesh.triangles)
    for (int k = 0; k < 3; ++k) {
      const int a = t[k], b = t[(k + 1) % 3];
      ++use[{std::min(a, b), std::max(a, b)}];
    }
  return use;
}

void expectWellFormed(const Mesh& mesh) {
  ASSERT_EQ(mesh.colours.size(), mesh.vertices_K.size());
  ASSERT_EQ(mesh.segments.size(), mesh.vertices_K.size());
  std::set<std::array<std::uint32_t, 3>> positions;
  for (const auto& p : mesh.vertices_K) {
    std::array<std::uint32_t, 3> bits;
    std::memcpy(bits.data(), p.data(), sizeof(bits));
    EXPECT_TRUE(positions.insert(bits).second) << "duplicate vertex at " << p.transpose();
  }
  const int n = int(mesh.vertices_K.size());
  for (const auto& t : mesh.triangles) {
    for (int k = 0; k < 3; ++k) ASSERT_TRUE(t[k] >= 0 && t[k] < n) << "index " << t[k] << " of " << n;
    EXPECT_TRUE(t[0] != t[1] && t[1] != t[2] && t[0] != t[2]) << t.transpose();
  }
  // Each cube is polygonised once: no triangle twice, no edge shared by more than two.
  std::set<std::array<int, 3>> seen;
  for (const auto& t : mesh.triangles) {
    std::array<int, 3> sorted{t[0], t[1], t[2]};
    std::sort(sorted.begin(), sorted.end());
    EXPECT_TRUE(seen.insert(sorted).second) << "triangle " << t.transpose() << " twice";
  }
  for (const auto& [edge, count] : edgeUse(mesh)) EXPECT_LE(count, 2) << edge.first << "-" << edge.second;
}

TEST(Mesher, EmptyMapGivesEmptyMesh) {
  const Mesh mesh = extractMesh(OccupancyMap(test::testMapConfig()));
  EXPECT_TRUE(mesh.vertices_K.empty());
  EXPECT_TRUE(mesh.triangles.empty());
}

TEST(Mesher, MeshIsWellFormed) {
  const auto& m = meshed();
  ASSERT_GT(m.mesh.triangles.size(), 100u);
  expectWellFormed(m.mesh);
}

TEST(Mesher, EveryVertexLiesWithinOneVoxelOfTheSurface) {
  // Within one voxel of the scene everywhere but at the box's edges: there the sensor model's
  // occupied band (tau behind the measured surface along each ray) reaches past the box's
  // silhouette for grazing rays, so the field's zero crossing may stand off by up to two voxels.
  const auto& m = meshed();
  const double v = m.map.voxelSize();
  constexpr double kEdgeZone = 2, kEdgeTolerance = 2;  // voxels
  double worst = 0;
  std::size_t near_edges = 0;
  for (std::size_t i = 0; i < m.mesh.vertices_K.size(); ++i) {
    const Vec3 p = vertex(m.mesh, int(i));
    const double d = m.scene.distance(p);
    const bool at_edge = boxEdgeDistance(m.scene, p) < kEdgeZone * v;
    near_edges += at_edge;
    if (!at_edge) worst = std::max(worst, d);
    EXPECT_LE(d, (at_edge ? kEdgeTolerance : 1.0) * v) << "vertex " << i << " at " << p.transpose();
  }
  EXPECT_LT(near_edges, m.mesh.vertices_K.size() / 20);
  RecordProperty("worst_distance_m", std::to_string(worst));
}

TEST(Mesher, TrianglesFaceFreeSpace) {
  // Floor triangles away from the box have normals pointing up, towards the cameras.
  const auto& m = meshed();
  const double v = m.map.voxelSize();
  std::size_t floor_triangles = 0, up = 0;
  for (const auto& t : m.mesh.triangles) {
    const Vec3 a = vertex(m.mesh, t[0]), b = vertex(m.mesh, t[1]), c = vertex(m.mesh, t[2]);
    const Vec3 centre = (a + b + c) / 3;
    if (m.scene.boxDistance(centre) < 3 * v) continue;
    ++floor_triangles;
    up += (b - a).cross(c - a).z() > 0;
  }
  ASSERT_GT(floor_triangles, 100u);
  EXPECT_EQ(up, floor_triangles);
}

TEST(Mesher, CoversTheObservedFloor) {
  // The floor columns (voxel-sized cells in x, y) whose centre some camera sees within range
  // and not hidden by the box; a horizontal plane crosses one vertical grid edge per column,
  // so about as many floor vertices are expected.
  const auto& m = meshed();
  const double v = m.map.voxelSize();
  const MapConfig& cfg = m.map.config();
  const PinholeCamera cam = test::testCamera();
  const auto poses = test::testPoses(m.scene);
  constexpr double kVisibleTolerance = 1e-6;  // m, between the cast and the projected depth
  const int reach = int(std::ceil((cfg.far_plane + 2) / v));  // columns around the origin to test
  std::size_t columns = 0;
  for (int i = -reach; i < reach; ++i)
    for (int j = -reach; j < reach; ++j) {
      const Vec3 p_K((i + 0.5) * v, (j + 0.5) * v, m.scene.floor_z);
      if (m.scene.boxDistance(p_K) < 2 * v) continue;
      for (const Transform& T_KC : poses) {
        const Vec3 p_C = T_KC.inverse() * p_K;
        if (p_C.z() < cfg.near_plane || p_C.z() > cfg.far_plane) continue;
        const auto uv = cam.project(p_C);
        if (!uv || !cam.inImage(*uv)) continue;
        std::uint32_t id = 0;
        const double t = m.scene.cast(T_KC.translation(), T_KC.linear() * (p_C / p_C.z()), &id);
        if (id != m.scene.floor_id || std::abs(t - p_C.z()) > kVisibleTolerance) continue;
        ++columns;
        break;
      }
    }
  std::size_t floor_vertices = 0;
  for (std::size_t i = 0; i < m.mesh.vertices_K.size(); ++i) {
    const Vec3 p = vertex(m.mesh, int(i));
    floor_vertices += m.scene.floorDistance(p) < v && m.scene.boxDistance(p) >= 2 * v;
  }
  RecordProperty("floor_columns", int(columns));
  RecordProperty("floor_vertices", int(floor_vertices));
  ASSERT_GT(columns, 5000u);
  EXPECT_GT(double(floor_vertices), 0.9 * double(columns));
  EXPECT_LT(double(floor_vertices), 1.1 * double(columns));
}

TEST(Mesher, NoHolesAcrossBlockBorders) {
  // In the floor region every camera sees fully, every mesh edge is shared by two triangles.
  const auto& m = meshed();
  const Eigen::AlignedBox2d region(Eigen::Vector2d(0.9, -0.3), Eigen::Vector2d(1.5, 0.3));
  std::size_t inner = 0;
  for (const auto& [edge, count] : edgeUse(m.mesh)) {
    const Vec3 mid = 0.5 * (vertex(m.mesh, edge.first) + vertex(m.mesh, edge.second));
    if (!region.contains(mid.head<2>())) continue;
    ++inner;
    EXPECT_EQ(count, 2) << "edge at " << mid.transpose();
  }
  // The region spans several 40 cm blocks.
  EXPECT_GT(inner, 300u);
}

// Counts the vertices away from the floor-box junction by the id they carry; fails on an id
// of the other surface.
struct IdCounts {
  std::size_t floor_right = 0, floor_none = 0, box_right = 0, box_none = 0;
};
IdCounts countIds(const Mesh& mesh, const test::AnalyticScene& scene, double v) {
  IdCounts c;
  for (std::size_t i = 0; i < mesh.vertices_K.size(); ++i) {
    const Vec3 p = vertex(mesh, int(i));
    const std::uint32_t id = mesh.segments[i];
    if (scene.boxDistance(p) > 2 * v) {
      (id == scene.floor_id ? c.floor_right : c.floor_none)++;
      EXPECT_TRUE(id == scene.floor_id || id == kNoId) << "floor vertex at " << p.transpose() << " has id " << id;
    } else if (scene.floorDistance(p) > 2 * v) {
      (id == scene.box_id ? c.box_right : c.box_none)++;
      EXPECT_TRUE(id == scene.box_id || id == kNoId) << "box vertex at " << p.transpose() << " has id " << id;
    }
  }
  return c;
}

TEST(Mesher, VerticesCarryTheIntegratedSegmentIds) {
  // Ids are written within surface_band of the measured surface along each ray. The occupied
  // end of a floor edge lies 0.76 voxel below the floor (floor at 0.013 m, voxel centres at
  // +-0.025 m), 0.76 / sin(15 deg) < 3 voxels along the most grazing rays here: with a band of
  // 3 voxels every vertex carries the id of its surface.
  test::AnalyticScene scene;
  MapConfig cfg = test::testMapConfig();
  cfg.surface_band = 3;
  OccupancyMap map(cfg);
  test::integrateScene(map, scene);
  const Mesh mesh = extractMesh(map);
  const IdCounts c = countIds(mesh, scene, map.voxelSize());
  EXPECT_GT(c.floor_right, 5000u);
  EXPECT_GT(c.box_right, 200u);
  EXPECT_EQ(c.floor_none, 0u);
  EXPECT_EQ(c.box_none, 0u);
}

TEST(Mesher, VerticesNeverCarryAnotherSurfacesId) {
  // With the default band, grazing views leave some surface voxels without id (kNoId), but
  // none with the other surface's.
  const auto& m = meshed();
  const IdCounts c = countIds(m.mesh, m.scene, m.map.voxelSize());
  EXPECT_GT(c.floor_right, c.floor_none);
  EXPECT_GT(c.box_right, 100u);
}

TEST(Mesher, BlocksOfDifferentScalesJoin) {
  // Coarse integration from 1 m on: neighbouring blocks hold different scales.
  test::AnalyticScene scene;
  MapConfig cfg = test::testMapConfig();
  cfg.scale_1_footprint = 0.25;  // voxels per pixel: scale 1 from 1 m, 2 from 2 m, 3 from 3 m (fx = 80 px)
  cfg.scale_2_footprint = 0.5;
  cfg.scale_3_footprint = 0.75;
  OccupancyMap map(cfg);
  test::integrateScene(map, scene);
  std::set<int> scales;
  map.forEachBlock([&](const BlockView& b) { scales.insert(b.scale); });
  ASSERT_GE(scales.size(), 3u);
  const Mesh mesh = extractMesh(map);
  ASSERT_GT(mesh.triangles.size(), 100u);
  expectWellFormed(mesh);
  // A block at scale s holds cells of 2^s voxels: the surface is within one such cell.
  const double coarsest = map.voxelSize() * (1 << *scales.rbegin());
  for (std::size_t i = 0; i < mesh.vertices_K.size(); ++i)
    EXPECT_LE(scene.distance(vertex(mesh, int(i))), coarsest) << mesh.vertices_K[i].transpose();
}

TEST(Mesher, PlyRoundTrip) {
  const auto& m = meshed();
  const fs::path dir = fs::temp_directory_path() / ("fa_mesher_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const fs::path file = dir / "mesh.ply";
  writeMeshPly(m.mesh, file);
  EXPECT_FALSE(fs::exists(file.string() + ".tmp"));

  std::ifstream in(file, std::ios::binary);
  ASSERT_TRUE(in);
  std::string line;
  std::size_t vertices = 0, faces = 0;
  std::vector<std::string> properties;
  std::getline(in, line);
  EXPECT_EQ(line, "ply");
  while (std::getline(in, line) && line != "end_header") {
    std::istringstream ls(line);
    std::string word, name;
    ls >> word;
    if (word == "format") {
      ls >> name;
      EXPECT_EQ(name, "binary_little_endian");
    } else if (word == "element") {
      std::size_t count;
      ls >> name >> count;
      (name == "vertex" ? vertices : faces) = count;
    } else if (word == "property") {
      properties.push_back(line.substr(9));
    }
  }
  ASSERT_EQ(line, "end_header");
  EXPECT_EQ(vertices, m.mesh.vertices_K.size());
  EXPECT_EQ(faces, m.mesh.triangles.size());
  const std::vector<std::string> expected = {"float x", "float y", "float z", "uchar red", "uchar green", "uchar blue",
                                             "uint segment", "list uchar int vertex_indices"};
  EXPECT_EQ(properties, expected);

  // The body: 19 bytes per vertex, 13 per face, nothing after.
  const std::string body((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  constexpr std::size_t kVertexBytes = 19, kFaceBytes = 13;
  ASSERT_EQ(body.size(), vertices * kVertexBytes + faces * kFaceBytes);
  for (std::size_t i = 0; i < vertices; ++i) {
    const char* p = body.data() + i * kVertexBytes;
    Eigen::Vector3f pos;
    std::memcpy(pos.data(), p, 12);
    std::array<std::uint8_t, 3> rgb;
    std::memcpy(rgb.data(), p + 12, 3);
    std::uint32_t segment;
    std::memcpy(&segment, p + 15, 4);
    ASSERT_EQ(pos, m.mesh.vertices_K[i]);
    ASSERT_EQ(rgb, m.mesh.colours[i]);
    ASSERT_EQ(segment, m.mesh.segments[i]);
  }
  for (std::size_t i = 0; i < faces; ++i) {
    const char* p = body.data() + vertices * kVertexBytes + i * kFaceBytes;
    ASSERT_EQ(std::uint8_t(p[0]), 3);
    Eigen::Vector3i t;
    std::memcpy(t.data(), p + 1, 12);
    ASSERT_EQ(t, m.mesh.triangles[i]);
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fa::map
