// The per-frame mapper: frame sources, online scheduling with the live SLAM, snapshots read
// from a second thread while mapping (run these under ThreadSanitizer: make check-sanitize),
// per-block meshes, and the printed configuration of a flagged fa map run.
#include <atomic>
#include <cstdlib>
#include <regex>
#include <set>
#include <tuple>
#include <thread>

#include <fstream>

#include <gtest/gtest.h>
#include <tbb/global_control.h>
#include <nlohmann/json.hpp>

#include "fa/dataset/ground_truth.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/dataset/trajectory_io.hpp"
#include "fa/eval/map_eval.hpp"
#include "fa/features/encoders.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/frame_source.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/pipeline/pose_sources.hpp"
#include "fa/pipeline/semantic_mapper.hpp"
#include "fa/query/query.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::pipeline {
namespace {

// Under ThreadSanitizer (make check-tsan sets FA_TBB_SERIAL=1) TBB's worker pool, which is not
// instrumented, would report its own hand-offs as races, and suppressing libtbb would hide
// races inside our parallel loops too. Serial TBB runs every parallel loop on its calling
// thread, so TSan sees exactly our own threads: the mapper, the readers, the networks.
const bool kTbbSerial = [] {
  if (!std::getenv("FA_TBB_SERIAL")) return false;
  static tbb::global_control serial(tbb::global_control::max_allowed_parallelism, 1);
  return true;
}();

using dataset::test::quoted;
using dataset::test::runFa;
using dataset::test::TempDir;

// A dataset as a frame source: every n-th frame, each with the IMU samples since the
// previous delivered one (the skipped frames' included), and the rig the reader states.
TEST(FrameSource, DatasetSourceDeliversEveryNthFrameWithAllImuSamples) {
  TempDir dir("framesource");
  auto cfg = sim::test::smallScene(96, 72, 10, 1);
  cfg.stereo = true;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  const SensorRig rig = ds->rig();
  EXPECT_TRUE(rig.depth && rig.stereo && rig.imu && rig.poses && rig.instances);
  EXPECT_GT(rig.stereo_baseline, 0);
  DatasetSource src(*ds, {0, 3, true}, slam::StereoDepthConfig{});
  EXPECT_EQ(src.size(), 4u);  // frames 0, 3, 6, 9
  SensorFrame f;
  std::vector<std::size_t> seen;
  std::size_t samples = 0;
  double last_t = -1;
  while (src.next(f)) {
    seen.push_back(f.index);
    ASSERT_FALSE(f.right.empty());
    ASSERT_EQ(f.right.size(), f.colour.size());
    for (const auto& m : f.imu) {
      EXPECT_GT(m.timestamp, last_t);
      EXPECT_LE(m.timestamp, f.timestamp);
      last_t = m.timestamp;
    }
    samples += f.imu.size();
    EXPECT_TRUE(f.T_WC.has_value());
  }
  EXPECT_EQ(seen, (std::vector<std::size_t>{0, 3, 6, 9}));
  // Every sample up to the last delivered frame, none lost with the skipped frames.
  std::vector<ImuSample> all;
  ds->imuBetween(-1e300, ds->timestamp(9), all);
  EXPECT_EQ(samples, all.size());
  EXPECT_FALSE(src.next(f));
}

struct OnlineRun {
  std::unique_ptr<MapBuildResult> r;
  std::size_t slam_frames = 0;
  Eigen::Matrix4d S_gt_W = Eigen::Matrix4d::Identity();
  double ate_m = 0;
};

OnlineRun mapOnline(const dataset::Dataset& ds, const std::string& mode) {
  SlamSettings slam_cfg;
  SlamRunner slam(ds.camera(), ds.rig(), slam_cfg, ds.root());
  LiveSlamPoses live(slam);
  MapBuildOptions o;
  o.segmenter = "sim", o.encoder = "sim", o.progress = false;
  o.poses = &live;
  o.submap.min_frames = 8, o.submap.max_keyframes = 3;
  SemanticConfig sem;
  sem.pipeline.mode = mode;
  sem.pipeline.clock = "sim";
  sem.pipeline.network_latency_ms = 150;  // 4.5 frames at 30 fps
  sem.pipeline.snapshot_every = 5;        // readers are served online too
  OnlineRun run;
  run.r = std::make_unique<MapBuildResult>(buildMap(ds, map::MapConfig{}, o, sem));
  run.slam_frames = slam.stats().frames;
  const auto rep = reportSlamTrajectory(slam);
  run.S_gt_W = rep.S_gt_W.value();
  run.ate_m = rep.ate_rmse_m;
  return run;
}

// The robot's mode: live SLAM with networks slower than the camera. Every frame reaches the
// SLAM; the networks' results come back 150 ms (simulated) later and go into the submap their
// frame was selected for; frames in between go in as depth only. On the simulated clock the
// same input gives the same map.
TEST(OnlineMapping, LiveSlamWithSlowNetworksIsDeterministicOnTheSimulatedClock) {
  TempDir dir("online");
  auto cfg = sim::test::smallScene(640, 480, 40, 20);
  cfg.fps = 30;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  const auto a = mapOnline(*ds, "online");
  const MapBuildResult& r = *a.r;
  EXPECT_EQ(a.slam_frames, 40u) << "every frame reaches the SLAM";
  EXPECT_TRUE(r.keyframe_anchored);
  EXPECT_GE(r.submaps.size(), 2u);
  EXPECT_GE(r.frames_semantic, 6u);
  EXPECT_LE(r.frames_semantic, 12u) << "one result per 150 ms at most: 40 frames / 4.5";
  EXPECT_GT(r.frames_depth_only, 0u);
  EXPECT_EQ(r.frames_semantic + r.frames_depth_only, r.frames);
  EXPECT_EQ(r.frames + r.frames_not_integrated + r.skipped_no_pose, 40u);
  std::size_t per_submap = 0;
  for (std::size_t i = 0; i < r.submaps.size(); ++i) per_submap += r.submaps.submap(i).frames;
  EXPECT_EQ(per_submap, r.frames);
  EXPECT_GT(r.submaps.segmentCount(), 0u);
  EXPECT_GE(r.snapshots, 8u);
  // Deterministic: the same run again gives the same map.
  const auto b = mapOnline(*ds, "online");
  EXPECT_EQ(b.r->frames_semantic, r.frames_semantic);
  EXPECT_EQ(b.r->frames_depth_only, r.frames_depth_only);
  EXPECT_EQ(b.r->submaps.blockCount(), r.submaps.blockCount());
  EXPECT_EQ(b.r->submaps.segmentCount(), r.submaps.segmentCount());
  EXPECT_EQ(b.r->submaps.mapBytes(), r.submaps.mapBytes());
  // And the map is the scene: scored against the ground truth after the SLAM's alignment,
  // not far below the sequential run's.
  const auto seq = mapOnline(*ds, "sequential");
  EXPECT_EQ(seq.r->frames_semantic, seq.r->frames);
  const auto tables = dataset::openGroundTruth(*ds);
  const auto gt = eval::datasetGroundTruth(dir / "scene", 0.05);
  auto text = features::makeTextEncoder("sim", features::SimEncoderConfig{}, &tables->tables());
  const auto ct = eval::classText(gt, *text, eval::MapEvalOptions{});
  EXPECT_LT(a.ate_m, 0.05);
  const double online = eval::evaluateSubmaps(r.submaps, a.S_gt_W, gt, ct, {}).result.fmIoU;
  const double sequential = eval::evaluateSubmaps(seq.r->submaps, seq.S_gt_W, gt, ct, {}).result.fmIoU;
  std::printf("f-mIoU online %.2f (%zu with segments, %zu depth only), sequential %.2f; ATE %.3f m\n", online, r.frames_semantic,
              r.frames_depth_only, sequential, a.ate_m);
  EXPECT_GT(online, 15.0);
  EXPECT_GT(online, 0.5 * sequential);
}

// Readers in a second thread while a sequence is mapped: every snapshot is complete and
// never changes once published; queries and meshes run on it while integration goes on.
TEST(Snapshots, QueriesAndMeshesFromASecondThreadWhileMapping) {
  TempDir dir("snapshots");
  auto cfg = sim::test::smallScene(160, 120, 30, 5);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  const auto tables = dataset::openGroundTruth(*ds);
  auto text = features::makeTextEncoder("sim", features::SimEncoderConfig{}, &tables->tables());
  const std::vector<float> chair = text->embed("chair");
  MapBuildOptions o;
  o.segmenter = "sim", o.encoder = "sim", o.progress = false;
  SemanticConfig sem;
  sem.pipeline.snapshot_every = 1;
  std::atomic<bool> stop{false};
  std::atomic<int> queries{0}, meshes{0}, failures{0};
  std::thread reader;
  std::shared_ptr<const MapSnapshot> early;
  std::size_t early_blocks = 0, early_vertices = 0;
  std::uint64_t last_version = 0;
  o.on_mapper = [&](SemanticMapper* mapper) {
    if (!mapper) {
      stop = true;
      reader.join();
      return;
    }
    reader = std::thread([&, mapper] {
      while (!stop) {
        const auto snap = mapper->latest();
        if (!snap) continue;
        if (snap->version < last_version) ++failures;
        last_version = snap->version;
        const auto act = query::activations(*snap->submaps, chair);
        (void)query::searchSubmaps(*snap->submaps, act, 3);
        ++queries;
        const auto mesh = snap->submaps->mesh();
        ++meshes;
        for (std::size_t s = 0; s < snap->submaps->size(); ++s)
          (void)map::extractBlockMeshes(snap->submaps->submap(s).map, snap->meshBlocks(s));
        if (!early && snap->frames >= 5 && snap->frames <= 15) {
          early = snap;
          early_blocks = snap->submaps->blockCount();
          early_vertices = mesh.vertices_K.size();
        }
      }
    });
  };
  const auto r = buildMap(*ds, map::MapConfig{}, o, sem);
  EXPECT_EQ(failures.load(), 0);
  EXPECT_GT(queries.load(), 0);
  EXPECT_GT(meshes.load(), 0);
  EXPECT_GE(r.snapshots, 30u);
  ASSERT_TRUE(early) << "the reader saw a snapshot between frames 5 and 15";
  // Published snapshots never change: the early one is as it was, though mapping went on.
  EXPECT_EQ(early->submaps->blockCount(), early_blocks);
  EXPECT_EQ(early->submaps->mesh().vertices_K.size(), early_vertices);
  EXPECT_LT(early_blocks, r.submaps.blockCount());
  // Changes are reported per block, and meshing the whole map block by block gives the mesh.
  const map::OccupancyMap& m = r.submaps.submap(0).map;
  std::vector<Eigen::Vector3i> all;
  m.forEachBlock([&](const map::BlockView& b) { all.push_back(b.coord); });
  std::size_t triangles = 0;
  for (const auto& part : map::extractBlockMeshes(m, all)) triangles += part.triangles.size();
  EXPECT_EQ(triangles, map::extractMesh(m).triangles.size());
  EXPECT_GT(triangles, 0u);
}

// A block's mesh part is re-extracted from the snapshot's changed blocks: a snapshot after
// one more frame reports the blocks that frame changed, and re-meshing just those (and their
// neighbours) over the previous parts gives the new mesh.
TEST(Snapshots, ChangedBlocksCoverEveryMeshChange) {
  TempDir dir("snapblocks");
  auto cfg = sim::test::smallScene(160, 120, 12, 1);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  MapBuildOptions o;
  o.segmenter = "none", o.encoder = "none", o.progress = false;
  SemanticConfig sem;
  sem.pipeline.snapshot_every = 1;
  std::vector<std::shared_ptr<const MapSnapshot>> snaps;
  // Collect every snapshot from the mapping thread itself, through a pose source wrapper.
  struct Collect : PoseSource {
    DatasetPoses inner;
    SemanticMapper** mapper;
    std::vector<std::shared_ptr<const MapSnapshot>>* out;
    FramePlacement place(const SensorFrame& f) override {
      if (*mapper)
        if (auto s = (*mapper)->latest()) out->push_back(s);
      return inner.place(f);
    }
    std::string name() const override { return "collect"; }
  } collect;
  SemanticMapper* current = nullptr;
  collect.mapper = &current, collect.out = &snaps;
  o.poses = &collect;
  o.on_mapper = [&](SemanticMapper* m) { current = m; };
  buildMap(*ds, map::MapConfig{}, o, sem);
  ASSERT_GE(snaps.size(), 10u);
  for (std::size_t k = 1; k < snaps.size(); ++k) {
    const auto& before = snaps[k - 1]->submaps->submap(0).map;
    const auto& after = snaps[k]->submaps->submap(0).map;
    if (snaps[k]->version == snaps[k - 1]->version) continue;
    ASSERT_EQ(snaps[k]->version, snaps[k - 1]->version + 1);
    // Re-mesh only the reported blocks; every other block's part must be unchanged.
    const auto changed = snaps[k]->meshBlocks(0);
    std::set<std::tuple<int, int, int>> changed_set;
    for (const auto& b : changed) changed_set.insert({b.x(), b.y(), b.z()});
    std::vector<Eigen::Vector3i> others;
    after.forEachBlock([&](const map::BlockView& b) {
      if (!changed_set.count({b.coord.x(), b.coord.y(), b.coord.z()})) others.push_back(b.coord);
    });
    const auto parts_before = map::extractBlockMeshes(before, others), parts_after = map::extractBlockMeshes(after, others);
    for (std::size_t i = 0; i < others.size(); ++i)
      ASSERT_EQ(parts_before[i].vertices_K, parts_after[i].vertices_K) << "snapshot " << k << ": an unreported block's mesh changed";
  }
}

// What fa map prints is what runs: flags are --set overrides in command-line order.
TEST(Configuration, FlagsArePrintedAsTheyApplyInCommandLineOrder) {
  TempDir dir("printedcfg");
  sim::writeSyntheticDataset(sim::test::smallScene(96, 72, 3, 1), dir / "scene", false);
  auto fuse = [&](const std::string& args) {
    const auto r = runFa("map " + quoted(dir / "scene") + " --out " + quoted(dir / "m") + " --frames 2 " + args);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    std::smatch m;
    EXPECT_TRUE(std::regex_search(r.err, m, std::regex("\\n  fuse: (\\w+)"))) << r.err;
    std::smatch seg;
    EXPECT_TRUE(std::regex_search(r.err, seg, std::regex("\\n  segmenter: \"(\\w+)\""))) << r.err;
    return m.size() > 1 ? m[1].str() + "/" + (seg.size() > 1 ? seg[1].str() : "") : std::string();
  };
  EXPECT_EQ(fuse("--no-fusion"), "false/sim");
  EXPECT_EQ(fuse("--set fusion.fuse=true --no-fusion"), "false/sim");
  EXPECT_EQ(fuse("--no-fusion --set fusion.fuse=true"), "true/sim");
  EXPECT_EQ(fuse("--segmenter graph --encoder none"), "true/graph");
  EXPECT_EQ(fuse("--no-segments"), "true/none");
}

// Every command that opens a dataset applies its format's preset: fa eval-traj against the
// Replica office0 folder takes the preset's 3 fps timestamps, as fa slam wrote them.
TEST(Configuration, EvalTrajOpensTheDatasetWithItsPreset) {
  const auto office = dataset::test::sharedDataDir() / "replica-office0-sem";
  if (!std::filesystem::exists(office / "traj.txt")) GTEST_SKIP() << "../shared/data/replica-office0-sem is absent";
  TempDir dir("evaltraj");
  // The folder's own poses at 3 fps (the preset's rate), as a TUM file: a perfect estimate.
  const auto T = dataset::readReplicaTrajectory(office / "traj.txt");
  std::vector<dataset::StampedPose> poses;
  for (std::size_t i = 0; i < T.size(); ++i) poses.push_back({double(i) / 3.0, T[i]});
  dataset::writeTumTrajectory(dir / "est.txt", poses);
  const auto r = runFa("eval-traj -q " + quoted(dir / "est.txt") + " " + quoted(office) + " --json " + quoted(dir / "e.json"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(dir / "e.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["matched"].get<std::size_t>(), T.size());
  EXPECT_LT(j["ate_rmse_m"].get<double>(), 1e-6);
}

}  // namespace
}  // namespace fa::pipeline
