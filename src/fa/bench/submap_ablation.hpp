#pragma once
// The paper's submap ablation (issue 6): with SLAM poses, is a map of keyframe-anchored
// submaps more accurate than one monolithic map once loops have been closed?
//
// The per-frame mapper runs three times over the frames. First with the live SLAM (with loop
// closure) as its pose source: each tracked frame goes, with the pose the SLAM had for it at
// that moment, into a map of submaps (the new-submap rule), and every placement is recorded.
// Then the recorded placements are played back into a map without the rule (monolithic: the
// same code, one submap anchored to the first keyframe). Every keyframe pose the SLAM
// published after an optimisation is applied to both; nothing is re-integrated, so the
// monolithic map keeps whatever drift it was built with while the submaps move with their
// keyframes. A third map with the dataset's poses gives the reference.
//
// Segments are the dataset's ground-truth instance ids (an oracle segmenter and encoder), so
// that the difference between the maps comes from their geometry alone. Scoring: the same
// function as fa eval (eval::evaluateSubmaps, the findanything protocol on the mesh vertices
// of every submap), after mapping
// the SLAM's frame W onto the ground truth's with the Sim(3) alignment of the final
// trajectory (as the paper aligns the maps before evaluating; fitted to the camera centres
// and their axes, so that a straight path does not leave the rotation free). A voxel's class is its
// instance's class (one-hot features against one-hot class "text").
#include <cstddef>
#include <string>

#include <nlohmann/json.hpp>

#include "fa/dataset/dataset.hpp"
#include "fa/eval/semantic_eval.hpp"
#include "fa/eval/trajectory_eval.hpp"
#include "fa/map/map_config.hpp"
#include "fa/pipeline/slam_runner.hpp"
#include "fa/submap/submap_config.hpp"

namespace fa::pipeline {

struct SubmapAblationOptions {
  std::size_t max_frames = 0;  ///< 0 = all
  bool progress = true;
};

struct SubmapAblationResult {
  /// optimisations: frames after which the SLAM published moved keyframes (bundle
  /// adjustment or loop closure), applied to both maps.
  std::size_t frames = 0, tracked = 0, keyframes = 0, loops = 0, optimisations = 0, submaps = 0;
  eval::TrajectoryErrors slam;        ///< the final SLAM trajectory against the dataset's poses
  eval::SemanticResult with_submaps, monolithic, ground_truth_poses;
  std::size_t points_submaps = 0, points_monolithic = 0, points_ground_truth = 0;
  nlohmann::json toJson() const;
  std::string toMarkdown() const;
};

/// Needs a dataset with poses, instance images and labelled ground-truth points (a synthetic
/// scene). Throws fa::InputError / std::invalid_argument otherwise.
SubmapAblationResult runSubmapAblation(const dataset::Dataset& ds, const map::MapConfig& map_cfg,
                                       const submap::SubmapConfig& submap_cfg, const SlamSettings& slam = {},
                                       const SubmapAblationOptions& opt = {});

}  // namespace fa::pipeline
