// fa bench integrate's driver on a tiny synthetic dataset: every field is filled and the JSON
// record has every key. No timing assertions (shared machines).
#include "fa/bench/integration_bench.hpp"

#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/sim/writer.hpp"

namespace fa::eval {
namespace {

namespace fs = std::filesystem;

constexpr int kWidth = 96, kHeight = 72, kFrames = 4;

/// A fresh folder under the system temp folder, removed on destruction.
class ScratchDir {
 public:
  ScratchDir() {
    std::random_device rd;
    path_ = fs::temp_directory_path() / fmt::format("fa_bench_{}_{:08x}", ::getpid(), rd());
    fs::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

/// The tiny synthetic dataset, written once for every test of this file.
const fs::path& tinyDataset() {
  static ScratchDir dir;
  static const bool written = [] {
    sim::SimConfig cfg;
    cfg.width = kWidth;
    cfg.height = kHeight;
    cfg.frames = kFrames;
    cfg.stereo = false;
    cfg.gt_points_per_m2 = 1;
    sim::writeSyntheticDataset(cfg, dir.path(), false);
    return true;
  }();
  (void)written;
  return dir.path();
}

IntegrationBenchResult runOn(BenchPeer peer) {
  const auto ds = dataset::openDataset(tinyDataset());
  IntegrationBenchOptions opts;
  opts.peer = peer;
  opts.progress = false;
  return runIntegrationBench(*ds, map::MapConfig{}, opts);
}

void expectPositive(double v, const char* what) {
  EXPECT_TRUE(std::isfinite(v)) << what;
  EXPECT_GT(v, 0) << what;
}

void expectMethod(const MethodTimes& m) {
  EXPECT_EQ(m.frame_ms.size(), std::size_t(kFrames)) << m.name;
  for (double t : m.frame_ms) EXPECT_TRUE(std::isfinite(t) && t >= 0) << m.name;
  expectPositive(m.median_ms, m.name.c_str());
  expectPositive(m.mean_ms, m.name.c_str());
  EXPECT_LE(m.min_ms, m.median_ms) << m.name;
  EXPECT_LE(m.median_ms, m.max_ms) << m.name;
  EXPECT_GT(m.bytes, 0u) << m.name;
}

nlohmann::json writeAndRead(const IntegrationBenchResult& r) {
  ScratchDir out;
  const fs::path file = out.path() / "bench.json";
  writeJson(r, file);
  std::ifstream in(file);
  return nlohmann::json::parse(in);
}

const char* const kKeys[] = {"fa_ms_median", "octomap_ms_median", "octomap_discrete_ms_median", "speed_ratio",
                             "speed_ratio_discrete", "fa_bytes", "octomap_bytes", "octomap_discrete_bytes",
                             "frames", "width", "height", "voxel_size_m", "far_plane_m", "threads",
                             "fa_stage_ms_median", "dataset", "build_type"};
const char* const kStages[] = {"pyramid", "carve", "update", "propagate"};
const char* const kPeerKeys[] = {"octomap_ms_median", "octomap_discrete_ms_median", "speed_ratio",
                                 "speed_ratio_discrete", "octomap_bytes", "octomap_discrete_bytes"};

void expectCommonFields(const IntegrationBenchResult& r) {
  EXPECT_EQ(r.frames, std::size_t(kFrames));
  EXPECT_EQ(r.width, kWidth);
  EXPECT_EQ(r.height, kHeight);
  EXPECT_EQ(r.voxel_size_m, map::MapConfig{}.voxel_size);
  EXPECT_EQ(r.far_plane_m, map::MapConfig{}.far_plane);
  EXPECT_GT(r.threads, 0);
  EXPECT_TRUE(r.segment_ids) << "the synthetic dataset has instance images";
  EXPECT_FALSE(r.build_type.empty());
  expectMethod(r.fa);
  EXPECT_GT(r.fa_blocks, 0u);
  for (double t : {r.fa_stages.pyramid_ms, r.fa_stages.carve_ms, r.fa_stages.update_ms, r.fa_stages.propagate_ms})
    EXPECT_TRUE(std::isfinite(t) && t >= 0);
}

void expectCommonJson(const nlohmann::json& j) {
  for (const char* key : kKeys) EXPECT_TRUE(j.contains(key)) << key;
  for (const char* stage : kStages) {
    ASSERT_TRUE(j["fa_stage_ms_median"].contains(stage)) << stage;
    EXPECT_TRUE(j["fa_stage_ms_median"][stage].is_number()) << stage;
  }
  EXPECT_EQ(j["frames"], kFrames);
  EXPECT_EQ(j["width"], kWidth);
  EXPECT_EQ(j["height"], kHeight);
  EXPECT_GT(j["fa_ms_median"].get<double>(), 0);
  EXPECT_GT(j["fa_bytes"].get<double>(), 0);
  EXPECT_TRUE(j["dataset"].is_string());
  EXPECT_TRUE(j["build_type"].is_string());
}

TEST(IntegrationBench, AgainstOctomapFillsEveryField) {
  const auto r = runOn(BenchPeer::Octomap);
  expectCommonFields(r);
  ASSERT_TRUE(r.octomap && r.octomap_discrete);
  expectMethod(*r.octomap);
  expectMethod(*r.octomap_discrete);
  expectPositive(r.cloud_points_median, "cloud points");
  ASSERT_TRUE(r.speedRatio() && r.speedRatioDiscrete());
  expectPositive(*r.speedRatio(), "speed ratio");
  expectPositive(*r.speedRatioDiscrete(), "speed ratio discrete");

  const auto j = writeAndRead(r);
  expectCommonJson(j);
  for (const char* key : kPeerKeys) {
    ASSERT_TRUE(j[key].is_number()) << key;
    EXPECT_TRUE(std::isfinite(j[key].get<double>())) << key;
    EXPECT_GT(j[key].get<double>(), 0) << key;
  }
  EXPECT_FALSE(formatTable(r).empty());
}

TEST(IntegrationBench, OursOnlyLeavesThePeerFieldsNull) {
  const auto r = runOn(BenchPeer::None);
  expectCommonFields(r);
  EXPECT_FALSE(r.octomap || r.octomap_discrete || r.speedRatio());
  const auto j = writeAndRead(r);
  expectCommonJson(j);
  for (const char* key : kPeerKeys) EXPECT_TRUE(j[key].is_null()) << key;
  EXPECT_FALSE(formatTable(r).empty());
}

TEST(IntegrationBench, ParsesPeerNames) {
  EXPECT_EQ(parseBenchPeer("octomap"), BenchPeer::Octomap);
  EXPECT_EQ(parseBenchPeer("none"), BenchPeer::None);
  EXPECT_THROW(parseBenchPeer("voxblox"), std::invalid_argument);
}

}  // namespace
}  // namespace fa::eval
