#include "fa/bench/demo_report.hpp"

#include "fa/core/progress.hpp"

#include <algorithm>
#include <cstdio>
#include <map>

#include <fmt/format.h>
#include <tsl/robin_map.h>

#include "fa/core/image_io.hpp"
#include "fa/pipeline/map_folder.hpp"
#include "fa/core/voxel_key.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/eval/map_eval.hpp"
#include "fa/features/encoders.hpp"
#include "fa/map/mesher.hpp"
#include "fa/query/query.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::pipeline {

namespace {

nlohmann::json medians(const MapBuildResult& r) {
  nlohmann::json j;
  for (const auto& [stage, ms] : r.timing_ms) j[stage]["median"] = median(ms);
  return j;
}

/// The ground-truth instance under a segment's voxels: majority over its occupied voxels of
/// the instance of the GT surface points in the same or a neighbouring voxel.
class GtLookup {
 public:
  GtLookup(const eval::LabelledPoints& gt, double voxel) : gt_(gt), v_(voxel) {
    for (std::size_t i = 0; i < gt.xyz.size(); ++i) cells_[key(gt.xyz[i].cast<double>())].push_back(std::uint32_t(i));
  }
  /// Most frequent instance among the GT points near the points (0 when none).
  int instanceNear(const std::vector<Vec3>& points) const {
    std::map<int, int> votes;
    for (const auto& p : points) {
      const Eigen::Vector3i c = cell(p);
      int best = -1;
      double best_d = 1e9;
      for (int dz = -1; dz <= 1; ++dz)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx) {
            const auto it = cells_.find(packVoxelKey(c + Eigen::Vector3i(dx, dy, dz)));
            if (it == cells_.end()) continue;
            for (auto i : it->second) {
              const double d = (gt_.xyz[i].cast<double>() - p).squaredNorm();
              if (d < best_d) best_d = d, best = int(i);
            }
          }
      if (best >= 0 && !gt_.instance.empty()) ++votes[gt_.instance[std::size_t(best)]];
    }
    int inst = 0, n = 0;
    for (auto [k, c] : votes)
      if (c > n) inst = k, n = c;
    return inst;
  }

 private:
  Eigen::Vector3i cell(const Vec3& p) const {
    return {int(std::floor(p.x() / v_)), int(std::floor(p.y() / v_)), int(std::floor(p.z() / v_))};
  }
  std::uint64_t key(const Vec3& p) const { return packVoxelKey(cell(p)); }
  const eval::LabelledPoints& gt_;
  double v_;
  tsl::robin_map<std::uint64_t, std::vector<std::uint32_t>, VoxelKeyHash> cells_;
};

/// Occupied voxel centres of the given segment ids.
std::map<std::uint32_t, std::vector<Vec3>> segmentVoxels(const map::OccupancyMap& m, const std::vector<std::uint32_t>& ids) {
  std::map<std::uint32_t, std::vector<Vec3>> out;
  for (auto id : ids) out[id];
  m.forEachOccupiedCell([&](const Vec3& lo, double edge, const map::VoxelData& d) {
    const auto it = out.find(d.segment);
    if (it != out.end()) it->second.push_back(lo + Vec3::Constant(0.5 * edge));
  });
  return out;
}

}  // namespace

nlohmann::json runSemanticDemo(const std::filesystem::path& scene, const std::filesystem::path& out,
                               const map::MapConfig& map_cfg, const SemanticConfig& sem, const DemoOptions& opts) {
  namespace fs = std::filesystem;
  fs::create_directories(out);
  const auto ds = dataset::openDataset(scene);
  const auto gt_tables = dataset::openGroundTruth(*ds);
  MapBuildOptions mo;
  mo.every = opts.every;
  mo.segmenter = "sim";
  mo.encoder = "sim";
  std::printf("FindAnything demo: mapping %s with the sim segmenter and encoder (every %zu-th frame)\n",
              scene.string().c_str(), opts.every);
  const auto main = buildMap(*ds, map_cfg, mo, sem);
  const std::size_t peak_rss = peakRssBytes();
  writeMapOutputs(main, *ds, out / "map");
  const auto gt = eval::datasetGroundTruth(scene, map_cfg.voxel_size);
  auto text = features::makeTextEncoder("sim", sem.sim_encoder, &gt_tables->tables());
  eval::MapEvalOptions eo;
  const auto class_text = eval::classText(gt, *text, eo);
  const auto main_eval = eval::evaluateSegmentMap(main.map(), main.segments(), gt, class_text, eo, scene.filename().string());
  const auto& res = main_eval.result;
  nlohmann::json report;
  report["scene"] = scene.string();
  report["frames"] = main.frames;
  report["image"] = {{"width", ds->camera().width}, {"height", ds->camera().height}};
  report["config"] = {{"voxel_size_m", map_cfg.voxel_size}, {"far_plane_m", map_cfg.far_plane},
                      {"threads", map_cfg.threads}, {"every", opts.every}, {"segmenter", "sim"}, {"encoder", "sim"},
                      {"feature_storage", sem.fusion.storage}, {"sampling", sem.fusion.sampling}};
  report["semantic"] = main_eval.toJson();
  report["timing_ms"] = medians(main);
  report["memory"] = {{"map_bytes", main.map().memoryBytes()},
                      {"segment_table_bytes", main.segments().memoryBytes()},
                      {"segment_feature_bytes", main.segments().featureBytes()},
                      {"peak_rss_bytes", peak_rss}};
  report["segments"] = main.segments().size();
  writeFileAtomic(out / "semantic.md", res.toMarkdownTable() + "\n");
  // Ablations on the same frames.
  if (opts.ablations) {
    auto ablate = [&](const std::string& name, SemanticConfig s, bool dense) {
      std::printf("FindAnything demo: ablation %s\n", name.c_str());
      MapBuildOptions o = mo;
      o.dense_baseline = dense;
      const auto r = buildMap(*ds, map_cfg, o, s);
      nlohmann::json j;
      if (dense) {
        j = eval::evaluateDenseMap(*r.dense, r.map(), gt, class_text, eo, scene.filename().string()).toJson();
        j["feature_bytes"] = r.dense->memoryBytes();
        j["voxels"] = r.dense->size();
        report["memory"]["dense_baseline_bytes"] = r.dense->memoryBytes();
      } else {
        j = eval::evaluateSegmentMap(r.map(), r.segments(), gt, class_text, eo, scene.filename().string()).toJson();
        j["segments"] = r.segments().size();
      }
      report["ablations"][name] = j;
    };
    SemanticConfig nf = sem;
    nf.fusion.fuse = false;
    ablate("no_fusion", nf, false);
    SemanticConfig no = sem;
    no.tracking.prefer_smallest = false;
    ablate("no_oversegmentation", no, false);
    ablate("dense_baseline", sem, true);
  }
  // Queries: top segments with the ground truth under them, activation pictures and meshes.
  const GtLookup lookup(gt, map_cfg.voxel_size);
  const auto mesh = map::extractMesh(main.map());
  const auto templates = eval::imagenetTemplates();
  const auto& tables = gt_tables->tables();
  for (const auto& qtext : opts.queries) {
    const auto q = query::embedQuery(*text, qtext, templates);
    const auto act = query::activations(main.segments(), q);
    const auto hits = query::topK(main.segments(), act, opts.top);
    std::vector<std::uint32_t> ids;
    for (const auto& h : hits) ids.push_back(h.segment.id);
    const auto voxels = segmentVoxels(main.map(), ids);
    nlohmann::json jq;
    jq["text"] = qtext;
    std::string slug = qtext;
    std::replace(slug.begin(), slug.end(), ' ', '_');
    for (const auto& h : hits) {
      const int inst = lookup.instanceNear(voxels.at(h.segment.id));
      const int cls = tables.classOf(inst);
      const int room = inst > 0 && std::size_t(inst) < tables.instance_room.size() ? tables.instance_room[std::size_t(inst)] : 0;
      nlohmann::json t;
      t["segment"] = h.segment.id;
      t["score"] = h.score;
      t["voxels"] = h.segment.voxels;
      t["centroid"] = {h.segment.centroid_K.x(), h.segment.centroid_K.y(), h.segment.centroid_K.z()};
      t["gt_instance"] = inst;
      t["gt_class"] = tables.className(cls);
      t["gt_room"] = room > 0 && std::size_t(room) < tables.room_names.size() ? tables.room_names[std::size_t(room)] : "";
      t["gt_room_type"] = room > 0 && std::size_t(room) < tables.room_types.size() ? tables.room_types[std::size_t(room)] : "";
      jq["top"].push_back(t);
    }
    const auto amesh = query::activationMesh(mesh, main.segments(), act);
    map::writeMeshPly(amesh, out / ("query_" + slug + ".ply"));
    viz::writeMeshOverviewPng(amesh, main.up_W, out / ("query_" + slug + ".png"));
    jq["png"] = "query_" + slug + ".png";
    jq["ply"] = "query_" + slug + ".ply";
    report["queries"].push_back(jq);
  }
  writeFileAtomic(out / "report.json", report.dump(2) + "\n");
  // report.md: the summary a person reads.
  std::string md = "# FindAnything demo report\n\n";
  md += fmt::format("Scene `{}`, {} frames ({}x{}), voxel {} m, range {} m, {} thread(s), sim segmenter and encoder, "
                    "protocol findanything.\n\n",
                    scene.string(), main.frames, ds->camera().width, ds->camera().height, map_cfg.voxel_size,
                    map_cfg.far_plane, map_cfg.threads);
  md += "| run | mAcc | f-mIoU | feature memory |\n|---|---:|---:|---:|\n";
  md += fmt::format("| full fusion | {:.2f} | {:.2f} | {:.2f} MiB |\n", res.mAcc, res.fmIoU,
                    main.segments().featureBytes() / 1048576.0);
  if (report.contains("ablations"))
    for (const auto& [name, j] : report["ablations"].items())
      md += fmt::format("| {} | {:.2f} | {:.2f} | {} |\n", name, j["mAcc"].get<double>(), j["fmIoU"].get<double>(),
                        j.contains("feature_bytes") ? fmt::format("{:.2f} MiB", j["feature_bytes"].get<double>() / 1048576.0) : "");
  md += "\n| stage | median ms per frame |\n|---|---:|\n";
  for (const auto& [stage, j] : report["timing_ms"].items())
    md += fmt::format("| {}{} | {:.2f} |\n", stage, stage == "geometry" ? fmt::format(" (every {}th frame)", sem.fusion.geometry_every) : "",
                      j["median"].get<double>());
  md += "\n## Queries\n";
  for (const auto& q : report["queries"]) {
    md += fmt::format("\n### \"{}\" ({})\n\n| rank | segment | score | GT class | GT room |\n|---|---:|---:|---|---|\n",
                      q["text"].get<std::string>(), q["png"].get<std::string>());
    int rank = 1;
    for (const auto& t : q["top"])
      md += fmt::format("| {} | {} | {:.3f} | {} | {} |\n", rank++, t["segment"].get<std::uint32_t>(), t["score"].get<double>(),
                        t["gt_class"].get<std::string>(), t["gt_room"].get<std::string>());
  }
  md += "\n## Per-class accuracy (full fusion)\n\n" + res.toMarkdownTable() + "\n";
  writeFileAtomic(out / "report.md", md);
  return report;
}

}  // namespace fa::pipeline
