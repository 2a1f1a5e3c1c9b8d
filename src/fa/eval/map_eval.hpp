#pragma once
// Scores a semantic map (octree + segment table, or the dense per-voxel baseline) against a
// dataset's ground truth with either protocol of eval-protocol.md (semantic_eval.hpp).
//   findanything: predicted points = the mesh vertices, labelled by their segment; class text
//                 = one prompt per class ("a photo of a {}." unless configured)
//   rayfronts:    predicted points = the occupied voxels with a segment; class text = CLIP's
//                 80 ImageNet templates; GT voxelised at the map's voxel size
// Points without a segment (surface no mask ever covered) carry no label and are not
// predictions (as in ConceptGraphs-style evaluation, where only object points are
// predicted); their count is reported as `unlabelled`. The dense baseline is scored on the
// same points: under findanything the same mesh vertices, each reading the feature of its
// nearest dense voxel; under rayfronts its own voxels.
#include <filesystem>
#include <functional>
#include <string>

#include "fa/eval/ground_truth_points.hpp"
#include "fa/eval/semantic_eval.hpp"
#include "fa/features/dense_feature_map.hpp"
#include "fa/features/encoder.hpp"
#include "fa/features/segment_table.hpp"
#include "fa/map/occupancy_map.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::eval {

struct MapEvalOptions {
  std::string protocol = "findanything";       ///< findanything or rayfronts
  std::string prompt = kFindAnythingPrompt;     ///< the findanything protocol's single template
};

/// The ground truth of a dataset folder: a synthetic scene's labelled surface points, or
/// the instance images of a replica-sem folder back-projected and voxelised by majority at
/// voxel_size. Throws fa::InputError when the folder has no ground truth.
LabelledPoints datasetGroundTruth(const std::filesystem::path& dataset_dir, double voxel_size);

/// Class text embeddings of the GT classes for the protocol.
FeatureMatrix classText(const LabelledPoints& gt, features::TextEncoder& text, const MapEvalOptions& opt);

struct MapEvalResult {
  SemanticResult result;
  std::size_t predicted = 0, unlabelled = 0;  ///< candidate points with / without a label
  nlohmann::json toJson() const;              ///< result.toJson(true) plus predicted, unlabelled
};

MapEvalResult evaluateSegmentMap(const map::OccupancyMap& map, const features::SegmentTable& table,
                                 const LabelledPoints& gt, const FeatureMatrix& class_text, const MapEvalOptions& opt,
                                 const std::string& scene = "");

/// A map of submaps (a monolithic map is one submap): every submap's points are taken to the
/// ground truth's frame with point_gt = S_gt_W T_WK point_K (S_gt_W: identity for a map built
/// with the dataset's poses, the Sim(3) alignment for a SLAM map, as the paper aligns its maps
/// before evaluation). Segments of different submaps are different rows (ids may repeat
/// across submaps). Under rayfronts a voxel several submaps hold is counted once.
/// Features by segment id instead of the segment tables' (the submap ablation scores the
/// dataset's instance ids by their class): row_of(submap index, id) is the row of `features`
/// for a segment id, -1 for none.
struct IdFeatures {
  FeatureMatrix features;
  std::function<int(std::size_t submap, std::uint32_t id)> row_of;
};
MapEvalResult evaluateSubmaps(const submap::SubmapManager& submaps, const Eigen::Matrix4d& S_gt_W, const LabelledPoints& gt,
                              const FeatureMatrix& class_text, const MapEvalOptions& opt, const std::string& scene = "",
                              const IdFeatures* by_id = nullptr);

/// The dense baseline, built beside `map` on the same frames.
MapEvalResult evaluateDenseMap(const features::DenseFeatureMap& dense, const map::OccupancyMap& map,
                               const LabelledPoints& gt, const FeatureMatrix& class_text, const MapEvalOptions& opt,
                               const std::string& scene = "");

}  // namespace fa::eval
