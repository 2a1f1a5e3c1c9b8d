#pragma once
// Image and text encoders chosen by name (the `features.encoder` setting of the pipeline).
//   sim   simulation backend: CLIP imitated from ground-truth labels (sim_encoder.hpp)
//   none  no features, geometry only (image side only)
#include <memory>
#include <string>
#include <vector>

#include "fa/dataset/ground_truth.hpp"
#include "fa/features/clip_encoder.hpp"
#include "fa/features/encoder.hpp"
#include "fa/features/sim_encoder.hpp"

namespace fa::features {

/// The valid image-encoder names: {"sim", "none"}.
std::vector<std::string> imageEncoderNames();
/// The valid text-encoder names: {"sim"}.
std::vector<std::string> textEncoderNames();

/// The image encoder `name`. "sim" needs `gt` (the dataset's label tables; it copies what it
/// uses). Throws std::invalid_argument for an unknown name (listing the valid ones) or for
/// "sim" without ground truth.
std::unique_ptr<ImageEncoder> makeImageEncoder(const std::string& name, const SimEncoderConfig& sim,
                                               const dataset::GroundTruthTables* gt, const ClipConfig& clip = {});

/// The text encoder matching image encoder `name`. "sim" uses `gt` (optional) to know the
/// dataset's class, part and room names. Throws std::invalid_argument for "none" (it has no
/// text side) and for unknown names.
std::unique_ptr<TextEncoder> makeTextEncoder(const std::string& name, const SimEncoderConfig& sim,
                                             const dataset::GroundTruthTables* gt, const ClipConfig& clip = {});

/// The names the sim vocabulary knows: the built-in ones plus, with `gt`, the dataset's class,
/// part ("chair seat") and room-type names; normalised, sorted, unique.
std::vector<std::string> simKnownNames(const dataset::GroundTruthTables* gt = nullptr);

}  // namespace fa::features
