#pragma once
// The `efficientsam` segmenter: EfficientSAM (ViT-Ti or ViT-S) scripted with TorchScript, run
// with libtorch in "segment everything" mode (contract in ../shared/docs/models.md): the image
// is embedded once, a grid of single-point prompts is decoded in one call at low resolution,
// and everything.hpp turns the logits into masks. libtorch stays behind this header: only
// efficientsam_segmenter.cpp includes it.
//
// Model methods: get_image_embeddings(images (B,3,H,W) float RGB in [0,1]) -> (B,C,h,w);
// predict_masks(embeddings, points (B,Q,P,2) float pixels (x, y), labels (B,Q,P) int64
// (1 = foreground), multimask: bool, input_h, input_w, output_h, output_w) -> (mask logits
// (B,Q,3,output_h,output_w), predicted IoU (B,Q,3)). Checked at load on a dummy frame, which
// also warms the model up.
#include <filesystem>
#include <memory>

#include "fa/segments/everything.hpp"
#include "fa/segments/segmenter.hpp"

namespace fa::segments {

/// Loads the model of cfg (models/model); throws fa::InputError naming the file when it is
/// missing or does not meet the contract. probe_width x probe_height is the frame size of
/// the load-time check.
std::unique_ptr<Segmenter> makeEfficientSamSegmenter(const EfficientSamConfig& cfg, int probe_width = 640,
                                                     int probe_height = 480);

/// Writes a tiny model that meets the contract as dir/efficientsam.pt (torch::jit::Module::
/// define, no Python): embeddings are a per-pixel linear map of the colour pooled to 64x64;
/// each prompt's three candidates are discs of three radii around the point (steep logits,
/// so that they pass the stability filter) with fixed predicted IoUs, the middle one best.
void writeTinyEfficientSamModel(const std::filesystem::path& dir, std::uint64_t seed = 0);

}  // namespace fa::segments
