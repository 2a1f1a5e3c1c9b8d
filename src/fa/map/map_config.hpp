#pragma once
// Every tunable of the occupancy submap, with default and unit. The defaults reproduce
// FindAnything's Replica configuration of supereight2's multi-resolution occupancy at 5 cm
// (reference-notes.md, "Occupancy octree").
#include <string>

namespace fa::map {

struct MapConfig {
  double voxel_size = 0.05;   ///< m, edge of a finest voxel
  int map_size = 1024;        ///< voxels per edge of the root octant (power of two, 16..8192); the
                              ///< map spans [-map_size/2, map_size/2) voxels around the submap origin
  double near_plane = 0.4;    ///< m, nearer measurements and voxels are ignored
  double far_plane = 4.0;     ///< m, farther measurements are ignored (maximum range)
  float log_odd_min = -5.015f;  ///< log-odds of a free sample
  float log_odd_max = 5.015f;   ///< cap of an occupied sample
  int max_weight = 20;          ///< cap of the update count (running mean over the last updates)
  std::string uncertainty_model = "quadratic";  ///< quadratic (sigma = k_sigma z^2) or linear (k_sigma z)
  float k_sigma = 0.017f;       ///< 1/m (quadratic) or unitless (linear)
  float sigma_min_factor = 3;   ///< sigma lower bound, in voxels of the integration scale
  float sigma_max_factor = 12;  ///< sigma upper bound, in voxels of the integration scale
  float k_tau = 0.01f;          ///< tau = k_tau z, unitless
  float tau_min_factor = 3;     ///< tau lower bound, in voxels of the integration scale
  float tau_max_factor = 12;    ///< tau upper bound, in voxels of the integration scale
  float prune_threshold = -95;  ///< occupancy x weight below which a fully observed node is pruned
  float free_threshold = -1;    ///< mean log-odds below which an observed voxel is free (about
                                ///< 27 % occupancy: voxels on the sensor-model ramp just in front of
                                ///< a surface stay neither free nor occupied, which is safe)
  float occupied_threshold = 0; ///< mean log-odds above which an observed voxel is occupied
  double scale_1_footprint = 1.5;  ///< voxels per pixel from which a block integrates at scale 1
  double scale_2_footprint = 3.0;  ///< ... at scale 2
  double scale_3_footprint = 6.0;  ///< ... at scale 3
  float surface_band = 2.0f;    ///< voxels of the integration scale around the surface where colour
                                ///< and segment ids are written
  int id_vote_max = 16;         ///< cap of a voxel's segment-id vote count
  int threads = 1;              ///< block-update threads (0 = all cores)

  template <class V>
  void visit(V&& v) {
    v("voxel_size", voxel_size, "m", "edge of a finest voxel");
    v("map_size", map_size, "voxels", "edge of the root octant (power of two, 16..8192)");
    v("near_plane", near_plane, "m", "nearest used measurement");
    v("far_plane", far_plane, "m", "farthest used measurement (max range)");
    v("log_odd_min", log_odd_min, "", "log-odds of a free sample");
    v("log_odd_max", log_odd_max, "", "cap of an occupied sample");
    v("max_weight", max_weight, "", "cap of the update count");
    v("uncertainty_model", uncertainty_model, "", "quadratic or linear depth uncertainty");
    v("k_sigma", k_sigma, "1/m", "sigma = k_sigma z^2 (quadratic) or k_sigma z (linear)");
    v("sigma_min_factor", sigma_min_factor, "voxels", "lower bound of sigma");
    v("sigma_max_factor", sigma_max_factor, "voxels", "upper bound of sigma");
    v("k_tau", k_tau, "", "tau = k_tau z");
    v("tau_min_factor", tau_min_factor, "voxels", "lower bound of tau");
    v("tau_max_factor", tau_max_factor, "voxels", "upper bound of tau");
    v("prune_threshold", prune_threshold, "", "occupancy x weight below which a node is pruned");
    v("free_threshold", free_threshold, "", "mean log-odds below which a voxel is free");
    v("occupied_threshold", occupied_threshold, "", "mean log-odds above which a voxel is occupied");
    v("scale_1_footprint", scale_1_footprint, "voxels/px", "pixel footprint for scale 1");
    v("scale_2_footprint", scale_2_footprint, "voxels/px", "pixel footprint for scale 2");
    v("scale_3_footprint", scale_3_footprint, "voxels/px", "pixel footprint for scale 3");
    v("surface_band", surface_band, "voxels", "band around the surface that takes colour and ids");
    v("id_vote_max", id_vote_max, "", "cap of the segment-id vote count");
    v("threads", threads, "", "block-update threads (0 = all cores)");
  }
};

}  // namespace fa::map
