// The synthetic reader reads back exactly what fa sim wrote.
#include "fa/dataset/synthetic.hpp"
#include "fa/sim/test_scene.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/sim/building.hpp"
#include "fa/sim/renderer.hpp"
#include "fa/sim/trajectory.hpp"
#include "fa/sim/writer.hpp"

namespace fa::dataset {
namespace {

using test::TempDir;

sim::SimConfig smallSim() {
  auto cfg = sim::test::smallScene(128, 96, 6, 10);
  cfg.depth_noise = "none";
  return cfg;
}

TEST(Synthetic, ReadsBackWhatTheSimulatorWrote) {
  TempDir dir("synthetic");
  const auto cfg = smallSim();
  const auto summary = sim::writeSyntheticDataset(cfg, dir.path(), false);
  EXPECT_EQ(detectFormat(dir.path()), "synthetic");
  const auto ds = openDataset(dir.path());
  ASSERT_EQ(ds->format(), "synthetic");
  ASSERT_EQ(ds->size(), 6u);
  EXPECT_EQ(ds->camera().width, 128);
  EXPECT_NEAR(ds->camera().fx, summary.camera.fx, 1e-9);
  EXPECT_TRUE(ds->hasInstances());

  // Poses and timestamps are those of the trajectory.
  const sim::Scene scene = sim::generateBuilding(cfg);
  const sim::Trajectory traj(scene.path_xy, cfg);
  for (std::size_t i = 0; i < ds->size(); ++i) {
    EXPECT_NEAR(ds->timestamp(i), i / cfg.fps, 1e-9);
    const Transform T = *ds->pose(i), T_ref = traj.T_WC(i / cfg.fps);
    EXPECT_LT((T.translation() - T_ref.translation()).norm(), 1e-9);
  }
  // Depth and labels match a fresh render (depth quantised to 1 / 6553.5 m).
  sim::Renderer renderer(scene, 1);
  sim::RenderBuffers ref;
  renderer.render(ds->camera(), traj.T_WC(3 / cfg.fps), ref);
  const auto frame = ds->load(3);
  cv::Mat ref_depth;
  ref.depth.copyTo(ref_depth);
  ref_depth.setTo(0, ref_depth > cfg.depth_max);
  ref_depth.setTo(0, ref_depth < cfg.depth_min);
  double max_err = 0;
  for (int v = 0; v < ref_depth.rows; ++v)
    for (int u = 0; u < ref_depth.cols; ++u)
      max_err = std::max(max_err, double(std::abs(frame.depth.at<float>(v, u) - ref_depth.at<float>(v, u))));
  EXPECT_LT(max_err, 1.0 / 6553.5);
  cv::Mat ref_inst;
  ref.instance.convertTo(ref_inst, CV_32S);
  EXPECT_EQ(cv::countNonZero(ds->loadInstances(3) != ref_inst), 0);
  // Consecutive frames agree through the poses.
  const auto next = ds->load(4);
  const auto rp = test::reprojectDepth(ds->camera(), frame.depth, *frame.T_WC, next.depth, *next.T_WC);
  EXPECT_LT(rp.median_error_m, 0.01);  // nearest-pixel lookup at 128x96 dominates
  EXPECT_GT(rp.overlap, 0.5);
  // IMU samples between frames, at the configured rate.
  EXPECT_NEAR(double(next.imu.size()), cfg.imu_rate / cfg.fps, 1.0);
  for (const auto& s : next.imu) EXPECT_TRUE(s.timestamp > frame.timestamp && s.timestamp <= next.timestamp + 1e-9);
  // Tables and stereo.
  const auto& syn = dynamic_cast<const SyntheticDataset&>(*ds);
  EXPECT_EQ(syn.classNames().size(), scene.class_names.size());
  EXPECT_EQ(syn.instanceClasses().size(), scene.instances.size());
  EXPECT_TRUE(syn.hasStereo());
  cv::Mat right;
  syn.loadRight(0, right);
  EXPECT_EQ(right.size(), frame.colour.size());
  EXPECT_NEAR((syn.T_SC().matrix() - sim::Trajectory::T_SC().matrix()).norm(), 0, 1e-12);
}

TEST(Synthetic, FaInfoOnAGeneratedScene) {
  TempDir dir("synthetic_info");
  const auto r = test::runFa("sim -q --out " + test::quoted(dir.path()) +
                             " --frames 5 --width 96 --height 72 --set sim.gt_points_per_m2=5");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("instances"), std::string::npos);
  const auto info = test::runFa("info -q --json " + test::quoted(dir.path()));
  ASSERT_EQ(info.exit_code, 0) << info.err;
  const auto j = nlohmann::json::parse(info.out);
  EXPECT_EQ(j["format"], "synthetic");
  EXPECT_EQ(j["frames"], 5);
  EXPECT_EQ(j["width"], 96);
  EXPECT_EQ(j["height"], 72);
  EXPECT_EQ(j["has_instances"], true);
}

TEST(Synthetic, MissingSceneTablesAreNamed) {
  TempDir dir("synthetic_bad");
  auto cfg = smallSim();
  cfg.frames = 2;
  sim::writeSyntheticDataset(cfg, dir.path(), false);
  test::writeText(dir / "timestamps.txt", "0 0.0\n");
  try {
    openDataset(dir.path());
    FAIL() << "short timestamps.txt accepted";
  } catch (const fa::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("timestamps.txt"), std::string::npos);
  }
  test::writeText(dir / "scene.json", "{ not json");
  try {
    openDataset(dir.path());
    FAIL() << "broken scene.json accepted";
  } catch (const fa::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("scene.json"), std::string::npos);
  }
}

}  // namespace
}  // namespace fa::dataset
