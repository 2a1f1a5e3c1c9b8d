#include "fa/dataset/replica.hpp"

#include <fstream>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/reader_util.hpp"
#include "fa/dataset/trajectory_io.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

namespace {

constexpr const char* kCamParams = "cam_params.json";

// cam_params.json in the folder, else one level up (the full Replica download shares one).
fs::path findCamParams(const fs::path& root) {
  fs::path dir = fs::absolute(root).lexically_normal();
  if (!dir.has_filename()) dir = dir.parent_path();  // "scene/" -> "scene"
  const fs::path here = root / kCamParams, up = dir.parent_path() / kCamParams;
  std::error_code ec;
  if (fs::is_regular_file(here, ec)) return here;
  if (fs::is_regular_file(up, ec)) return up;
  throw InputError(here, fmt::format("file does not exist (nor {})", up.string()));
}

double jsonNumber(const nlohmann::json& camera, const char* key, const fs::path& file) {
  if (!camera.contains(key)) throw InputError(file, fmt::format("missing key camera.{}", key));
  if (!camera[key].is_number()) throw InputError(file, fmt::format("camera.{} is not a number", key));
  return camera[key].get<double>();
}

}  // namespace

ReplicaDataset::ReplicaDataset(const fs::path& root, const DatasetConfig& cfg) : ReplicaDataset(root, cfg, "replica") {}

ReplicaDataset::ReplicaDataset(const fs::path& root, const DatasetConfig& cfg, std::string format)
    : FileListDataset(root), format_(std::move(format)) {
  if (!(cfg.fps > 0)) throw InputError(root, fmt::format("dataset.fps must be positive, got {}", cfg.fps));

  cam_params_file_ = findCamParams(root);
  nlohmann::json params;
  {
    std::ifstream in(cam_params_file_);
    if (!in) throw InputError(cam_params_file_, "cannot open file for reading");
    try {
      params = nlohmann::json::parse(in);
    } catch (const nlohmann::json::exception& e) {
      throw InputError(cam_params_file_, std::string("invalid JSON: ") + e.what());
    }
  }
  if (!params.contains("camera") || !params["camera"].is_object())
    throw InputError(cam_params_file_, "missing object \"camera\"");
  const auto& cam = params["camera"];
  camera_.width = int(jsonNumber(cam, "w", cam_params_file_));
  camera_.height = int(jsonNumber(cam, "h", cam_params_file_));
  camera_.fx = jsonNumber(cam, "fx", cam_params_file_);
  camera_.fy = jsonNumber(cam, "fy", cam_params_file_);
  camera_.cx = jsonNumber(cam, "cx", cam_params_file_);
  camera_.cy = jsonNumber(cam, "cy", cam_params_file_);
  if (!camera_.valid()) throw InputError(cam_params_file_, "invalid camera: " + camera_.toString());
  const double file_scale = cam.contains("scale") ? jsonNumber(cam, "scale", cam_params_file_) : kReplicaDepthScale;
  if (!(file_scale > 0)) throw InputError(cam_params_file_, "camera.scale must be positive");
  depth_scale_ = detail::effectiveDepthScale(cfg, file_scale);

  const fs::path results = root / "results";
  for (const auto& f : detail::listNumbered(results, "depth", ".png")) {
    depth_files_.push_back(f.path);
    colour_files_.push_back(results / fmt::format("frame{:06d}.jpg", f.number));
    detail::requireFile(colour_files_.back());
  }
  if (depth_files_.empty()) throw InputError(results, "no depth images (depthNNNNNN.png) found");

  trajectory_file_ = root / "traj.txt";
  const auto T_WC = readReplicaTrajectory(trajectory_file_);
  detail::checkPoseCount(trajectory_file_, T_WC.size(), depth_files_.size());
  poses_.assign(T_WC.begin(), T_WC.begin() + std::ptrdiff_t(depth_files_.size()));

  setUniformTimestamps(cfg.fps);
}

}  // namespace fa::dataset
