// Files of a set of submaps: the index DIR/submaps.json and per submap DIR/submaps/NNN.famap
// and NNN.fasegs (submap_manager.hpp). The maps and tables use their own versioned, checksummed
// formats (fa/map/map_io.hpp, fa/features/segment_table.hpp); the index ties them to their
// anchors and poses and is written last.
#include <algorithm>
#include <cmath>
#include <type_traits>
#include <vector>
#include <fstream>
#include <limits>
#include <optional>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::submap {
namespace {

constexpr const char* kFormat = "findanything-submaps";
constexpr int kVersion = 1;

std::string stem(std::size_t i) { return fmt::format("{:03d}", i); }

nlohmann::json poseJson(const Transform& T) {
  const Mat4 M = T.matrix();
  return std::vector<double>(M.data(), M.data() + 16);  // column-major 4x4
}

Transform poseFrom(const nlohmann::json& j, const std::filesystem::path& file, std::size_t i) {
  if (!j.is_array() || j.size() != 16) throw InputError(file, fmt::format("submap {}: T_WK must list 16 numbers", i));
  Mat4 M;
  for (int k = 0; k < 16; ++k) {
    if (!j[std::size_t(k)].is_number()) throw InputError(file, fmt::format("submap {}: T_WK holds a non-number", i));
    M.data()[k] = j[std::size_t(k)].get<double>();
  }
  const Mat3 R = M.topLeftCorner<3, 3>();
  if (!M.allFinite() || (R.transpose() * R - Mat3::Identity()).norm() > 1e-6 || R.determinant() < 0 ||
      M.block<1, 3>(3, 0).norm() > 1e-9 || std::abs(M(3, 3) - 1) > 1e-9)
    throw InputError(file, fmt::format("submap {}: T_WK is not a rigid transform", i));
  return fromMatrix(M);
}

}  // namespace

namespace {

/// The generation of the set in `dir` (0: none, or an unreadable index).
std::uint64_t currentGeneration(const std::filesystem::path& dir) {
  std::ifstream in(dir / "submaps.json");
  if (!in) return 0;
  const auto j = nlohmann::json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("generation") || !j["generation"].is_number_unsigned()) return 0;
  return j["generation"].get<std::uint64_t>();
}

/// A field of the index of the expected JSON type, or `fallback` when absent; fa::InputError
/// naming the index for a field of another type.
template <class T>
T field(const nlohmann::json& j, const char* key, const T& fallback, const std::filesystem::path& index, const std::string& where = "") {
  if (!j.contains(key)) return fallback;
  try {
    return j.at(key).get<T>();
  } catch (const nlohmann::json::exception&) {
    throw InputError(index, fmt::format("{}{} has the wrong type", where, key));
  }
}

/// A file named by the index: a relative path inside the folder, nothing else.
std::filesystem::path namedFile(const nlohmann::json& e, const char* key, const std::filesystem::path& dir,
                                const std::filesystem::path& index, std::size_t i) {
  if (!e.contains(key) || !e[key].is_string()) throw InputError(index, fmt::format("submap {}: {} must name a file", i, key));
  const std::filesystem::path rel(e[key].get<std::string>());
  for (const auto& part : rel)
    if (part == "..") throw InputError(index, fmt::format("submap {}: {} leaves the map folder", i, key));
  if (rel.empty() || rel.is_absolute()) throw InputError(index, fmt::format("submap {}: {} must be a path inside the map folder", i, key));
  return dir / rel;
}

}  // namespace

// Atomic as a whole: the files of this save get names of a new generation
// (submaps/gGGG_NNN.*), so the previous index and the files it names stay intact until the
// new index replaces it (atomically); then the files no index names any more are removed.
void SubmapManager::save(const std::filesystem::path& dir) const {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir / "submaps", ec);
  if (ec) throw InputError(dir / "submaps", "cannot create the folder: " + ec.message());
  const std::uint64_t generation = currentGeneration(dir) + 1;
  nlohmann::json j;
  j["format"] = kFormat;
  j["version"] = kVersion;
  j["generation"] = generation;
  nlohmann::json c;
  SubmapConfig cfg = cfg_;
  cfg.visit([&](const char* name, const auto& value, const char*, const char*) { c[name] = value; });
  j["config"] = c;
  j["next_segment_id"] = maxSegmentId() + 1;  // what a mapper's id allocator continues from
  j["feature_dim"] = feature_dim_;
  j["submaps"] = nlohmann::json::array();
  std::vector<std::string> written;
  for (std::size_t i = 0; i < submaps_.size(); ++i) {
    const Submap& s = *submaps_[i];
    const std::string name = fmt::format("submaps/g{}_{}", generation, stem(i));
    const std::string map_file = name + ".famap", seg_file = name + ".fasegs";
    s.map.save(dir / map_file);
    s.segments.save(dir / seg_file);
    written.push_back(map_file), written.push_back(seg_file);
    nlohmann::json e;
    e["id"] = s.id;
    e["keyframe_id"] = s.keyframe_id;
    e["T_WK"] = poseJson(s.T_WK);
    e["frames"] = s.frames;
    e["keyframes"] = s.keyframes;
    e["reason"] = toString(s.reason);
    if (std::isfinite(s.start_overlap)) e["start_overlap"] = s.start_overlap;
    e["map"] = map_file;
    e["segments"] = seg_file;
    j["submaps"].push_back(e);
  }
  writeFileAtomic(dir / "submaps.json", j.dump(2) + "\n");
  // Map and table files no longer named by the index (older generations): removed.
  for (const auto& entry : fs::directory_iterator(dir / "submaps", ec)) {
    const std::string rel = "submaps/" + entry.path().filename().string();
    const auto ext = entry.path().extension();
    if ((ext == ".famap" || ext == ".fasegs") && std::find(written.begin(), written.end(), rel) == written.end())
      fs::remove(entry.path(), ec);
  }
}

SubmapManager SubmapManager::load(const std::filesystem::path& dir) {
  const auto index = dir / "submaps.json";
  std::ifstream in(index);
  if (!in) throw InputError(index, "cannot open the submap index (is this a folder written by fa map with submaps?)");
  const auto j = nlohmann::json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw InputError(index, "not valid JSON (truncated?)");
  if (field<std::string>(j, "format", "", index) != kFormat)
    throw InputError(index, fmt::format("not a submap index (format is not '{}')", kFormat));
  const int version = field<int>(j, "version", 0, index);
  if (version != kVersion)
    throw InputError(index, fmt::format("version {} of the submap index; this build reads version {}", version, kVersion));
  if (!j.contains("submaps") || !j["submaps"].is_array() || j["submaps"].empty())
    throw InputError(index, "the index lists no submaps (the mapping integrated no frame?)");
  SubmapConfig cfg;
  if (j.contains("config")) {
    if (!j["config"].is_object()) throw InputError(index, "config must be an object");
    const auto& c = j["config"];
    cfg.visit([&](const char* name, auto& value, const char*, const char*) {
      value = field<std::decay_t<decltype(value)>>(c, name, value, index, "config.");
    });
  }
  const int dim = field<int>(j, "feature_dim", -1, index);
  std::optional<SubmapManager> out;
  std::size_t i = 0;
  for (const auto& e : j["submaps"]) {
    if (!e.is_object() || !e.contains("keyframe_id") || !e["keyframe_id"].is_number_unsigned() || !e.contains("T_WK"))
      throw InputError(index, fmt::format("submap {}: needs keyframe_id, T_WK, map and segments", i));
    const Transform T_WK = poseFrom(e["T_WK"], index, i);
    const auto map_file = namedFile(e, "map", dir, index, i), seg_file = namedFile(e, "segments", dir, index, i);
    auto map = map::OccupancyMap::load(map_file);
    auto table = features::SegmentTable::load(seg_file);
    if (dim >= 0 && table.dim() != dim)
      throw InputError(seg_file, fmt::format("features of dimension {}, the index says {}", table.dim(), dim));
    if (!out) {
      try {
        out.emplace(cfg, map.config(), table.dim(), table.config());
      } catch (const std::invalid_argument& err) {
        throw InputError(index, err.what());
      }
    }
    if (table.dim() != out->featureDim())
      throw InputError(seg_file, fmt::format("features of dimension {}, the first submap's are {}", table.dim(), out->featureDim()));
    const auto keyframe = e["keyframe_id"].get<std::uint64_t>();
    if (out->findByKeyframe(keyframe))
      throw InputError(index, fmt::format("submap {}: keyframe {} anchors an earlier submap too", i, keyframe));
    try {
      out->addSubmap(keyframe, T_WK, std::move(map), std::move(table));
    } catch (const std::invalid_argument& err) {
      throw InputError(map_file, err.what());
    }
    Submap& s = *out->submaps_.back();
    s.frames = field<std::size_t>(e, "frames", 0, index, fmt::format("submap {}: ", i));
    s.keyframes = field<std::size_t>(e, "keyframes", 0, index, fmt::format("submap {}: ", i));
    const std::string reason = field<std::string>(e, "reason", "first", index, fmt::format("submap {}: ", i));
    s.reason = reason == "overlap" ? StartReason::Overlap : reason == "keyframes" ? StartReason::Keyframes
                                                                               : reason == "loss"      ? StartReason::Loss
                                                                                                       : StartReason::First;
    s.start_overlap = field<double>(e, "start_overlap", std::numeric_limits<double>::quiet_NaN(), index, fmt::format("submap {}: ", i));
    ++i;
  }
  field<std::uint32_t>(j, "next_segment_id", 1, index);  // checked; the tables' ids decide (maxSegmentId)
  return std::move(*out);
}

}  // namespace fa::submap
