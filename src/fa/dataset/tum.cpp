#include "fa/dataset/tum.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>
#include <stdexcept>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "fa/core/error.hpp"
#include "fa/dataset/reader_util.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

namespace {

struct StampedFile {
  double timestamp = 0;
  fs::path path;
};

// rgb.txt / depth.txt: "timestamp relative/path" per line.
std::vector<StampedFile> readFileList(const fs::path& list, const fs::path& root) {
  std::vector<StampedFile> out;
  for (const auto& line : detail::readDataLines(list)) {
    std::istringstream tokens(line.text);
    std::string stamp, path;
    tokens >> stamp >> path;
    if (path.empty()) throw InputError(list, fmt::format("line {}: expected \"timestamp path\"", line.number));
    const auto t = detail::parseNumbers(stamp, list, line.number);
    if (!std::isfinite(t[0])) throw InputError(list, fmt::format("line {}: non-finite timestamp", line.number));
    out.push_back({t[0], root / path});
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const StampedFile& a, const StampedFile& b) { return a.timestamp < b.timestamp; });
  return out;
}

// The first TUM*.yaml of the folder (by name), or an empty path.
fs::path findTumYaml(const fs::path& root) {
  std::vector<fs::path> found;
  for (const auto& entry : fs::directory_iterator(root)) {
    const std::string name = entry.path().filename().string();
    if (entry.is_regular_file() && name.starts_with("TUM") && entry.path().extension() == ".yaml")
      found.push_back(entry.path());
  }
  std::sort(found.begin(), found.end());
  return found.empty() ? fs::path() : found.front();
}

// OpenCV-style "Key: value" lines; returns every numeric value by key.
std::map<std::string, double> readYamlNumbers(const fs::path& file) {
  std::map<std::string, double> out;
  for (const auto& line : detail::readDataLines(file)) {
    const auto colon = line.text.find(':');
    if (colon == std::string::npos || line.text.starts_with('%')) continue;
    std::string key = line.text.substr(0, colon), value = line.text.substr(colon + 1);
    key.erase(key.find_last_not_of(" \t") + 1);
    double v = 0;
    try {
      const auto numbers = detail::parseNumbers(value, file, line.number);
      if (numbers.size() != 1) continue;  // not a scalar number (lists, strings): not ours
      v = numbers[0];
    } catch (const InputError&) {
      continue;
    }
    out[key] = v;
  }
  return out;
}

}  // namespace

std::optional<std::size_t> nearestTime(const std::vector<double>& sorted_times, double t, double max_dt) {
  if (sorted_times.empty()) return std::nullopt;
  const auto it = std::lower_bound(sorted_times.begin(), sorted_times.end(), t);
  std::size_t best = std::size_t(it - sorted_times.begin());
  if (best == sorted_times.size() || (best > 0 && t - sorted_times[best - 1] < sorted_times[best] - t)) --best;
  if (std::abs(sorted_times[best] - t) > max_dt) return std::nullopt;
  return best;
}

std::optional<Transform> interpolatePose(const std::vector<StampedPose>& sorted, double t, double max_dt) {
  if (sorted.empty()) return std::nullopt;
  const auto after = std::lower_bound(sorted.begin(), sorted.end(), t,
                                      [](const StampedPose& p, double time) { return p.timestamp < time; });
  if (after != sorted.end() && after->timestamp == t) return after->T_WC;
  if (after != sorted.end() && after != sorted.begin()) {
    const StampedPose& a = *(after - 1);
    const StampedPose& b = *after;
    if (t - a.timestamp <= max_dt && b.timestamp - t <= max_dt) {
      const double alpha = (t - a.timestamp) / (b.timestamp - a.timestamp);
      const Quat qa(Mat3(a.T_WC.linear())), qb(Mat3(b.T_WC.linear()));
      const Vec3 t_W = (1 - alpha) * a.T_WC.translation() + alpha * b.T_WC.translation();
      return makeTransform(qa.slerp(alpha, qb).toRotationMatrix(), t_W);
    }
  }
  const StampedPose* nearest = nullptr;
  if (after != sorted.end()) nearest = &*after;
  if (after != sorted.begin() && (!nearest || t - (after - 1)->timestamp < nearest->timestamp - t))
    nearest = &*(after - 1);
  if (std::abs(nearest->timestamp - t) > max_dt) return std::nullopt;
  return nearest->T_WC;
}

TumDataset::TumDataset(const fs::path& root, const DatasetConfig& cfg) : FileListDataset(root) {
  std::error_code ec;
  if (!fs::is_directory(root, ec)) throw InputError(root, "folder does not exist");
  keyframes_ = !fs::exists(root / "depth.txt", ec);
  if (keyframes_) openKeyframes();
  else openStandard(cfg);
  if (depth_files_.empty()) throw InputError(keyframes_ ? root / "depth" : root / "depth.txt", "no depth images found");

  double file_scale = kTumDepthScale;
  double fx = cfg.tum_fx, fy = cfg.tum_fy, cx = cfg.tum_cx, cy = cfg.tum_cy;
  yaml_file_ = findTumYaml(root);
  if (!yaml_file_.empty()) {
    const auto values = readYamlNumbers(yaml_file_);
    const auto required = [&](const char* key) {
      const auto it = values.find(key);
      if (it == values.end()) throw InputError(yaml_file_, fmt::format("missing numeric key {}", key));
      return it->second;
    };
    fx = required("Camera.fx");
    fy = required("Camera.fy");
    cx = required("Camera.cx");
    cy = required("Camera.cy");
    if (const auto it = values.find("DepthMapFactor"); it != values.end()) {
      if (!(it->second > 0)) throw InputError(yaml_file_, "DepthMapFactor must be positive");
      file_scale = it->second;
    }
  }
  depth_scale_ = detail::effectiveDepthScale(cfg, file_scale);
  const cv::Size size = detail::depthImageSize(depth_files_.front());
  camera_ = {size.width, size.height, fx, fy, cx, cy};
  if (!camera_.valid())
    throw InputError(yaml_file_.empty() ? root : yaml_file_, "invalid intrinsics: " + camera_.toString());
}

void TumDataset::openStandard(const DatasetConfig& cfg) {
  const auto rgb = readFileList(root_ / "rgb.txt", root_);
  const auto depth = readFileList(root_ / "depth.txt", root_);
  std::vector<double> rgb_times(rgb.size());
  for (std::size_t k = 0; k < rgb.size(); ++k) rgb_times[k] = rgb[k].timestamp;

  std::vector<StampedPose> groundtruth;
  const fs::path gt_file = root_ / "groundtruth.txt";
  std::error_code ec;
  if (fs::exists(gt_file, ec)) {
    groundtruth = readTumTrajectory(gt_file);
    std::stable_sort(groundtruth.begin(), groundtruth.end(),
                     [](const StampedPose& a, const StampedPose& b) { return a.timestamp < b.timestamp; });
  }

  for (const auto& d : depth) {
    const auto k = nearestTime(rgb_times, d.timestamp, cfg.tum_max_time_diff);
    if (!k) {
      ++skipped_;
      continue;
    }
    detail::requireFile(d.path);
    detail::requireFile(rgb[*k].path);
    depth_files_.push_back(d.path);
    colour_files_.push_back(rgb[*k].path);
    timestamps_.push_back(d.timestamp);
    poses_.push_back(interpolatePose(groundtruth, d.timestamp, cfg.tum_max_time_diff));
  }
  if (skipped_ > 0)
    spdlog::warn("{}: skipped {} of {} depth images without an rgb image within {} s", root_.string(), skipped_,
                 depth.size(), cfg.tum_max_time_diff);
}

void TumDataset::openKeyframes() {
  const fs::path rgb_dir = root_ / "rgb", depth_dir = root_ / "depth";
  colour_files_ = detail::listByExtension(rgb_dir, {".jpg", ".jpeg", ".png"});
  depth_files_ = detail::listByExtension(depth_dir, {".png"});
  if (colour_files_.size() != depth_files_.size())
    throw InputError(rgb_dir, fmt::format("has {} images but {} has {}: keyframe images must pair up by name order",
                                          colour_files_.size(), depth_dir.string(), depth_files_.size()));
  const fs::path gt_file = root_ / "groundtruth.txt";
  const auto groundtruth = readTumTrajectory(gt_file);
  detail::checkPoseCount(gt_file, groundtruth.size(), depth_files_.size());
  for (std::size_t i = 0; i < depth_files_.size(); ++i) {
    timestamps_.push_back(groundtruth[i].timestamp);
    poses_.push_back(groundtruth[i].T_WC);
  }
}

}  // namespace fa::dataset
