// fa bench integrate DATASET [--vs octomap|none] [--frames N] [--json FILE] [--threads T]:
// our occupancy map against OctoMap on the same frames, interleaved per frame.
// fa bench submaps DATASET [--frames N] [--json FILE]: the submap ablation with SLAM poses
// (pipeline/submap_ablation.hpp).
// fa bench snapshots DATASET [--every N] [--frames N] [--json FILE]: the cost of readers while
// mapping: the same frames mapped without and with snapshots, a reader thread querying and
// re-meshing the changed blocks of every new snapshot.
#include <atomic>
#include <chrono>
#include <cstdio>
#include <thread>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core/utility.hpp>

#include "app.hpp"
#include "fa/bench/explore_bench.hpp"
#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include "fa/bench/integration_bench.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/features/encoders.hpp"
#include "fa/map/mesher.hpp"
#include "fa/pipeline/semantic_mapper.hpp"
#include "fa/bench/submap_ablation.hpp"
#include "fa/query/query.hpp"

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

struct BenchSnapshotsOptions {
  std::string dataset, json, query = "chair";
  std::size_t frames = 0, every = 1;
  int snapshot_every = 1;
  ConfigOptions config;
};

void runBenchSnapshots(Settings& s, const BenchSnapshotsOptions& o) {
  resolveConfig(s, o.config, dataset::detectFormat(o.dataset));
  printConfig(s, o.config);
  const auto ds = dataset::openDataset(o.dataset, s.dataset);
  const auto gt = dataset::openGroundTruth(*ds);
  if (!gt) throw InputError(ds->root(), "fa bench snapshots maps with the sim backends: it needs a dataset with labels (fa sim)");
  auto text = features::makeTextEncoder("sim", s.semantic.sim_encoder, &gt->tables());
  const std::vector<float> q = text->embed(o.query);
  pipeline::MapBuildOptions mo;
  mo.segmenter = "sim", mo.encoder = "sim", mo.max_frames = o.frames, mo.every = o.every, mo.progress = !o.config.quiet;
  // 1. Without snapshots: the integration cost to compare with.
  pipeline::SemanticConfig sem = s.semantic;
  sem.pipeline.snapshot_every = 0;
  const auto plain = pipeline::buildMap(*ds, s.map, mo, sem);
  // 2. With a snapshot every n frames and a reader on each new one.
  sem.pipeline.snapshot_every = o.snapshot_every;
  std::atomic<bool> stop{false};
  std::thread reader;
  std::vector<double> query_ms, mesh_ms, block_counts;
  std::size_t extra_bytes_max = 0;
  mo.on_mapper = [&](pipeline::SemanticMapper* mapper) {
    if (!mapper) {
      stop = true;
      reader.join();
      return;
    }
    reader = std::thread([&, mapper] {
      std::uint64_t seen = 0;
      while (!stop) {
        const auto snap = mapper->latest();
        if (!snap || snap->version == seen) {
          std::this_thread::sleep_for(std::chrono::microseconds(200));
          continue;
        }
        seen = snap->version;
        auto t0 = std::chrono::steady_clock::now();
        const auto act = query::activations(*snap->submaps, q);
        (void)query::searchSubmaps(*snap->submaps, act, 5, s.query);
        auto t1 = std::chrono::steady_clock::now();
        std::size_t blocks = 0, extra = 0;
        for (const std::size_t i : snap->changes.changed) {
          const auto& sm = snap->submaps->submap(i);
          const auto parts = map::extractBlockMeshes(sm.map, snap->meshBlocks(i));
          blocks += parts.size();
          // What this snapshot keeps apart from the live map: the writer copies it (copy-on-write)
          // at its next integration into that submap.
          extra += sm.map.memoryBytes() + sm.segments.memoryBytes();
        }
        auto t2 = std::chrono::steady_clock::now();
        query_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
        mesh_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
        block_counts.push_back(double(blocks));
        extra_bytes_max = std::max(extra_bytes_max, extra);
      }
    });
  };
  const auto live = pipeline::buildMap(*ds, s.map, mo, sem);
  using pipeline::median;
  auto med = [](const pipeline::MapBuildResult& r, const char* k) {
    return r.timing_ms.count(k) ? median(r.timing_ms.at(k)) : 0.0;
  };
  std::printf("%s", fmt::format("snapshots of {} ({} frames, {}x{}, voxel {} m, range {} m, {} thread(s), {}):\n"
                                "  integration median {:.2f} ms without snapshots, {:.2f} ms with one every {} frame(s) "
                                "(the copy-on-write copy of the changed submap is paid here)\n"
                                "  publish median {:.3f} ms ({} snapshots); largest copy held by one snapshot {:.2f} MiB (map {:.2f} MiB)\n"
                                "  reader: query \"{}\" median {:.2f} ms ({} snapshots read), re-mesh of the changed blocks median {:.2f} ms "
                                "({:.0f} blocks)\n",
                                o.dataset, live.frames, ds->camera().width, ds->camera().height, s.map.voxel_size, s.map.far_plane,
                                s.map.threads, FA_BUILD_TYPE, med(plain, "integrate"), med(live, "integrate"), o.snapshot_every,
                                med(live, "publish"), live.snapshots, extra_bytes_max / 1048576.0, live.submaps.mapBytes() / 1048576.0,
                                o.query, median(query_ms), query_ms.size(), median(mesh_ms), median(block_counts))
                        .c_str());
  if (o.json.empty()) return;
  nlohmann::json j;
  j["dataset"] = o.dataset;
  j["frames"] = live.frames;
  j["width"] = ds->camera().width, j["height"] = ds->camera().height;
  j["voxel_size_m"] = s.map.voxel_size, j["far_plane_m"] = s.map.far_plane, j["threads"] = s.map.threads;
  j["snapshot_every"] = o.snapshot_every;
  j["integrate_ms_median_without"] = med(plain, "integrate");
  j["integrate_ms_median_with"] = med(live, "integrate");
  j["publish_ms_median"] = med(live, "publish");
  j["snapshots"] = live.snapshots;
  j["snapshot_copy_bytes_max"] = extra_bytes_max;
  j["map_bytes"] = live.submaps.mapBytes();
  j["reader_query_ms_median"] = median(query_ms);
  j["reader_snapshots"] = query_ms.size();
  j["reader_remesh_ms_median"] = median(mesh_ms);
  writeFileAtomic(o.json, j.dump(2) + "\n");
  std::printf("  wrote %s\n", o.json.c_str());
}

}  // namespace

struct BenchExploreOptions {
  bench::ExploreBenchOptions o;
  std::vector<std::string> sets;
};

void runBenchExplore(const BenchExploreOptions& b) {
  bench::ExploreBenchOptions o = b.o;
  o.exe = std::filesystem::read_symlink("/proc/self/exe");
  for (const auto& kv : b.sets) o.extra_args.insert(o.extra_args.end(), {"--set", kv});
  const auto s = bench::runExploreBench(o);
  std::printf("%s", fmt::format("bench explore {}: {} runs ({} failed), {} min each, {} at a time\n", o.scene.string(), s["runs"].size(),
                                s["failed_runs"].size(), o.minutes, o.jobs)
                        .c_str());
  for (const auto& [planner, m] : s["planners"].items())
    std::printf("%s", fmt::format("  {:<22} explored {:>6.1f} m3 (median), coverage {:>5.1f} %, collisions {}, planning {:.1f} ms median, "
                                  "frontier {:.2f} ms per frame, {:.1f}x real time\n",
                                  planner, m["explored_m3"]["median"].get<double>(), 100 * m["coverage"]["median"].get<double>(),
                                  m["collisions"].get<double>(), m["planning_ms_median"]["median"].get<double>(),
                                  m["frontier_ms_median"]["median"].get<double>(), m["realtime_factor"]["median"].get<double>())
                          .c_str());
  for (const auto& [planner, m] : s["planners"].items())
    if (m.contains("ate_rmse_m"))
      std::printf("%s", fmt::format("  {:<22} SLAM in the loop: ATE {:.3f} m median ({:.3f}-{:.3f}), {:.0f} frames lost (median)\n", planner,
                                    m["ate_rmse_m"]["median"].get<double>(), m["ate_rmse_m"]["p10"].get<double>(),
                                    m["ate_rmse_m"]["p90"].get<double>(), m["frames_lost"]["median"].get<double>())
                            .c_str());
  for (const auto& [planner, per] : s["targets"].items())
    for (const auto& [q, m] : per.items()) {
      auto med = [&](const char* k) { return m.contains(k) && !m[k]["median"].is_null() ? fmt::format("{:.3g}", m[k]["median"].get<double>()) : std::string("-"); };
      std::printf("%s", fmt::format("  {:<18} '{}': completeness {} % (p10 {}), RMSE {} m, first seen {} s (seen in {} runs)\n", planner, q,
                                    med("completeness"),
                                    m.contains("completeness") && !m["completeness"]["p10"].is_null() ? fmt::format("{:.3g}", m["completeness"]["p10"].get<double>()) : "-",
                                    med("rmse_m"), med("first_seen_s"), m["seen"].get<double>())
                            .c_str());
    }
  std::printf("  wrote %s/bench_explore.json, targets.png, volume.png, topdown.png\n", o.out.c_str());
}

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

  auto sn = std::make_shared<BenchSnapshotsOptions>();
  auto* snap = bench->add_subcommand("snapshots",
                                     "readers while mapping: integration without and with snapshots, publish cost, a reader's query and "
                                     "per-block re-mesh latency");
  snap->add_option("dataset", sn->dataset, "a dataset with labels (fa sim): mapped with the sim backends")->required();
  snap->add_option("--frames", sn->frames, "the first N frames (0 = all)")->capture_default_str();
  snap->add_option("--every", sn->every, "map every n-th frame")->capture_default_str();
  snap->add_option("--snapshot-every", sn->snapshot_every, "a snapshot every n frames")->capture_default_str()->check(CLI::PositiveNumber);
  snap->add_option("--query", sn->query, "the reader's query text")->capture_default_str();
  snap->add_option("--json", sn->json, "also write the results as JSON to FILE (atomically)");
  addConfigOptions(snap, sn->config);
  snap->callback([&s, sn] { runBenchSnapshots(s, *sn); });

  auto ex = std::make_shared<BenchExploreOptions>();
  auto* exc = bench->add_subcommand("explore",
                                    "exploration planners side by side (semantic per query, geometric, nearest-frontier): completeness and "
                                    "accuracy of the queried targets, explored volume, costs; missions as child processes");
  exc->add_option("scene", ex->o.scene, "scene folder written by fa sim")->required();
  exc->add_option("--out", ex->o.out, "output folder (runs/, bench_explore.json, PNGs); a rerun resumes")->required();
  exc->add_option("--query", ex->o.queries, "targets (each queried by the semantic planner, scored for all)")->capture_default_str();
  exc->add_option("--runs", ex->o.runs, "runs per planner (and per query for the semantic planner)")->capture_default_str();
  exc->add_option("--nf-runs", ex->o.nf_runs, "nearest-frontier runs")->capture_default_str();
  exc->add_option("--minutes", ex->o.minutes, "mission length (sim time)")->capture_default_str();
  exc->add_option("--jobs", ex->o.jobs, "missions at a time (one per core)")->capture_default_str();
  exc->add_option("--seed", ex->o.seed0, "seed of the first run (run k: seed + k)")->capture_default_str();
  exc->add_option("--poses", ex->o.poses, "gt, or slam (the SLAM in the loop; its ATE reported per planner)")
      ->check(CLI::IsMember({"gt", "slam"}))
      ->capture_default_str();
  exc->add_option("--set", ex->sets, "key=value passed to every mission");
  exc->callback([ex] { runBenchExplore(*ex); });
}

}  // namespace fa::app
