// fa map / fa mesh end to end on a small synthetic dataset, and their bad-input behaviour.
#include "fa/pipeline/map_builder.hpp"
#include "fa/sim/test_scene.hpp"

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
  auto cfg = sim::test::smallScene(128, 96, 12, 5);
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

#include "fa/pipeline/demo_report.hpp"

namespace fa::pipeline {
namespace {

// The semantic pipeline end to end through the CLI: map with the sim backends, query the
// saved folder later, evaluate it.
TEST(SemanticPipeline, MapQueryAndEvalASyntheticScene) {
  TempDir dir("fasem");
  auto cfg = sim::test::smallScene(160, 120, 40, 50);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto r = runFa("map -q " + quoted(dir / "scene") + " --out " + quoted(dir / "map") + " --segmenter sim --encoder sim");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_TRUE(std::filesystem::exists(dir / "map" / "segments.fasegs"));
  std::ifstream in(dir / "map" / "map.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_GT(j["segments"].get<int>(), 5);
  for (const char* stage : {"render_ids", "segment", "track", "encode", "fuse", "integrate"})
    EXPECT_TRUE(j["timing_ms"].contains(stage)) << stage;
  const auto q = runFa("query -q " + quoted(dir / "map") + " \"wall\" --top 3 --json");
  ASSERT_EQ(q.exit_code, 0) << q.err;
  const auto jq = nlohmann::json::parse(q.out);
  ASSERT_EQ(jq["top"].size(), 3u);
  EXPECT_GE(jq["top"][0]["score"].get<double>(), jq["top"][1]["score"].get<double>());
  const auto e = runFa("eval -q " + quoted(dir / "map") + " --gt " + quoted(dir / "scene") + " --json " + quoted(dir / "eval.json"));
  ASSERT_EQ(e.exit_code, 0) << e.err;
  std::ifstream ein(dir / "eval.json");
  const auto je = nlohmann::json::parse(ein);
  for (const char* k : {"mAcc", "fmIoU", "mIoU", "acc", "protocol", "per_class"}) EXPECT_TRUE(je.contains(k)) << k;
  EXPECT_EQ(je["protocol"], "findanything");
  EXPECT_GT(je["fmIoU"].get<double>(), 20.0);  // simulated features: far better than chance
  const auto e2 = runFa("eval -q " + quoted(dir / "map") + " --gt " + quoted(dir / "scene") + " --protocol rayfronts");
  ASSERT_EQ(e2.exit_code, 0) << e2.err;
  // A geometry-only map cannot be queried: a clear error, exit 2.
  ASSERT_EQ(runFa("map -q " + quoted(dir / "scene") + " --out " + quoted(dir / "geo") + " --no-segments").exit_code, 0);
  const auto bad = runFa("query -q " + quoted(dir / "geo") + " \"chair\"");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("no features"), std::string::npos) << bad.err;
}

// report.json carries every key the demo promises.
TEST(SemanticPipeline, DemoReportHasEveryKey) {
  TempDir dir("fademo");
  auto cfg = sim::test::smallScene(128, 96, 24, 50);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  map::MapConfig mc;
  DemoOptions opts;
  opts.every = 1;
  opts.top = 3;
  const auto j = runSemanticDemo(dir / "scene", dir / "out", mc, SemanticConfig{}, opts);
  EXPECT_TRUE(j["semantic"].contains("mAcc"));
  EXPECT_TRUE(j["semantic"].contains("fmIoU"));
  for (const char* a : {"no_fusion", "no_oversegmentation", "dense_baseline"}) {
    EXPECT_TRUE(j["ablations"][a].contains("mAcc")) << a;
    EXPECT_TRUE(j["ablations"][a].contains("fmIoU")) << a;
  }
  for (const char* s : {"render_ids", "track", "fuse", "integrate"}) EXPECT_TRUE(j["timing_ms"][s].contains("median")) << s;
  for (const char* m : {"map_bytes", "segment_table_bytes", "dense_baseline_bytes", "peak_rss_bytes"})
    EXPECT_GT(j["memory"][m].get<double>(), 0) << m;
  ASSERT_EQ(j["queries"].size(), 4u);
  for (const auto& q : j["queries"]) {
    EXPECT_TRUE(q.contains("text"));
    ASSERT_FALSE(q["top"].empty());
    for (const char* k : {"score", "gt_class", "gt_room"}) EXPECT_TRUE(q["top"][0].contains(k)) << k;
  }
  for (const char* f : {"report.json", "report.md", "query_kitchen.png", "query_kitchen.ply", "map/segments.fasegs"})
    EXPECT_TRUE(std::filesystem::exists(dir / "out" / f)) << f;
}

}  // namespace
}  // namespace fa::pipeline
