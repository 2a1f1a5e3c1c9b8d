#pragma once
// Choosing a segmenter by name, and the mask helpers the backends share.
//
//   sim    simulation from ground-truth labels (sim_segmenter.hpp); needs the dataset's tables
//   graph  Felzenszwalb-Huttenlocher graph segmentation of colour (+ depth) (graph_segmenter.hpp)
//   efficientsam  EfficientSAM "segment everything" through libtorch (efficientsam_segmenter.hpp)
#include <memory>
#include <string>
#include <vector>

#include "fa/dataset/ground_truth.hpp"
#include "fa/segments/everything.hpp"
#include "fa/segments/graph_segmenter.hpp"
#include "fa/segments/segmenter.hpp"
#include "fa/segments/sim_segmenter.hpp"

namespace fa::segments {

/// The names makeSegmenter accepts, in the order they are listed in errors.
const std::vector<std::string>& segmenterNames();

/// The segmenter called `name`, configured from the struct of its kind. `gt` is the
/// dataset's ground-truth tables (nullptr when it has none); only "sim" reads it and copies
/// what it needs. Throws std::invalid_argument for an unknown name (listing the valid
/// ones), for "sim" without ground truth, and for a config out of range.
std::unique_ptr<Segmenter> makeSegmenter(const std::string& name, const SimSegmenterConfig& sim,
                                         const GraphSegmenterConfig& graph, const dataset::GroundTruthTables* gt,
                                         const EfficientSamConfig& efficientsam = {});

/// Intersection over union of two masks of the same image (0 when their boxes are disjoint).
double maskIoU(const Mask& a, const Mask& b);

/// Greedy non-maximum suppression, as eSAM's post-processing: sorts `masks` by score
/// (highest first; ties: larger area, then box position) and drops every mask whose IoU with
/// a kept one exceeds `iou_threshold`. O(n^2) box tests, mask IoU only where boxes overlap.
void nonMaxSuppression(std::vector<Mask>& masks, double iou_threshold);

}  // namespace fa::segments
