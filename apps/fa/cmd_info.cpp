// fa info DATASET [--json] [--format NAME]: describes a dataset folder.
#include <cstdio>
#include <memory>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/dataset/summary.hpp"

namespace fa::app {

namespace {

struct InfoOptions {
  std::string dataset;
  std::string format;
  bool json = false;
  ConfigOptions config;
};

nlohmann::json optionalJson(const std::optional<double>& v) { return v ? nlohmann::json(*v) : nlohmann::json(); }

std::string optionalText(const std::optional<double>& v) { return v ? fmt::format("{:.3f}", *v) : "n/a"; }

void printJson(const std::string& root, const dataset::DatasetSummary& s) {
  nlohmann::json j;
  j["dataset"] = root;
  j["format"] = s.format;
  j["frames"] = s.frames;
  j["width"] = s.camera.width;
  j["height"] = s.camera.height;
  j["intrinsics"] = {{"fx", s.camera.fx}, {"fy", s.camera.fy}, {"cx", s.camera.cx}, {"cy", s.camera.cy}};
  j["depth_min_m"] = optionalJson(s.depth_min_m);
  j["depth_median_m"] = optionalJson(s.depth_median_m);
  j["depth_max_m"] = optionalJson(s.depth_max_m);
  j["depth_frames_sampled"] = s.depth_frames_sampled;
  j["depth_valid_fraction"] = s.depth_pixels ? double(s.depth_valid_pixels) / double(s.depth_pixels) : 0.0;
  j["frames_with_pose"] = s.frames_with_pose;
  j["pose_coverage"] = s.pose_coverage;
  j["duration_s"] = s.duration_s;
  j["path_length_m"] = s.path_length_m;
  j["has_instances"] = s.has_instances;
  std::printf("%s\n", j.dump(2).c_str());
}

void printText(const std::string& root, const dataset::DatasetSummary& s) {
  const double valid_percent = s.depth_pixels ? 100.0 * double(s.depth_valid_pixels) / double(s.depth_pixels) : 0.0;
  std::string out;
  out += fmt::format("dataset:       {}\n", root);
  out += fmt::format("format:        {}\n", s.format);
  out += fmt::format("frames:        {}\n", s.frames);
  out += fmt::format("width:         {} px\n", s.camera.width);
  out += fmt::format("height:        {} px\n", s.camera.height);
  out += fmt::format("intrinsics:    fx {:.3f}  fy {:.3f}  cx {:.3f}  cy {:.3f} px\n", s.camera.fx, s.camera.fy,
                     s.camera.cx, s.camera.cy);
  out += fmt::format("depth range:   {} / {} / {} m (min / median / max; {} sampled frames, {:.1f}% valid pixels)\n",
                     optionalText(s.depth_min_m), optionalText(s.depth_median_m), optionalText(s.depth_max_m),
                     s.depth_frames_sampled, valid_percent);
  out += fmt::format("pose coverage: {:.1f}% ({} of {} frames)\n", 100.0 * s.pose_coverage, s.frames_with_pose,
                     s.frames);
  out += fmt::format("duration:      {:.3f} s\n", s.duration_s);
  out += fmt::format("path length:   {:.3f} m\n", s.path_length_m);
  out += fmt::format("instances:     {}\n", s.has_instances ? "yes" : "no");
  std::fputs(out.c_str(), stdout);
}

void runInfo(Settings& s, const InfoOptions& opts) {
  // The preset is the format's own config/<format>.yaml; --format wins over detection.
  const std::string format = opts.format.empty() ? dataset::detectFormat(opts.dataset) : opts.format;
  resolveConfig(s, opts.config, format);
  printConfig(s, opts.config);
  if (!opts.format.empty()) s.dataset.format = opts.format;
  const auto ds = dataset::openDataset(opts.dataset, s.dataset);
  const auto summary = dataset::summarizeDataset(*ds, s.dataset.info_depth_samples);
  if (opts.json) printJson(opts.dataset, summary);
  else printText(opts.dataset, summary);
}

}  // namespace

void registerInfo(CLI::App& app, Settings& s) {
  auto opts = std::make_shared<InfoOptions>();
  auto* cmd = app.add_subcommand(
      "info", "describe a dataset folder: format, frames, image size, intrinsics, depth range, poses, duration");
  cmd->add_option("dataset", opts->dataset, "dataset folder")->required();
  cmd->add_flag("--json", opts->json, "print a JSON object on stdout instead of text");
  cmd->add_option("--format", opts->format,
                  "force the reader (replica, replica-sem, 7scenes, tum, synthetic) instead of detecting it");
  addConfigOptions(cmd, opts->config);
  cmd->callback([&s, opts] { runInfo(s, *opts); });
}

}  // namespace fa::app
