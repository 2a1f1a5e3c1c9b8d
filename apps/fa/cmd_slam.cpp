// fa slam DATASET --out traj.txt: RGB-D SLAM (odometry, keyframe pose graph, loop closure) alone,
// as a TUM trajectory of every frame after the last optimisation.
#include <cstdio>
#include <algorithm>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/dataset/trajectory_io.hpp"
#include "fa/pipeline/frame_source.hpp"
#include "fa/pipeline/pose_sources.hpp"
#include "fa/pipeline/slam_runner.hpp"

namespace fa::app {
namespace {

struct SlamOptions {
  ConfigOptions cfg;
  std::string dataset, out, json_file;
  std::size_t frames = 0;
};

void runSlam(Settings& s, const SlamOptions& o) {
  resolveConfig(s, o.cfg, dataset::detectFormat(o.dataset));
  printConfig(s, o.cfg);
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  cv::setNumThreads(1);  // the frontend's stated cost is one core's (OpenCV would use them all)
  pipeline::SlamRunner run(ds->camera(), ds->rig(), slamSettings(s), ds->root());
  pipeline::DatasetSource source(*ds, {o.frames, 1, run.needsRight()}, s.stereo);
  pipeline::runSlamPass(source, run, !o.cfg.quiet);
  const auto T = run.slam().trajectory();
  std::vector<dataset::StampedPose> poses;
  for (std::size_t i = 0; i < T.size() && i < run.frames().size(); ++i) poses.push_back({run.frames()[i].timestamp, T[i]});
  dataset::writeTumTrajectory(o.out, poses);
  std::printf("%s", fmt::format("tracked {} ({}x{}, slam.input={}): {}\n  wrote {}\n", o.dataset, ds->camera().width,
                                ds->camera().height, s.slam.input, run.stats().summary(), o.out)
                        .c_str());
  if (o.json_file.empty()) return;
  nlohmann::json j = run.stats().toJson(true);
  j["dataset"] = o.dataset;
  j["loop_closure"] = s.loop.enabled;
  j["bundle_adjustment"] = s.ba.enabled;
  j["input"] = s.slam.input;
  nlohmann::json loops = nlohmann::json::array();
  for (const auto& lc : run.slam().loops())
    loops.push_back({{"from", lc.from}, {"to", lc.to}, {"matches", lc.matches}, {"inliers", lc.inliers}});
  j["loops"] = loops;
  j["trajectory"] = o.out;
  writeFileAtomic(o.json_file, j.dump(2) + "\n");
}

}  // namespace

void registerSlam(CLI::App& app, Settings& s) {
  auto o = std::make_shared<SlamOptions>();
  auto* cmd = app.add_subcommand("slam", "RGB-D SLAM alone (ORB odometry, keyframe pose graph, loop closure): writes a TUM trajectory");
  cmd->add_option("dataset", o->dataset, "dataset folder")->required();
  cmd->add_option("--out", o->out, "trajectory file to write (TUM format; W = the first camera)")->required();
  cmd->add_option("--frames", o->frames, "at most this many frames (0 = all)");
  cmd->add_option("--json", o->json_file, "write keyframes, lost frames and the frontend time to this file");
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runSlam(s, *o); });
}

}  // namespace fa::app
