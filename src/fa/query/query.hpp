#pragma once
// Step 6 of the pipeline: natural-language queries against the segment table. A query is
// embedded with prompt templates (each filled, embedded and normalised; averaged; normalised
// again), compared by cosine similarity with every segment's normalised mean feature, and
// the best segments are returned with where they are (centroid, bounding box, voxels).
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/features/encoder.hpp"
#include "fa/features/segment_table.hpp"
#include "fa/map/mesher.hpp"
#include "fa/submap/submap_manager.hpp"

namespace fa::query {

/// The templated embedding of a text: mean of the normalised embeddings of every template
/// ("a photo of a {}.") filled with the text, normalised.
std::vector<float> embedQuery(features::TextEncoder& text, const std::string& query,
                              const std::vector<std::string>& templates);

/// Cosine similarity of the (normalised) query with every segment row; segments without a
/// feature get -1.
std::vector<float> activations(const features::SegmentTable& table, const std::vector<float>& query);

struct Hit {
  std::size_t row = 0;
  float score = 0;
  features::SegmentInfo segment;
};
/// The k best segments holding at least min_voxels occupied voxels, best first.
std::vector<Hit> topK(const features::SegmentTable& table, const std::vector<float>& activation, std::size_t k,
                      std::uint32_t min_voxels = 1);

/// The mesh recoloured by activation: a heat colour map (turbo) from the median activation
/// (dark) to the best one (red) on vertices of segments, grey elsewhere.
map::Mesh activationMesh(const map::Mesh& mesh, const features::SegmentTable& table, const std::vector<float>& activation);

// ---- maps of submaps -------------------------------------------------------------------

/// Tunables of the queries over submaps.
struct QueryConfig {
  /// A segment whose box (in W) lies at least this fraction inside a better hit's box (or
  /// holds that fraction of it: the smaller box's volume counts) is the same object, seen
  /// from another submap or a part of it: it is merged into the hit.
  double merge_overlap = 0.5;
  /// ... provided the two are alike: the smaller box holds at least this fraction of the
  /// larger one's volume, or
  double merge_volume_ratio = 0.1;
  /// ... its score is within this of the hit's (a part scores like its object; a small
  /// object on a large segment does not).
  double merge_score_gap = 0.05;
  int min_voxels = 3;  ///< segments with fewer occupied voxels are not listed (specks)

  template <class V>
  void visit(V&& v) {
    v("merge_overlap", merge_overlap, "", "3-D NMS: a segment whose box overlaps a better hit's by this fraction of the smaller box is merged into it");
    v("merge_volume_ratio", merge_volume_ratio, "", "3-D NMS: merge when the smaller box holds at least this fraction of the larger one's volume, or");
    v("merge_score_gap", merge_score_gap, "", "3-D NMS: ... when its score is within this of the better hit's");
    v("min_voxels", min_voxels, "voxels", "segments with fewer occupied voxels are not listed");
  }
  void validate() const;
};

/// One hit of a query over submaps: a segment of one submap, placed in W.
struct SubmapHit {
  std::size_t submap = 0;  ///< the submap's index (creation order)
  Hit hit;                 ///< row and segment in that submap's table (centroid_K, box_K in its frame)
  Vec3 centroid_W = Vec3::Zero();
  Eigen::AlignedBox3d box_W;  ///< the segment's box (voxel faces) in W
  /// (submap, segment id) of the lower-scoring segments merged into this hit
  std::vector<std::pair<std::size_t, std::uint32_t>> merged;
};

/// activations() of every submap's table, in submap order.
std::vector<std::vector<float>> activations(const submap::SubmapManager& submaps, const std::vector<float>& query);

/// The k best hits over all submaps, best first, after a 3-D non-maximum suppression (see
/// query.cpp).
std::vector<SubmapHit> searchSubmaps(const submap::SubmapManager& submaps, const std::vector<std::vector<float>>& activation,
                                     std::size_t k, const QueryConfig& cfg = {});

/// A hit as fa query --json and the operator service list it: segment, score, voxels,
/// centroid and box in W, pixels, submap, its anchor keyframe, the merged (submap, segment).
nlohmann::json hitJson(const SubmapHit& h, const submap::SubmapManager& submaps);

/// The merged mesh of all submaps (in W) coloured by activation, one heat range for all.
map::Mesh activationMesh(const submap::SubmapManager& submaps, const std::vector<std::vector<float>>& activation);

}  // namespace fa::query
