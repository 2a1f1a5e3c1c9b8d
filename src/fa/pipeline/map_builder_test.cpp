// fa map / fa mesh end to end on a small synthetic dataset, and their bad-input behaviour.
#include "fa/pipeline/map_builder.hpp"
#include "fa/sim/test_scene.hpp"

#include <chrono>
#include <cstdio>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/dataset/test_util.hpp"
#include "fa/dataset/trajectory_io.hpp"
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

// Online mode against a segmenter slower than the frames (the sim backend's simulated
// latency): the networks take the newest frame whenever they are free, depth goes in at the
// configured rate meanwhile, and every frame's pose is kept.
TEST(Pipeline, OnlineModeIntegratesDepthWhileTheNetworksRun) {
  TempDir dir("online");
  auto cfg = sim::test::smallScene(128, 96, 45, 5);  // 10 Hz
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  MapBuildOptions opts;
  opts.segmenter = "sim", opts.encoder = "sim", opts.progress = false;
  SemanticConfig sem;
  sem.pipeline.mode = "online";
  sem.pipeline.speed = 3;  // 30 frames per second
  sem.pipeline.depth_rate_hz = 3;
  sem.sim_segmenter.latency_ms = 150;
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = buildMap(*ds, map::MapConfig{}, opts, sem);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::size_t n = ds->size();
  std::printf("online: %zu frames in %.2f s: %zu with segments, %zu depth only, %zu not integrated\n", n, wall_s,
              r.frames_semantic, r.frames_depth_only, r.frames_not_integrated);
  EXPECT_EQ(r.poses_T_WC.size(), n);
  EXPECT_EQ(r.frames_semantic + r.frames_depth_only + r.frames_not_integrated, n);
  EXPECT_EQ(r.frames, r.frames_semantic + r.frames_depth_only);
  EXPECT_GE(r.frames_semantic, 2u);
  EXPECT_LE(r.frames_semantic, std::size_t(wall_s * 1000 / 150) + 1);  // at most one per latency
  EXPECT_GE(r.frames_depth_only, 1u);
  EXPECT_LE(double(r.frames_depth_only), wall_s * 3 + 1);
  EXPECT_GT(r.segments().size(), 0u);
  EXPECT_EQ(r.timing_ms.at("inference_latency").size(), r.frames_semantic);
  EXPECT_GE(median(r.timing_ms.at("inference_latency")), 150.0);
  // Sequential mode: every frame through every stage.
  sem.pipeline.mode = "sequential";
  sem.sim_segmenter.latency_ms = 0;
  const auto all = buildMap(*ds, map::MapConfig{}, opts, sem);
  EXPECT_EQ(all.frames_semantic, n);
  EXPECT_EQ(all.frames_depth_only, 0u);
  // Online needs networks to run.
  sem.pipeline.mode = "online";
  opts.segmenter = "gt";
  EXPECT_THROW(buildMap(*ds, map::MapConfig{}, opts, sem), std::invalid_argument);
  sem.pipeline.mode = "fast";
  EXPECT_THROW(buildMap(*ds, map::MapConfig{}, opts, sem), std::invalid_argument);
}

// --poses: a trajectory file with the dataset's own poses gives the same map; slam poses map
// too; a missing file is named.
TEST(FaMap, PosesFromAFileOrTheSlamFrontend) {
  TempDir dir("famap_poses");
  auto cfg = sim::test::smallScene(320, 240, 12, 5);
  cfg.fps = 30;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  std::vector<Transform> poses;
  for (std::size_t i = 0; i < ds->size(); ++i) poses.push_back(*ds->pose(i));
  dataset::writeReplicaTrajectory(dir / "poses.txt", poses);
  auto blocks = [&](const std::string& args) {
    const auto r = runFa("map -q " + quoted(dir / "scene") + " --segmenter none --out " + quoted(dir / "m") + " " + args);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    std::ifstream in(dir / "m" / "map.json");
    const auto j = nlohmann::json::parse(in);
    return std::pair(j["blocks"].get<int>(), j["frames_integrated"].get<int>());
  };
  const auto gt = blocks(""), file = blocks("--poses " + quoted(dir / "poses.txt")), slam = blocks("--poses slam");
  EXPECT_EQ(file, gt);
  EXPECT_EQ(slam.second, 12);  // every frame tracked
  EXPECT_GT(slam.first, gt.first / 2);
  const auto bad = runFa("map -q " + quoted(dir / "scene") + " --out " + quoted(dir / "m2") + " --poses " + quoted(dir / "nope.txt"));
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("nope.txt"), std::string::npos) << bad.err;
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

#include "fa/bench/demo_report.hpp"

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
