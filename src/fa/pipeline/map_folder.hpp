#pragma once
// Map folders: what fa map writes and fa query / fa eval / fa mesh read back. The map (one
// octree and its segment table, or a set of submaps), its mesh and pictures, and map.json
// (how it was built: dataset, backends, the encoder and its model folder, timings, the SLAM's
// alignment to the ground truth). Kept apart from the mapper: the mapper builds maps, this
// file stores them.
#include <filesystem>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "fa/dataset/dataset.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::pipeline {

struct MapOutputs {
  double integrate_ms_median = 0, render_ms = 0;
  std::size_t mesh_vertices = 0, mesh_triangles = 0;
};

/// Writes what a user looks at after mapping, into `out` (created): the map (monolithic:
/// map.famap, the octree, and segments.fasegs, its segment table; submaps: submaps.json and
/// submaps/NNN.famap, NNN.fasegs, see fa/submap/submap_manager.hpp), mesh.ply (marching cubes
/// of every submap at its pose, with colour and segment ids), mesh.png (a picture of the
/// mesh), render.png (the map ray-cast from the last mapped pose: colour | depth | segments)
/// and map.json, with `extra` merged into it (e.g. the SLAM's costs, the alignment to the
/// ground truth "S_gt_W").
MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out,
                           const nlohmann::json& extra = {});
/// Where a map's frames came from, for a source that is no recorded dataset (the simulator's
/// closed loop): its camera, and what map.json records as "dataset" and "format".
struct MapOrigin {
  PinholeCamera camera;
  std::string root, format;
};
MapOutputs writeMapOutputs(const MapBuildResult& r, const MapOrigin& origin, const std::filesystem::path& out,
                           const nlohmann::json& extra = {});

/// A saved map folder: its submaps (one for a monolithic map), map.json's up direction and,
/// for a SLAM map of a dataset with ground truth, the Sim(3) from W to the ground truth.
struct LoadedMap {
  submap::SubmapManager submaps;
  Vec3 up_W = Vec3::UnitZ();
  std::string encoder;  ///< the encoder the features came from
  std::string models;   ///< the model folder of that encoder (clip), empty when none was used
  std::optional<Transform> last_T_WC;
  std::optional<Eigen::Matrix4d> S_gt_W;  ///< point_gt = S_gt_W point_W (scale included)
};
/// Loads a folder written by writeMapOutputs (submaps.json, or map.famap and
/// segments.fasegs, with map.json), or a map.famap file itself (with the others beside it if
/// there). Throws fa::InputError naming the file.
LoadedMap loadMapFolder(const std::filesystem::path& dir_or_file);

}  // namespace fa::pipeline
