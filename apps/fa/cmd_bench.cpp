// fa bench integrate DATASET [--vs octomap|none] [--frames N] [--json FILE] [--threads T]:
// our occupancy map against OctoMap on the same frames, interleaved per frame.
// fa bench submaps DATASET [--frames N] [--json FILE]: the submap ablation with SLAM poses
// (pipeline/submap_ablation.hpp).
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core/utility.hpp>

#include "app.hpp"
#include "fa/core/image_io.hpp"
#include "fa/eval/integration_bench.hpp"
#include "fa/pipeline/submap_ablation.hpp"

namespace fa::app {

namespace {

struct BenchIntegrateOptions {
  std::string dataset;
  std::string vs = "octomap";
  std::size_t frames = 0;
  std::string json;
  std::optional<int> threads;
  ConfigOptions config;
};

void runBenchIntegrate(Settings& s, const BenchIntegrateOptions& opts) {
  if (opts.threads) s.map.threads = *opts.threads;
  // The preset is the format's own config/<format>.yaml, as for fa info.
  const std::string format = dataset::detectFormat(opts.dataset);
  resolveConfig(s, opts.config, format);
  printConfig(s, opts.config);
  const auto ds = dataset::openDataset(opts.dataset, s.dataset);
  eval::IntegrationBenchOptions bench;
  bench.peer = eval::parseBenchPeer(opts.vs);
  bench.max_frames = opts.frames;
  const auto result = eval::runIntegrationBench(*ds, s.map, bench);
  std::fputs(eval::formatTable(result).c_str(), stdout);
  if (!opts.json.empty()) {
    eval::writeJson(result, opts.json);
    std::printf("  wrote %s\n", opts.json.c_str());
  }
}

struct BenchSubmapsOptions {
  std::string dataset, json;
  std::size_t frames = 0;
  ConfigOptions config;
};

void runBenchSubmaps(Settings& s, const BenchSubmapsOptions& o) {
  resolveConfig(s, o.config, dataset::detectFormat(o.dataset));
  printConfig(s, o.config);
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  cv::setNumThreads(1);  // the SLAM's stated cost is one core's
  pipeline::SubmapAblationOptions opt;
  opt.max_frames = o.frames;
  opt.progress = !o.config.quiet;
  const auto r = pipeline::runSubmapAblation(*ds, s.map, s.submap, slamSettings(s), opt);
  std::fputs(r.toMarkdown().c_str(), stdout);
  if (!o.json.empty()) {
    writeFileAtomic(o.json, r.toJson().dump(2) + "\n");
    std::printf("  wrote %s\n", o.json.c_str());
  }
}

}  // namespace

void registerBench(CLI::App& app, Settings& s) {
  auto* bench = app.add_subcommand("bench", "benchmarks against peer systems");
  bench->require_subcommand(1);

  auto opts = std::make_shared<BenchIntegrateOptions>();
  auto* cmd = bench->add_subcommand(
      "integrate", "integration time and memory of our occupancy map vs OctoMap, same frames, poses, resolution, range");
  cmd->add_option("dataset", opts->dataset, "dataset folder (ground-truth poses are used)")->required();
  cmd->add_option("--vs", opts->vs, "peer: octomap (default and discretized insertion) or none")
      ->check(CLI::IsMember({"octomap", "none"}))
      ->capture_default_str();
  cmd->add_option("--frames", opts->frames, "integrate the first N frames (0 = all)")->capture_default_str();
  cmd->add_option("--json", opts->json, "also write the results as JSON to FILE (atomically)");
  cmd->add_option("--threads", opts->threads, "block-update threads of our map (map.threads; 0 = all cores)")
      ->check(CLI::NonNegativeNumber);
  addConfigOptions(cmd, opts->config);
  cmd->callback([&s, opts] { runBenchIntegrate(s, *opts); });

  auto so = std::make_shared<BenchSubmapsOptions>();
  auto* sub = bench->add_subcommand("submaps",
                                    "submaps vs one monolithic map with SLAM poses (loop closure on): f-mIoU after Sim(3) "
                                    "alignment, ground-truth instances as segments");
  sub->add_option("dataset", so->dataset, "a synthetic scene (fa sim): poses, instance images, labelled points")->required();
  sub->add_option("--frames", so->frames, "the first N frames (0 = all)")->capture_default_str();
  sub->add_option("--json", so->json, "also write the results as JSON to FILE (atomically)");
  addConfigOptions(sub, so->config);
  sub->callback([&s, so] { runBenchSubmaps(s, *so); });
}

}  // namespace fa::app
