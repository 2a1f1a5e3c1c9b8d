// fa slam DATASET --out traj.txt: the RGB-D visual odometry frontend alone, as a TUM trajectory.
#include <cstdio>
#include <memory>

#include <CLI/CLI.hpp>
#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/core/progress.hpp"
#include "fa/dataset/trajectory_io.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/slam/rgbd_odometry.hpp"

namespace fa::app {
namespace {

struct SlamOptions {
  ConfigOptions cfg;
  std::string dataset, out, json_file;
  std::size_t frames = 0;
};

void runSlam(Settings& s, const SlamOptions& o) {
  resolveConfig(s, o.cfg, dataset::detectFormat(o.dataset));
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  cv::setNumThreads(1);  // the frontend's stated cost is one core's (OpenCV would use them all)
  slam::RgbdOdometry odometry(s.slam, ds->camera());
  const std::size_t n = o.frames ? std::min(o.frames, ds->size()) : ds->size();
  std::vector<dataset::StampedPose> poses;
  std::vector<double> ms;
  std::size_t lost = 0;
  std::vector<std::size_t> lost_frames;
  std::vector<int> matches, inliers;
  RgbdFrame frame;
  Progress bar("slam", n);
  for (std::size_t i = 0; i < n; ++i) {
    ds->load(i, frame);
    slam::OdometryResult r;
    try {
      r = odometry.track(frame.colour, frame.depth);
    } catch (const std::invalid_argument& e) {
      throw InputError(ds->root(), fmt::format("frame {}: {}", i, e.what()));
    }
    ms.push_back(r.ms);
    matches.push_back(r.matches), inliers.push_back(r.inliers);
    if (!r.tracked) ++lost, lost_frames.push_back(i);
    poses.push_back({ds->timestamp(i), r.T_WC});
    if (!o.cfg.quiet) bar.update(i + 1);
  }
  if (!o.cfg.quiet) bar.finish();
  dataset::writeTumTrajectory(o.out, poses);
  const double median_ms = pipeline::median(ms);
  std::printf("%s", fmt::format("tracked {} frames of {} ({}x{}): {} keyframes, {} frames lost{}\n"
                                "  frontend median {:.1f} ms per frame (1 thread)\n  wrote {}\n",
                                n, o.dataset, ds->camera().width, ds->camera().height, odometry.keyframes(), lost,
                                lost ? fmt::format(" (first at frame {})", lost_frames.front()) : "", median_ms, o.out)
                        .c_str());
  if (o.json_file.empty()) return;
  nlohmann::json j;
  j["dataset"] = o.dataset;
  j["frames"] = n;
  j["keyframes"] = odometry.keyframes();
  j["frames_lost"] = lost;
  j["lost_frames"] = lost_frames;
  j["frontend_ms_median"] = median_ms;
  j["frontend_ms"] = ms;
  j["matches"] = matches;
  j["inliers"] = inliers;
  j["trajectory"] = o.out;
  writeFileAtomic(o.json_file, j.dump(2) + "\n");
}

}  // namespace

void registerSlam(CLI::App& app, Settings& s) {
  auto o = std::make_shared<SlamOptions>();
  auto* cmd = app.add_subcommand("slam", "RGB-D visual odometry (ORB, PnP RANSAC, keyframes) alone: writes a TUM trajectory");
  cmd->add_option("dataset", o->dataset, "dataset folder")->required();
  cmd->add_option("--out", o->out, "trajectory file to write (TUM format; W = the first camera)")->required();
  cmd->add_option("--frames", o->frames, "at most this many frames (0 = all)");
  cmd->add_option("--json", o->json_file, "write keyframes, lost frames and the frontend time to this file");
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runSlam(s, *o); });
}

}  // namespace fa::app
