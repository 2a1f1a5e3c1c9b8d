#include "fa/eval/map_eval.hpp"

#include <cmath>
#include <stdexcept>
#include <unordered_set>

#include "fa/core/error.hpp"
#include "fa/core/voxel_key.hpp"
#include "fa/dataset/dataset.hpp"
#include "fa/map/mesher.hpp"

namespace fa::eval {

LabelledPoints datasetGroundTruth(const std::filesystem::path& dir, double voxel_size) {
  if (std::filesystem::exists(dir / "gt_points.ply")) return syntheticGroundTruth(dir);
  BackProjectOptions o;
  o.voxel_size = voxel_size;
  return backProjectGroundTruth(dir, o);
}

FeatureMatrix classText(const LabelledPoints& gt, features::TextEncoder& text, const MapEvalOptions& opt) {
  const auto templates = opt.protocol == "rayfronts" ? imagenetTemplates() : std::vector<std::string>{opt.prompt};
  return embedClasses(gt.class_names, templates, [&](const std::string& s) { return text.embed(s); });
}

namespace {

SemanticResult run(const SegmentedPoints& pred, const LabelledPoints& gt, const FeatureMatrix& class_text,
                   const MapEvalOptions& opt, double voxel_size, const std::string& scene) {
  if (opt.protocol == "findanything") return evaluateFindAnything(pred, gt, class_text, {}, scene);
  if (opt.protocol == "rayfronts") {
    const auto gt_voxels = voxeliseMajority(gt, voxel_size, rayFrontsIgnoredClasses());
    return evaluateRayFronts(pred, gt_voxels, class_text, {}, scene);
  }
  throw std::invalid_argument("unknown protocol '" + opt.protocol + "' (valid: findanything, rayfronts)");
}

}  // namespace

nlohmann::json MapEvalResult::toJson() const {
  auto j = result.toJson(true);
  j["predicted"] = predicted;
  j["unlabelled"] = unlabelled;
  return j;
}

namespace {

/// One map to score: its octree, its segment table and the similarity from its frame K to
/// the ground truth's (point_gt = S_gt_K point_K).
struct MapPart {
  const map::OccupancyMap* map = nullptr;
  const features::SegmentTable* table = nullptr;
  Eigen::Matrix4d S_gt_K = Eigen::Matrix4d::Identity();
  std::size_t submap = 0;
};

/// Every part's points in the ground truth's frame, labelled by the row of their segment in
/// the parts' stacked feature matrix. Under rayfronts, a voxel (of the ground-truth frame's
/// grid) seen by several parts is counted once, for the first part.
MapEvalResult evaluateParts(const std::vector<MapPart>& parts, const LabelledPoints& gt, const FeatureMatrix& class_text,
                            const MapEvalOptions& opt, const std::string& scene, const IdFeatures* by_id = nullptr) {
  if (parts.empty() || (!by_id && parts.front().table->dim() == 0))
    throw std::invalid_argument("the map has no features (built with --encoder none): nothing to evaluate");
  SegmentedPoints pred;
  MapEvalResult out;
  Eigen::Index rows = 0;
  for (const auto& p : parts) rows += Eigen::Index(p.table->size());
  if (by_id) pred.segment_features = by_id->features;
  else pred.segment_features = FeatureMatrix::Zero(rows, parts.front().table->dim());
  std::unordered_set<std::uint64_t> seen;
  const double v = parts.front().map->voxelSize();
  Eigen::Index offset = 0;
  for (const auto& part : parts) {
    const auto& table = *part.table;
    if (!by_id && table.size()) pred.segment_features.middleRows(offset, Eigen::Index(table.size())) = table.featureMatrix();
    if (by_id) offset = 0;  // one feature matrix for every part
    const Eigen::Matrix4f S = part.S_gt_K.cast<float>();
    auto add = [&](const Eigen::Vector3f& p_K, std::int32_t row) {
      if (row < 0) {
        ++out.unlabelled;
        return;
      }
      pred.xyz.push_back((S * p_K.homogeneous()).head<3>());
      pred.segment.push_back(row + std::int32_t(offset));
      ++out.predicted;
    };
    auto rowOf = [&](std::uint32_t id) -> std::int32_t {
      if (id == map::kNoId || id == map::kNotMapped) return -1;
      if (by_id) return by_id->row_of(part.submap, id);
      const int r = table.row(id);
      return r < 0 || table.segments()[std::size_t(r)].pixels <= 0 ? -1 : r;
    };
    if (opt.protocol == "findanything") {
      const auto mesh = map::extractMesh(*part.map);
      for (std::size_t i = 0; i < mesh.vertices_K.size(); ++i) add(mesh.vertices_K[i], rowOf(mesh.segments[i]));
    } else {
      // Every finest voxel of a coarse cell is a predicted voxel.
      part.map->forEachOccupiedCell([&](const Vec3& lo, double edge, const map::VoxelData& d) {
        const int e = int(std::lround(edge / v));
        for (int k = 0; k < e * e * e; ++k) {
          const Eigen::Vector3f c_K = ((lo + (Vec3(k % e, (k / e) % e, k / (e * e)) + Vec3::Constant(0.5)) * v)).cast<float>();
          if (parts.size() > 1) {
            const Eigen::Vector3f c_gt = (S * c_K.homogeneous()).head<3>();
            const Eigen::Vector3i key((c_gt / float(v)).array().floor().cast<int>());
            if (!seen.insert(packVoxelKey(key)).second) continue;
          }
          add(c_K, rowOf(d.segment));
        }
      });
    }
    if (!by_id) offset += Eigen::Index(table.size());
  }
  out.result = run(pred, gt, class_text, opt, v, scene);
  return out;
}

}  // namespace

MapEvalResult evaluateSegmentMap(const map::OccupancyMap& map, const features::SegmentTable& table,
                                 const LabelledPoints& gt, const FeatureMatrix& class_text, const MapEvalOptions& opt,
                                 const std::string& scene) {
  return evaluateParts({MapPart{&map, &table}}, gt, class_text, opt, scene);
}

MapEvalResult evaluateSubmaps(const submap::SubmapManager& submaps, const Eigen::Matrix4d& S_gt_W, const LabelledPoints& gt,
                              const FeatureMatrix& class_text, const MapEvalOptions& opt, const std::string& scene,
                              const IdFeatures* by_id) {
  if (submaps.empty()) throw std::invalid_argument("the map has no submaps: nothing to evaluate");
  std::vector<MapPart> parts;
  for (std::size_t i = 0; i < submaps.size(); ++i) {
    const auto& s = submaps.submap(i);
    parts.push_back({&s.map, &s.segments, S_gt_W * s.T_WK.matrix(), i});
  }
  return evaluateParts(parts, gt, class_text, opt, scene, by_id);
}

MapEvalResult evaluateDenseMap(const features::DenseFeatureMap& dense, const map::OccupancyMap& map,
                               const LabelledPoints& gt, const FeatureMatrix& class_text, const MapEvalOptions& opt,
                               const std::string& scene) {
  SegmentedPoints pred;
  MapEvalResult out;
  pred.segment_features = dense.featureMatrix();
  if (opt.protocol == "findanything") {
    const auto mesh = map::extractMesh(map);
    for (const auto& p : mesh.vertices_K) {
      const int r = dense.rowNear(p.cast<double>());
      if (r < 0) {
        ++out.unlabelled;
        continue;
      }
      pred.xyz.push_back(p);
      pred.segment.push_back(r);
    }
  } else {
    pred.xyz = toPointList(dense.centres());
    pred.segment.resize(pred.xyz.size());
    for (std::size_t i = 0; i < pred.segment.size(); ++i) pred.segment[i] = std::int32_t(i);
  }
  out.predicted = pred.xyz.size();
  out.result = run(pred, gt, class_text, opt, map.voxelSize(), scene);
  return out;
}

}  // namespace fa::eval
