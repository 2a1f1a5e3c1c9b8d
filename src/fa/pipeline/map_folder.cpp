#include "fa/pipeline/map_folder.hpp"

#include <fstream>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/progress.hpp"
#include "fa/core/image_io.hpp"
#include "fa/map/mesher.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::pipeline {

namespace {
/// A stable, distinct colour per segment id (for pictures).
cv::Vec3b idColour(std::uint32_t id) {
  std::uint64_t h = id * 0x9E3779B97F4A7C15ULL;
  h ^= h >> 29;
  return {std::uint8_t(64 + (h & 0xBF)), std::uint8_t(64 + ((h >> 8) & 0xBF)), std::uint8_t(64 + ((h >> 16) & 0xBF))};
}
}  // namespace

MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out,
                           const nlohmann::json& extra) {
  return writeMapOutputs(r, MapOrigin{ds.camera(), ds.root().string(), ds.format()}, out, extra);
}

MapOutputs writeMapOutputs(const MapBuildResult& r, const MapOrigin& ds, const std::filesystem::path& out,
                           const nlohmann::json& extra) {
  std::filesystem::create_directories(out);
  const auto& cfg = r.submaps.mapConfig();
  const bool as_submaps = r.keyframe_anchored;
  // The other layout's files of an earlier run into this folder would be read instead (or
  // beside) this map: removed once this map is written.
  std::error_code ec;
  if (as_submaps) {
    r.submaps.save(out);
    for (const char* f : {"map.famap", "segments.fasegs"}) std::filesystem::remove(out / f, ec);
  } else {
    r.map().save(out / "map.famap");
    r.segments().save(out / "segments.fasegs");
    std::filesystem::remove(out / "submaps.json", ec);
    std::filesystem::remove_all(out / "submaps", ec);
  }
  const auto mesh = r.submaps.mesh();
  map::writeMeshPly(mesh, out / "mesh.ply");
  viz::writeMeshOverviewPng(mesh, r.up_W, out / "mesh.png");
  MapOutputs o;
  o.mesh_vertices = mesh.vertices_K.size();
  o.mesh_triangles = mesh.triangles.size();
  o.integrate_ms_median = median(r.timing_ms.count("integrate") ? r.timing_ms.at("integrate") : std::vector<double>{});
  if (r.frames) {
    map::RenderOutput view;
    Stopwatch sw;
    r.submaps.render(ds.camera, r.last_T_WC, view);
    o.render_ms = sw.lap();
    cv::Mat d8, dcol, seg(view.segments.size(), CV_8UC3, cv::Scalar(0, 0, 0)), both;
    view.depth.convertTo(d8, CV_8U, 255.0 / cfg.far_plane);
    cv::applyColorMap(d8, dcol, cv::COLORMAP_TURBO);
    dcol.setTo(cv::Scalar(0, 0, 0), view.depth == 0);
    for (int v = 0; v < seg.rows; ++v)
      for (int u = 0; u < seg.cols; ++u) {
        const auto id = std::uint32_t(view.segments.at<std::int32_t>(v, u));
        if (id != map::kNoId && id != map::kNotMapped) seg.at<cv::Vec3b>(v, u) = idColour(id);
      }
    cv::hconcat(std::vector<cv::Mat>{view.colour, dcol, seg}, both);
    writeImage(out / "render.png", both);
  }
  nlohmann::json j;
  j["dataset"] = ds.root;
  j["format"] = ds.format;
  j["segmenter"] = r.segmenter;
  j["encoder"] = r.encoder;
  j["layout"] = as_submaps ? "submaps" : "monolithic";
  j["submaps"] = r.submaps.size();
  j["submap_pose_updates"] = r.pose_updates;
  j["frames_integrated"] = r.frames;
  j["frames_without_pose"] = r.skipped_no_pose;
  j["frames_semantic"] = r.frames_semantic;
  j["frames_depth_only"] = r.frames_depth_only;
  j["frames_not_integrated"] = r.frames_not_integrated;
  j["frames_late"] = r.frames_late;
  j["width"] = ds.camera.width;
  j["height"] = ds.camera.height;
  j["voxel_size_m"] = cfg.voxel_size;
  j["far_plane_m"] = cfg.far_plane;
  j["threads"] = cfg.threads;
  j["integrate_ms_median"] = o.integrate_ms_median;
  for (const auto& [stage, ms] : r.timing_ms) j["timing_ms"][stage]["median"] = median(ms);
  j["render_ms"] = o.render_ms;
  j["blocks"] = r.submaps.blockCount();
  if (!as_submaps) j["nodes"] = r.map().nodeCount();
  j["map_bytes"] = r.submaps.mapBytes();
  j["segments"] = r.submaps.segmentCount();
  j["segment_table_bytes"] = r.submaps.segmentBytes();
  j["mesh_vertices"] = o.mesh_vertices;
  j["mesh_triangles"] = o.mesh_triangles;
  j["up_W"] = {r.up_W.x(), r.up_W.y(), r.up_W.z()};
  const Transform& T = r.last_T_WC;
  j["last_T_WC"] = std::vector<double>(T.matrix().data(), T.matrix().data() + 16);  // column-major 4x4
  if (extra.is_object()) j.update(extra);
  writeFileAtomic(out / "map.json", j.dump(2) + "\n");
  return o;
}

namespace {
/// A column-major 4x4 from JSON, or nullopt when the key is absent. Throws fa::InputError.
std::optional<Mat4> matrixFrom(const nlohmann::json& j, const char* key, const std::filesystem::path& file) {
  if (!j.contains(key)) return std::nullopt;
  const auto& a = j[key];
  if (!a.is_array() || a.size() != 16) throw InputError(file, fmt::format("{} must list 16 numbers", key));
  Mat4 M;
  for (int k = 0; k < 16; ++k) {
    if (!a[std::size_t(k)].is_number()) throw InputError(file, fmt::format("{} holds a non-number", key));
    M.data()[k] = a[std::size_t(k)].get<double>();
  }
  if (!M.allFinite()) throw InputError(file, fmt::format("{} is not finite", key));
  return M;
}
}  // namespace

LoadedMap loadMapFolder(const std::filesystem::path& dir_or_file) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::is_directory(dir_or_file) ? dir_or_file : dir_or_file.parent_path();
  LoadedMap out;
  const bool folder = fs::is_directory(dir_or_file);
  // map.json names the layout; without it (or without the field), the files present decide.
  std::string layout;
  const fs::path info = dir / "map.json";
  nlohmann::json j;
  if (fs::exists(info)) {
    std::ifstream in(info);
    j = nlohmann::json::parse(in, nullptr, false);
    if (j.is_discarded() || !j.is_object()) throw InputError(info, "not valid JSON");
    if (j.contains("layout") && j["layout"].is_string()) layout = j["layout"].get<std::string>();
  }
  if (layout.empty()) layout = folder && fs::exists(dir / "submaps.json") ? "submaps" : "monolithic";
  if (folder && layout == "submaps") {
    out.submaps = submap::SubmapManager::load(dir);
  } else {
    const fs::path map_file = folder ? dir / "map.famap" : dir_or_file;
    auto map = map::OccupancyMap::load(map_file);
    // A map.famap named alone may come without its table (a map without segments); a map
    // folder must have it.
    const fs::path seg_file = dir / "segments.fasegs";
    if (folder && !fs::exists(seg_file)) throw InputError(seg_file, "missing: the map folder's segment table");
    auto table = fs::exists(seg_file) ? features::SegmentTable::load(seg_file) : features::SegmentTable();
    submap::SubmapConfig mono;
    mono.enabled = false;
    out.submaps = submap::SubmapManager(mono, map.config(), table.dim(), table.config());
    out.submaps.addSubmap(0, Transform::Identity(), std::move(map), std::move(table));
  }
  if (j.is_object()) {
    // up_K / last_T_KC: the names before maps had submaps (K = W then).
    for (const char* key : {"up_W", "up_K"})
      if (j.contains(key) && j[key].is_array() && j[key].size() == 3) {
        for (int k = 0; k < 3; ++k)
          if (!j[key][std::size_t(k)].is_number()) throw InputError(info, fmt::format("{} holds a non-number", key));
        out.up_W = Vec3(j[key][0].get<double>(), j[key][1].get<double>(), j[key][2].get<double>());
        break;
      }
    if (j.contains("encoder") && !j["encoder"].is_string()) throw InputError(info, "encoder must be a string");
    out.encoder = j.value("encoder", "");
    if (j.contains("models") && !j["models"].is_string()) throw InputError(info, "models must be a string");
    out.models = j.value("models", "");
    if (auto M = matrixFrom(j, "last_T_WC", info)) out.last_T_WC = fromMatrix(*M);
    else if (auto M2 = matrixFrom(j, "last_T_KC", info)) out.last_T_WC = fromMatrix(*M2);
    out.S_gt_W = matrixFrom(j, "S_gt_W", info);
  }
  return out;
}

}  // namespace fa::pipeline
