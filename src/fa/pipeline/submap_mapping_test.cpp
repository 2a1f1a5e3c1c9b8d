// Mapping into submaps: buildMap with a pose source (keyframes, published keyframe poses) and
// fa map --poses slam end to end (live SLAM, submaps saved as a set, queried, evaluated,
// meshed again).
#include <cmath>
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/dataset/ground_truth.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/eval/map_eval.hpp"
#include "fa/features/encoders.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::pipeline {
namespace {

using dataset::test::quoted;
using dataset::test::runFa;
using dataset::test::TempDir;

// Ground-truth poses through a pose source, a keyframe every 4 frames anchored at its first
// frame's pose: the submaps hold the same scene as the monolithic map (equal scores). At the
// last frame the source publishes every keyframe moved by dT (the whole world shifted, as a
// loop closure may shift it): every submap moves with its keyframe, and the map evaluated
// with S_gt_W = dT^-1 scores exactly as before the shift.
TEST(SubmapMapping, PoseSourceAnchorsSubmapsAndMovesThem) {
  TempDir dir("submapmap");
  auto cfg = sim::test::smallScene(160, 120, 40, 50);
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto ds = dataset::openDataset(dir / "scene");
  const auto tables = dataset::openGroundTruth(*ds);
  MapBuildOptions mono;
  mono.segmenter = "sim", mono.encoder = "sim", mono.progress = false;
  const auto m = buildMap(*ds, map::MapConfig{}, mono);
  ASSERT_EQ(m.submaps.size(), 1u);
  EXPECT_FALSE(m.keyframe_anchored);

  Mat3 R;
  R << 0, -1, 0, 1, 0, 0, 0, 0, 1;
  const Transform dT = makeTransform(R, Vec3(2.0, -1.0, 0.5));
  std::map<std::uint64_t, Transform> keyframes;
  MapBuildOptions sub = mono;
  sub.submap.min_frames = 6;
  sub.submap.max_keyframes = 2;
  struct EveryFourth : PoseSource {
    std::map<std::uint64_t, Transform>* keyframes;
    Transform dT;
    std::size_t last;
    FramePlacement place(const SensorFrame& f) override {
      const std::size_t i = f.index;
      FramePlacement p;
      p.T_WC = f.T_WC;
      p.keyframe_id = i / 4;
      if (i % 4 == 0) (*keyframes)[p.keyframe_id] = *f.T_WC;
      p.T_WK = (*keyframes)[p.keyframe_id];
      if (i == last) {
        for (const auto& [id, T_WK] : *keyframes) p.updated[id] = dT * T_WK;
        p.T_WC = dT * *f.T_WC;
        p.T_WK = dT * p.T_WK;
      }
      return p;
    }
    bool keyframeAnchored() const override { return true; }
    std::string name() const override { return "test"; }
  } source;
  source.keyframes = &keyframes, source.dT = dT, source.last = ds->size() - 1;
  sub.poses = &source;
  const auto s = buildMap(*ds, map::MapConfig{}, sub);
  EXPECT_TRUE(s.keyframe_anchored);
  ASSERT_GE(s.submaps.size(), 3u);
  EXPECT_EQ(s.pose_updates, 1u);
  EXPECT_EQ(s.frames, m.frames);
  for (std::size_t i = 0; i < s.submaps.size(); ++i) {
    const auto& sm = s.submaps.submap(i);
    EXPECT_TRUE(sm.T_WK.isApprox(dT * keyframes.at(sm.keyframe_id), 1e-12)) << "submap " << i << " moved with its keyframe";
    EXPECT_GT(sm.segments.size(), 0u);
  }
  EXPECT_THROW((void)s.map(), std::logic_error) << "a map of submaps has no single map";

  const auto gt = eval::datasetGroundTruth(dir / "scene", 0.05);
  auto text = features::makeTextEncoder("sim", features::SimEncoderConfig{}, &tables->tables());
  const auto ct = eval::classText(gt, *text, eval::MapEvalOptions{});
  const auto e_mono = eval::evaluateSegmentMap(m.map(), m.segments(), gt, ct, {});
  const auto e_sub = eval::evaluateSubmaps(s.submaps, dT.inverse().matrix(), gt, ct, {});
  const auto e_unaligned = eval::evaluateSubmaps(s.submaps, Eigen::Matrix4d::Identity(), gt, ct, {});
  std::printf("f-mIoU: monolithic %.2f, submaps %.2f (%zu), submaps not aligned %.2f\n", e_mono.result.fmIoU, e_sub.result.fmIoU,
              s.submaps.size(), e_unaligned.result.fmIoU);
  EXPECT_GT(e_mono.result.fmIoU, 20.0);
  EXPECT_NEAR(e_sub.result.fmIoU, e_mono.result.fmIoU, 10.0);
  EXPECT_LT(e_unaligned.result.fmIoU, 0.5 * e_sub.result.fmIoU) << "the shift is undone by S_gt_W only";
  // The monolithic map through the submap evaluation is the single-map evaluation.
  const auto e_mono2 = eval::evaluateSubmaps(m.submaps, Eigen::Matrix4d::Identity(), gt, ct, {});
  EXPECT_EQ(e_mono2.result.fmIoU, e_mono.result.fmIoU);
  EXPECT_EQ(e_mono2.predicted, e_mono.predicted);

  sub.dense_baseline = true;
  EXPECT_THROW(buildMap(*ds, map::MapConfig{}, sub), std::invalid_argument);
}

// fa map --poses slam: the live SLAM (640x480, 30 fps, 36 frames) feeds submaps; the folder
// holds the set of submaps, the final trajectory and the alignment to the ground truth, and
// fa query, fa eval and fa mesh read it.
TEST(SubmapMapping, FaMapWithLiveSlamWritesAQueryableSetOfSubmaps) {
  TempDir dir("slammap");
  auto cfg = sim::test::smallScene(640, 480, 36, 50);
  cfg.fps = 30;
  sim::writeSyntheticDataset(cfg, dir / "scene", false);
  const auto r = runFa("map -q " + quoted(dir / "scene") + " --out " + quoted(dir / "map") +
                       " --poses slam --set submap.min_frames=8 --set submap.max_keyframes=3");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"submaps.json", "submaps/g1_000.famap", "submaps/g1_000.fasegs", "trajectory.txt", "mesh.ply", "render.png"})
    EXPECT_TRUE(std::filesystem::exists(dir / "map" / f)) << f;
  std::ifstream in(dir / "map" / "map.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["layout"], "submaps");
  EXPECT_GE(j["submaps"].get<int>(), 2);
  EXPECT_TRUE(j.contains("S_gt_W"));
  EXPECT_LT(j["slam"]["ate_rmse_m"].get<double>(), 0.05);
  EXPECT_TRUE(j["slam"].contains("frontend_ms_median") && j["slam"].contains("backend_ms_mean"));
  const auto q = runFa("query -q " + quoted(dir / "map") + " \"wall\" --top 3 --json");
  ASSERT_EQ(q.exit_code, 0) << q.err;
  const auto jq = nlohmann::json::parse(q.out);
  ASSERT_EQ(jq["top"].size(), 3u);
  EXPECT_TRUE(jq["top"][0].contains("submap") && jq["top"][0].contains("merged"));
  const auto e = runFa("eval -q " + quoted(dir / "map") + " --gt " + quoted(dir / "scene") + " --json " + quoted(dir / "eval.json"));
  ASSERT_EQ(e.exit_code, 0) << e.err;
  std::ifstream ein(dir / "eval.json");
  EXPECT_GT(nlohmann::json::parse(ein)["fmIoU"].get<double>(), 20.0);
  const auto mesh = runFa("mesh " + quoted(dir / "map") + " --out " + quoted(dir / "again.ply"));
  ASSERT_EQ(mesh.exit_code, 0) << mesh.err;
  EXPECT_EQ(std::filesystem::file_size(dir / "again.ply"), std::filesystem::file_size(dir / "map" / "mesh.ply"));
  // A damaged set is refused by name, with a non-zero exit.
  std::filesystem::remove(dir / "map" / "submaps" / "g1_000.fasegs");
  const auto bad = runFa("query -q " + quoted(dir / "map") + " \"wall\"");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("g1_000.fasegs"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace fa::pipeline
