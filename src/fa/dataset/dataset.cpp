#include "fa/dataset/dataset.hpp"

#include "fa/core/error.hpp"
#include "fa/dataset/euroc.hpp"
#include "fa/dataset/reader_util.hpp"
#include "fa/dataset/replica.hpp"
#include "fa/dataset/replica_sem.hpp"
#include "fa/dataset/seven_scenes.hpp"
#include "fa/dataset/synthetic.hpp"
#include "fa/dataset/tum.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

cv::Mat Dataset::loadInstances(std::size_t) const {
  throw InputError(root_, "this dataset (" + format() + ") has no instance ground truth");
}

SensorRig Dataset::rig() const {
  SensorRig r;
  r.poses = size() > 0 && pose(0).has_value();
  r.instances = hasInstances();
  return r;
}

void Dataset::loadRight(std::size_t, cv::Mat&) const {
  throw InputError(root_, "this dataset (" + format() + ") has no stereo right images");
}

std::string detectFormat(const fs::path& root) {
  std::error_code ec;
  if (!fs::exists(root, ec)) throw InputError(root, "dataset folder does not exist");
  if (!fs::is_directory(root, ec)) throw InputError(root, "is not a folder (expected a dataset folder)");
  const auto dir = [&](const char* name) { return fs::is_directory(root / name, ec); };
  const auto file = [&](const char* name) { return fs::is_regular_file(root / name, ec); };

  if (dir("results")) return file("scene.json") ? "synthetic" : "replica";
  if (dir("depth") && dir("instance")) return "replica-sem";
  if (file("depth.txt") || (dir("rgb") && dir("depth"))) return "tum";
  if (!detail::listNumbered(root, "frame-", ".depth.png").empty()) return "7scenes";
  if (file("mav0/cam0/data.csv") || file("cam0/data.csv")) return "euroc";
  throw InputError(root,
                   "unknown dataset layout; looked for results/ (replica, or synthetic with scene.json), "
                   "depth/ + instance/ (replica-sem), depth.txt or rgb/ + depth/ (tum), "
                   "frame-NNNNNN.depth.png (7scenes), mav0/cam0/data.csv (euroc)");
}

std::unique_ptr<Dataset> openDataset(const fs::path& root, const DatasetConfig& cfg) {
  const std::string format = (cfg.format.empty() || cfg.format == "auto") ? detectFormat(root) : cfg.format;
  if (format == "replica") return std::make_unique<ReplicaDataset>(root, cfg);
  if (format == "replica-sem") return std::make_unique<ReplicaSemDataset>(root, cfg);
  if (format == "7scenes") return std::make_unique<SevenScenesDataset>(root, cfg);
  if (format == "tum") return std::make_unique<TumDataset>(root, cfg);
  if (format == "synthetic") return openSyntheticDataset(root, cfg);
  if (format == "euroc") return openEurocDataset(root, cfg);
  throw InputError(root, "unknown dataset format '" + format +
                             "' (dataset.format); known: auto, replica, replica-sem, 7scenes, tum, synthetic, euroc");
}

}  // namespace fa::dataset
