#include "fa/features/encoders.hpp"

#include <set>
#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "fa/features/none_encoder.hpp"
#include "fa/features/sim_vocabulary.hpp"

namespace fa::features {

std::vector<std::string> imageEncoderNames() { return {"sim", "clip", "none"}; }
std::vector<std::string> textEncoderNames() { return {"sim", "clip"}; }

std::unique_ptr<ImageEncoder> makeImageEncoder(const std::string& name, const SimEncoderConfig& sim,
                                               const dataset::GroundTruthTables* gt, const ClipConfig& clip) {
  if (name == "none") return std::make_unique<NoneImageEncoder>();
  if (name == "clip") return makeClipImageEncoder(clip);
  if (name == "sim") {
    if (!gt)
      throw std::invalid_argument(
          "image encoder 'sim' needs the dataset's ground-truth labels (a synthetic or replica-sem dataset); "
          "this dataset has none: use 'none' (geometry only)");
    return std::make_unique<SimImageEncoder>(sim, *gt);
  }
  throw std::invalid_argument(
      fmt::format("unknown image encoder '{}' (valid: {})", name, fmt::join(imageEncoderNames(), ", ")));
}

std::unique_ptr<TextEncoder> makeTextEncoder(const std::string& name, const SimEncoderConfig& sim,
                                             const dataset::GroundTruthTables* gt, const ClipConfig& clip) {
  if (name == "sim") return std::make_unique<SimTextEncoder>(sim, gt);
  if (name == "clip") return makeClipTextEncoder(clip);
  if (name == "none")
    throw std::invalid_argument(fmt::format("encoder 'none' has no text encoder: it makes no features to query "
                                            "(valid text encoders: {})",
                                            fmt::join(textEncoderNames(), ", ")));
  throw std::invalid_argument(
      fmt::format("unknown text encoder '{}' (valid: {})", name, fmt::join(textEncoderNames(), ", ")));
}

std::vector<std::string> simKnownNames(const dataset::GroundTruthTables* gt) {
  const auto builtin = builtinSimNames();
  std::set<std::string> s(builtin.begin(), builtin.end());
  if (gt)
    for (auto& n : datasetSimNames(*gt)) s.insert(std::move(n));
  return {s.begin(), s.end()};
}

}  // namespace fa::features
