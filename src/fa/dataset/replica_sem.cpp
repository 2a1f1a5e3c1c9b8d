#include "fa/dataset/replica_sem.hpp"

#include <fstream>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/reader_util.hpp"
#include "fa/dataset/trajectory_io.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

ReplicaSemDataset::ReplicaSemDataset(const fs::path& root, const DatasetConfig& cfg) : FileListDataset(root) {
  if (!(cfg.fps > 0)) throw InputError(root, fmt::format("dataset.fps must be positive, got {}", cfg.fps));
  depth_scale_ = detail::effectiveDepthScale(cfg, kReplicaSemDepthScale);

  const fs::path depth_dir = root / "depth", rgb_dir = root / "rgb", instance_dir = root / "instance";
  for (const auto& f : detail::listNumbered(depth_dir, "", ".png")) {
    const fs::path name = f.path.filename();
    depth_files_.push_back(f.path);
    colour_files_.push_back(rgb_dir / name);
    instance_files_.push_back(instance_dir / name);
    detail::requireFile(colour_files_.back());
    detail::requireFile(instance_files_.back());
  }
  if (depth_files_.empty()) throw InputError(depth_dir, "no depth images (NNNN.png) found");

  const cv::Size size = detail::depthImageSize(depth_files_.front());
  camera_ = {size.width, size.height, cfg.replica_sem_fx, cfg.replica_sem_fy, cfg.replica_sem_cx, cfg.replica_sem_cy};
  if (!camera_.valid()) throw InputError(root, "invalid dataset.replica_sem_* intrinsics: " + camera_.toString());

  const fs::path traj = root / "traj.txt";
  const auto T_WC = readReplicaTrajectory(traj);
  detail::checkPoseCount(traj, T_WC.size(), depth_files_.size());
  poses_.assign(T_WC.begin(), T_WC.begin() + std::ptrdiff_t(depth_files_.size()));

  const fs::path info = root / "info_semantic.json";
  std::error_code ec;
  if (fs::exists(info, ec)) readSemanticInfo(info);
  setUniformTimestamps(cfg.fps);
}

void ReplicaSemDataset::readSemanticInfo(const fs::path& file) {
  nlohmann::json j;
  {
    std::ifstream in(file);
    if (!in) throw InputError(file, "cannot open file for reading");
    try {
      j = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception& e) {
      throw InputError(file, std::string("invalid JSON: ") + e.what());
    }
  }
  try {
    if (!j.contains("classes") || !j["classes"].is_array()) throw InputError(file, "missing array \"classes\"");
    for (const auto& c : j["classes"]) class_names_[c.at("id").get<int>()] = c.at("name").get<std::string>();
    if (!j.contains("id_to_label") || !j["id_to_label"].is_array())
      throw InputError(file, "missing array \"id_to_label\"");
    instance_to_class_ = j["id_to_label"].get<std::vector<int>>();
  } catch (const nlohmann::json::exception& e) {
    throw InputError(file, std::string("unexpected content: ") + e.what());
  }
}

cv::Mat ReplicaSemDataset::loadInstances(std::size_t i) const {
  checkIndex(i);
  return detail::loadLabelIds(instance_files_[i], camera_);
}

std::optional<int> ReplicaSemDataset::classOfInstance(int instance_id) const {
  if (instance_id < 0 || std::size_t(instance_id) >= instance_to_class_.size()) return std::nullopt;
  const int c = instance_to_class_[std::size_t(instance_id)];
  if (c < 0) return std::nullopt;
  return c;
}

std::optional<std::string> ReplicaSemDataset::className(int class_id) const {
  const auto it = class_names_.find(class_id);
  if (it == class_names_.end()) return std::nullopt;
  return it->second;
}

}  // namespace fa::dataset
