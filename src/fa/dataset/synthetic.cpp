#include "fa/dataset/synthetic.hpp"

#include <algorithm>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/dataset/reader_util.hpp"

namespace fa::dataset {
namespace fs = std::filesystem;

namespace {

nlohmann::json readJson(const fs::path& file) {
  detail::requireFile(file);
  std::ifstream in(file);
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(file, std::string("invalid JSON: ") + e.what());
  }
}

}  // namespace

SyntheticDataset::SyntheticDataset(const fs::path& root, const DatasetConfig& cfg)
    : ReplicaDataset(root, cfg, "synthetic") {
  const fs::path scene_file = root / "scene.json";
  const auto j = readJson(scene_file);
  try {
    for (const auto& c : j.at("classes")) class_names_.push_back(c.at("name").get<std::string>());
    instance_class_.assign(1, 0);
    instance_room_.assign(1, 0);
    for (const auto& in : j.at("instances")) {
      const auto id = in.at("id").get<std::size_t>();
      if (id >= instance_class_.size()) instance_class_.resize(id + 1, 0), instance_room_.resize(id + 1, 0);
      instance_class_[id] = in.at("class_id").get<int>();
      instance_room_[id] = in.value("room", 0);
    }
    auto classId = [&](const std::string& name) {
      const auto it = std::find(class_names_.begin(), class_names_.end(), name);
      return it == class_names_.end() ? 0 : int(it - class_names_.begin());
    };
    for (const auto& p : j.at("parts")) {
      const auto id = p.at("id").get<std::size_t>();
      if (id >= part_names_.size()) part_names_.resize(id + 1), part_class_.resize(id + 1, 0);
      part_names_[id] = p.at("name").get<std::string>();
      part_class_[id] = classId(p.at("class").get<std::string>());
    }
    room_names_.assign(1, "");
    room_types_.assign(1, "");
    for (const auto& r : j.at("rooms")) {
      const auto id = r.at("id").get<std::size_t>();
      if (id >= room_names_.size()) room_names_.resize(id + 1), room_types_.resize(id + 1);
      room_names_[id] = r.at("name").get<std::string>();
      room_types_[id] = r.at("type").get<std::string>();
    }
    const auto& m = j.at("imu").at("T_SC");
    Mat4 M;
    for (int k = 0; k < 16; ++k) M.data()[k] = m.at(k).get<double>();  // column-major, as written
    T_SC_ = fromMatrix(M);
    stereo_ = j.at("stereo").at("enabled").get<bool>();
    baseline_ = j.at("stereo").at("baseline_m").get<double>();
  } catch (const nlohmann::json::exception& e) {
    throw InputError(scene_file, std::string("missing or malformed field: ") + e.what());
  }
  // Timestamps replace the i / fps default.
  const fs::path stamps = root / "timestamps.txt";
  const auto lines = detail::readDataLines(stamps);
  if (lines.size() < size())
    throw InputError(stamps, fmt::format("has {} lines but the folder has {} frames", lines.size(), size()));
  for (std::size_t i = 0; i < size(); ++i) {
    const auto v = detail::parseNumbers(lines[i].text, stamps, lines[i].number);
    if (v.size() != 2) throw InputError(stamps, fmt::format("line {}: expected 'index seconds'", lines[i].number));
    timestamps_[i] = v[1];
  }
  // IMU (EuRoC columns, nanoseconds).
  const fs::path imu_file = root / "imu.csv";
  detail::requireFile(imu_file);
  std::ifstream in(imu_file);
  std::string line;
  std::size_t no = 0;
  while (std::getline(in, line)) {
    ++no;
    if (line.empty() || line[0] == '#') continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    const auto v = detail::parseNumbers(line, imu_file, no);
    if (v.size() != 7) throw InputError(imu_file, fmt::format("line {}: expected 7 columns, got {}", no, v.size()));
    ImuSample s;
    s.timestamp = v[0] * 1e-9;
    s.gyr_S = Vec3(v[1], v[2], v[3]);
    s.acc_S = Vec3(v[4], v[5], v[6]);
    imu_.push_back(s);
  }
}

void SyntheticDataset::load(std::size_t i, RgbdFrame& frame) const {
  ReplicaDataset::load(i, frame);
  imuBetween(i > 0 ? timestamps_[i - 1] : -1e300, timestamps_[i], frame.imu);
}

void SyntheticDataset::imuBetween(double t0, double t1, std::vector<ImuSample>& out) const {
  out.clear();
  auto first = std::upper_bound(imu_.begin(), imu_.end(), t0, [](double t, const ImuSample& s) { return t < s.timestamp; });
  for (auto it = first; it != imu_.end() && it->timestamp <= t1; ++it) out.push_back(*it);
}

SensorRig SyntheticDataset::rig() const {
  SensorRig r = Dataset::rig();
  r.stereo = stereo_;
  r.stereo_baseline = baseline_;
  r.imu = !imu_.empty();
  r.T_SC = T_SC_;
  return r;
}

cv::Mat SyntheticDataset::loadLabels(std::size_t i, const std::string& kind) const {
  checkIndex(i);
  if (kind != "instance" && kind != "class" && kind != "part" && kind != "room")
    throw std::invalid_argument("label kind must be instance, class, part or room, got '" + kind + "'");
  const fs::path file = root_ / "semantic" / fmt::format("{}{:06d}.png", kind, i);
  return detail::loadLabelIds(file, camera_, "label");
}

cv::Mat SyntheticDataset::loadInstances(std::size_t i) const { return loadLabels(i, "instance"); }

void SyntheticDataset::loadRight(std::size_t i, cv::Mat& right) const {
  checkIndex(i);
  if (!stereo_) throw InputError(root_ / "scene.json", "this sequence has no right images (stereo disabled)");
  right = readColour(root_ / "right" / fmt::format("frame{:06d}.jpg", i));
}

std::unique_ptr<Dataset> openSyntheticDataset(const fs::path& root, const DatasetConfig& cfg) {
  return std::make_unique<SyntheticDataset>(root, cfg);
}

}  // namespace fa::dataset
