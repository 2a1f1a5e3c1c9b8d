// fa map / fa mesh end to end on a small synthetic dataset, and their bad-input behaviour.
#include "fa/pipeline/map_builder.hpp"

#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/dataset/test_util.hpp"
#include "fa/sim/writer.hpp"

namespace fa::pipeline {
namespace {

using dataset::test::TempDir;
using dataset::test::quoted;
using dataset::test::runFa;

TEST(FaMap, MapsASyntheticSceneAndReexportsTheMesh) {
  TempDir dir("famap");
  sim::SimConfig cfg;
  cfg.width = 128;
  cfg.height = 96;
  cfg.frames = 12;
  cfg.gt_points_per_m2 = 5;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto r = runFa("map -q " + quoted(dir / "scene") + " --out " + quoted(dir / "map"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"map.famap", "mesh.ply", "mesh.png", "render.png", "map.json"})
    EXPECT_TRUE(std::filesystem::exists(dir / "map" / f)) << f;
  std::ifstream in(dir / "map" / "map.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["frames_integrated"], 12);
  EXPECT_GT(j["mesh_triangles"].get<int>(), 100);
  EXPECT_GT(j["blocks"].get<int>(), 10);
  // The saved map can be meshed again later without re-running anything.
  const auto m = runFa("mesh " + quoted(dir / "map" / "map.famap") + " --out " + quoted(dir / "again.ply"));
  ASSERT_EQ(m.exit_code, 0) << m.err;
  EXPECT_EQ(std::filesystem::file_size(dir / "again.ply"), std::filesystem::file_size(dir / "map" / "mesh.ply"));
}

TEST(FaMap, BadInputNamesTheFileAndExitsNonZero) {
  TempDir dir("famap_bad");
  dataset::test::writeText(dir / "broken.famap", "this is not a map");
  const auto m = runFa("mesh " + quoted(dir / "broken.famap") + " --out " + quoted(dir / "x.ply"));
  EXPECT_EQ(m.exit_code, 2);
  EXPECT_NE(m.err.find("broken.famap"), std::string::npos) << m.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "x.ply"));
  const auto r = runFa("map -q " + quoted(dir / "no-such-folder") + " --out " + quoted(dir / "out"));
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("no-such-folder"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace fa::pipeline
