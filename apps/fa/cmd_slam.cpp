// fa slam DATASET --out traj.txt: RGB-D SLAM (odometry, keyframe pose graph, loop closure) alone,
// as a TUM trajectory of every frame after the last optimisation.
#include <chrono>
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
#include "fa/dataset/synthetic.hpp"
#include "fa/dataset/trajectory_io.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/slam/rgbd_slam.hpp"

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
  slam::RgbdSlam slam(s.slam, s.loop, ds->camera(), s.ba);
  // Stereo input: depth from the rectified pair instead of the dataset's depth images.
  std::unique_ptr<slam::StereoDepth> stereo;
  const dataset::SyntheticDataset* synthetic = nullptr;
  if (s.slam.input == "stereo") {
    synthetic = dynamic_cast<const dataset::SyntheticDataset*>(ds.get());
    if (!synthetic || !synthetic->hasStereo())
      throw InputError(ds->root(), "slam.input=stereo needs a sequence with right images (fa sim with sim.stereo=true)");
    stereo = std::make_unique<slam::StereoDepth>(s.stereo, ds->camera(), synthetic->stereoBaseline());
  }
  cv::Mat stereo_depth;
  const std::size_t n = o.frames ? std::min(o.frames, ds->size()) : ds->size();
  std::vector<double> frontend_ms, backend_ms, keyframe_backend_ms, optimise_ms, stereo_ms, ba_ms;
  std::size_t lost = 0;
  std::vector<std::size_t> lost_frames;
  std::vector<int> matches, inliers;
  std::vector<double> stamps;
  RgbdFrame frame;
  Progress bar("slam", n);
  for (std::size_t i = 0; i < n; ++i) {
    ds->load(i, frame);
    slam::SlamResult r;
    try {
      if (stereo) {
        const cv::Mat right = synthetic->loadRight(i);
        const auto t0 = std::chrono::steady_clock::now();
        stereo->compute(frame.colour, right, stereo_depth);
        stereo_ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
      }
      r = slam.track(frame.colour, stereo ? stereo_depth : frame.depth);
    } catch (const std::invalid_argument& e) {
      throw InputError(ds->root(), fmt::format("frame {}: {}", i, e.what()));
    }
    frontend_ms.push_back(r.frontend_ms), backend_ms.push_back(r.backend_ms);
    if (r.odometry.keyframe) keyframe_backend_ms.push_back(r.backend_ms);
    if (r.loop_closed) optimise_ms.push_back(r.optimise_ms);
    if (r.odometry.keyframe) ba_ms.push_back(r.ba_ms);
    matches.push_back(r.odometry.matches), inliers.push_back(r.odometry.inliers);
    if (!r.odometry.tracked) ++lost, lost_frames.push_back(i);
    for (const auto& lc : r.loops)
      if (!o.cfg.quiet) bar.note(fmt::format("loop closure: keyframe {} -> {} ({} inliers of {} matches), {} keyframes moved",
                                             lc.from, lc.to, lc.inliers, lc.matches, r.updated.size()));
    stamps.push_back(ds->timestamp(i));
    if (!o.cfg.quiet) bar.update(i + 1);
  }
  if (!o.cfg.quiet) bar.finish();
  const auto T = slam.trajectory();
  std::vector<dataset::StampedPose> poses;
  for (std::size_t i = 0; i < n; ++i) poses.push_back({stamps[i], T[i]});
  dataset::writeTumTrajectory(o.out, poses);
  auto mean = [](const std::vector<double>& v) {
    double sum = 0;
    for (double x : v) sum += x;
    return v.empty() ? 0.0 : sum / double(v.size());
  };
  std::printf("%s", fmt::format("tracked {} frames of {} ({}x{}): {} keyframes, {} loop closures, {} frames lost{}\n"
                                "  per frame (1 thread): frontend median {:.1f} ms; backend mean {:.2f} ms "
                                "(median {:.2f} ms per keyframe){}\n  wrote {}\n",
                                n, o.dataset, ds->camera().width, ds->camera().height, slam.keyframes(), slam.loops().size(), lost,
                                lost ? fmt::format(" (first at frame {})", lost_frames.front()) : "", pipeline::median(frontend_ms),
                                mean(backend_ms), pipeline::median(keyframe_backend_ms),
                                stereo ? fmt::format("; stereo depth median {:.1f} ms", pipeline::median(stereo_ms)) : "", o.out)
                        .c_str());
  if (o.json_file.empty()) return;
  nlohmann::json j;
  j["dataset"] = o.dataset;
  j["frames"] = n;
  j["keyframes"] = slam.keyframes();
  j["frames_lost"] = lost;
  j["lost_frames"] = lost_frames;
  j["loop_closure"] = s.loop.enabled;
  j["input"] = s.slam.input;
  nlohmann::json loops = nlohmann::json::array();
  for (const auto& lc : slam.loops()) loops.push_back({{"from", lc.from}, {"to", lc.to}, {"matches", lc.matches}, {"inliers", lc.inliers}});
  j["loops"] = loops;
  j["frontend_ms_median"] = pipeline::median(frontend_ms);
  j["backend_ms_mean"] = mean(backend_ms);
  j["backend_ms_median_per_keyframe"] = pipeline::median(keyframe_backend_ms);
  j["frontend_ms"] = frontend_ms;
  j["backend_ms"] = backend_ms;
  j["optimise_ms"] = optimise_ms;
  j["bundle_adjustment"] = s.ba.enabled;
  j["ba_ms_median_per_keyframe"] = pipeline::median(ba_ms);
  if (stereo) j["stereo_depth_ms_median"] = pipeline::median(stereo_ms);
  j["matches"] = matches;
  j["inliers"] = inliers;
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
