#pragma once
// The end-to-end job behind `make demo`: map a synthetic scene with the simulation backends,
// score it with the default protocol, run the ablations (no fusion, no over-segmentation)
// and the dense per-voxel baseline on the same frames, answer a few queries, and write
// report.json, report.md, activation pictures (PNG) and meshes (PLY).
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/map/map_config.hpp"
#include "fa/pipeline/map_builder.hpp"

namespace fa::pipeline {

struct DemoOptions {
  std::size_t every = 2;  ///< use every n-th frame of the scene (all runs use the same frames)
  std::vector<std::string> queries = {"fire extinguisher", "exit sign", "kitchen", "chair seat"};
  std::size_t top = 5;
  bool ablations = true;  ///< also run no_fusion, no_oversegmentation and the dense baseline
};

/// Runs the job on the scene folder (written by fa sim) and writes everything into out.
/// Returns report.json's content.
nlohmann::json runSemanticDemo(const std::filesystem::path& scene, const std::filesystem::path& out,
                               const map::MapConfig& map_cfg, const SemanticConfig& sem, const DemoOptions& opts);

}  // namespace fa::pipeline
