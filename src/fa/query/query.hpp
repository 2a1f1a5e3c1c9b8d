#pragma once
// Step 6 of the pipeline: natural-language queries against the segment table. A query is
// embedded with prompt templates (each filled, embedded and normalised; averaged; normalised
// again), compared by cosine similarity with every segment's normalised mean feature, and
// the best segments are returned with where they are (centroid, bounding box, voxels).
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "fa/features/encoder.hpp"
#include "fa/features/segment_table.hpp"
#include "fa/map/mesher.hpp"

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

}  // namespace fa::query
