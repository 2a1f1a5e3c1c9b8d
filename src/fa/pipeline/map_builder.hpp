#pragma once
// The mapping job over a dataset: every frame's depth (with colour and, when the dataset has
// them, ground-truth instance ids as segment ids) integrated with the dataset's poses into
// one occupancy submap anchored at the world origin (K = W).
#include <filesystem>
#include <vector>

#include "fa/dataset/dataset.hpp"
#include "fa/map/occupancy_map.hpp"

namespace fa::pipeline {

struct MapBuildOptions {
  std::size_t max_frames = 0;  ///< 0 = every frame
  std::size_t every = 1;       ///< use every n-th frame
  bool colour = true;
  bool instance_segments = true;  ///< integrate the dataset's instance ids as segment ids
  bool progress = true;           ///< frames done, rate and ETA on stderr
};

struct MapBuildResult {
  map::OccupancyMap map;
  std::size_t frames = 0, skipped_no_pose = 0;
  std::vector<map::IntegrationStats> stats;  ///< per integrated frame
  Vec3 up_K = Vec3::UnitZ();                 ///< world up in K, estimated from the camera poses
  Transform last_T_KC = Transform::Identity();  ///< pose of the last integrated frame
};

/// Throws fa::InputError (naming the file) on unreadable frames.
MapBuildResult buildMap(const dataset::Dataset& ds, const map::MapConfig& cfg, const MapBuildOptions& opts = {});

struct MapOutputs {
  double integrate_ms_median = 0, render_ms = 0;
  std::size_t mesh_vertices = 0, mesh_triangles = 0;
};

/// Writes what a user looks at after mapping, into `out` (created): map.famap (the map),
/// mesh.ply (marching cubes with colour and segment ids), mesh.png (a picture of the mesh),
/// render.png (the map ray-cast from the last mapped pose: colour | depth) and map.json.
MapOutputs writeMapOutputs(const MapBuildResult& r, const dataset::Dataset& ds, const std::filesystem::path& out);

/// Median of a list (0 for an empty list).
double median(std::vector<double> v);

}  // namespace fa::pipeline
