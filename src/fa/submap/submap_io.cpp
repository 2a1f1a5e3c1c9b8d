// Files of a set of submaps: the index DIR/submaps.json and per submap DIR/submaps/NNN.famap
// and NNN.fasegs (submap_manager.hpp). The maps and tables use their own versioned, checksummed
// formats (fa/map/map_io.hpp, fa/features/segment_table.hpp); the index ties them to their
// anchors and poses and is written last.
#include <cmath>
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
  if (!M.allFinite() || (R.transpose() * R - Mat3::Identity()).norm() > 1e-6 || std::abs(M(3, 3) - 1) > 1e-9)
    throw InputError(file, fmt::format("submap {}: T_WK is not a rigid transform", i));
  return fromMatrix(M);
}

}  // namespace

void SubmapManager::save(const std::filesystem::path& dir) const {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir / "submaps", ec);
  if (ec) throw InputError(dir / "submaps", "cannot create the folder: " + ec.message());
  nlohmann::json j;
  j["format"] = kFormat;
  j["version"] = kVersion;
  nlohmann::json c;
  SubmapConfig cfg = cfg_;
  cfg.visit([&](const char* name, const auto& value, const char*, const char*) { c[name] = value; });
  j["config"] = c;
  j["next_segment_id"] = next_segment_id_;
  j["feature_dim"] = feature_dim_;
  j["submaps"] = nlohmann::json::array();
  for (std::size_t i = 0; i < submaps_.size(); ++i) {
    const Submap& s = *submaps_[i];
    const std::string map_file = "submaps/" + stem(i) + ".famap", seg_file = "submaps/" + stem(i) + ".fasegs";
    s.map.save(dir / map_file);
    s.segments.save(dir / seg_file);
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
  // Files of a larger set saved here before are no longer named by the index: remove them.
  for (std::size_t i = submaps_.size();; ++i) {
    const bool a = fs::remove(dir / ("submaps/" + stem(i) + ".famap"), ec);
    const bool b = fs::remove(dir / ("submaps/" + stem(i) + ".fasegs"), ec);
    if (!a && !b) break;
  }
}

SubmapManager SubmapManager::load(const std::filesystem::path& dir) {
  const auto index = dir / "submaps.json";
  std::ifstream in(index);
  if (!in) throw InputError(index, "cannot open the submap index (is this a folder written by fa map with submaps?)");
  const auto j = nlohmann::json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw InputError(index, "not valid JSON (truncated?)");
  if (j.value("format", "") != kFormat) throw InputError(index, fmt::format("not a submap index (format is not '{}')", kFormat));
  if (j.value("version", 0) != kVersion)
    throw InputError(index, fmt::format("version {} of the submap index; this build reads version {}", j.value("version", 0), kVersion));
  if (!j.contains("submaps") || !j["submaps"].is_array() || j["submaps"].empty())
    throw InputError(index, "the index lists no submaps");
  SubmapConfig cfg;
  if (j.contains("config") && j["config"].is_object()) {
    const auto& c = j["config"];
    cfg.visit([&](const char* name, auto& value, const char*, const char*) {
      if (c.contains(name)) {
        try {
          c.at(name).get_to(value);
        } catch (const nlohmann::json::exception&) {
          throw InputError(index, fmt::format("config.{} has the wrong type", name));
        }
      }
    });
  }
  const int dim = j.value("feature_dim", -1);
  std::optional<SubmapManager> out;
  std::size_t i = 0;
  for (const auto& e : j["submaps"]) {
    if (!e.is_object() || !e.contains("map") || !e["map"].is_string() || !e.contains("segments") || !e["segments"].is_string() ||
        !e.contains("keyframe_id") || !e["keyframe_id"].is_number_unsigned() || !e.contains("T_WK"))
      throw InputError(index, fmt::format("submap {}: needs keyframe_id, T_WK, map and segments", i));
    const Transform T_WK = poseFrom(e["T_WK"], index, i);
    const auto map_file = dir / e["map"].get<std::string>(), seg_file = dir / e["segments"].get<std::string>();
    auto map = map::OccupancyMap::load(map_file);
    auto table = features::SegmentTable::load(seg_file);
    if (!out) {
      if (dim >= 0 && table.dim() != dim)
        throw InputError(seg_file, fmt::format("features of dimension {}, the index says {}", table.dim(), dim));
      out.emplace(cfg, map.config(), table.dim(), table.config());
    }
    try {
      out->addSubmap(e["keyframe_id"].get<std::uint64_t>(), T_WK, std::move(map), std::move(table));
      Submap& s = *out->submaps_.back();
      s.frames = e.value("frames", std::size_t(0));
      s.keyframes = e.value("keyframes", std::size_t(0));
      const std::string reason = e.value("reason", "first");
      s.reason = reason == "overlap" ? StartReason::Overlap : reason == "keyframes" ? StartReason::Keyframes : StartReason::First;
      s.start_overlap = e.value("start_overlap", std::numeric_limits<double>::quiet_NaN());
    } catch (const std::invalid_argument& err) {
      throw InputError(map_file, err.what());
    } catch (const nlohmann::json::exception& err) {
      throw InputError(index, fmt::format("submap {}: {}", i, err.what()));
    }
    ++i;
  }
  out->next_segment_id_ = std::max(out->next_segment_id_, j.value("next_segment_id", std::uint32_t(1)));
  return std::move(*out);
}

}  // namespace fa::submap
