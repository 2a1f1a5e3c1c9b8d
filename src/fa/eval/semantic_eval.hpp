#pragma once
// 3-D semantic accuracy: the two scoring protocols of shared/docs/eval-protocol.md.
//
//   "findanything"  (the default; FindAnything's released, ConceptGraphs-style evaluation)
//     units = predicted points (mesh vertices). Segment label = arg-max cosine over the
//     classes present in the scene's GT minus the excluded ones; each predicted point takes
//     the class of its single nearest GT point (no distance cap); points whose nearest GT
//     class is excluded (or unlabelled) are dropped.
//   "rayfronts"     (RayFronts' scripts/semseg_eval.py with k = 5, plus mAcc)
//     units = GT voxels. p = softmax over classes of 100 * cos; prompt denoising per chunk
//     of 10,000 predicted voxels; top p < 0.1 = no label; every GT voxel takes the most
//     common label of its 5 nearest predicted voxels; ignored GT classes are not counted.
//
// Both end in one confusion n[g][p] (rows = GT class, columns = predicted class plus a
// "no label" column) scored with the spec's formulas (see scoreConfusion). Class ids are the
// ids of the ground truth's class table; the class text embeddings are given per class id.
// This file does not depend on the mapping code: the caller extracts points, segment ids
// and segment features from the map and passes them here.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

namespace fa::eval {

/// Row-major float matrix: one feature / embedding per row.
using FeatureMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
/// Points in the world frame W, metres.
using PointList = std::vector<Eigen::Vector3f>;

/// Converts double-precision points (fa::Vec3) to the float points used here.
PointList toPointList(const std::vector<Eigen::Vector3d>& points);

// ---- text side -------------------------------------------------------------------------

/// The findanything protocol's prompt: the release does not record one, the spec says to use
/// this one unless configured otherwise.
inline constexpr const char* kFindAnythingPrompt = "a photo of a {}.";
/// CLIP's 80 ImageNet prompt templates ("a bad photo of a {}.", ...), in the order of the
/// CLIP repository's notebook Prompt_Engineering_for_ImageNet.ipynb; "{}" is the class name.
std::vector<std::string> imagenetTemplates();
/// `tmpl` with its first "{}" replaced by `name` (the template itself when it has none).
std::string fillTemplate(const std::string& tmpl, const std::string& name);
/// One embedding per class name: every template filled with the name and embedded, each
/// embedding L2-normalised, averaged over the templates, normalised again (CLIP's zero-shot
/// recipe). Row i belongs to names[i]. Throws std::invalid_argument when `templates` is
/// empty, `embed` returns vectors of different lengths or an all-zero mean.
FeatureMatrix embedClasses(const std::vector<std::string>& names, const std::vector<std::string>& templates,
                           const std::function<std::vector<float>(const std::string&)>& embed);

// ---- inputs ----------------------------------------------------------------------------

/// Labelled points (ground truth, or any labelled point set): class_id indexes class_names;
/// class id 0 (and any class whose name is "") means unlabelled.
struct LabelledPoints {
  PointList xyz;
  std::vector<int> class_id;
  std::vector<std::string> class_names;  ///< class id -> name
  std::vector<int> instance;             ///< optional, per point (empty when unknown)

  std::size_t size() const { return xyz.size(); }
};

/// Predicted points (mesh vertices, or occupied voxel centres) each with the index of its
/// segment: a row of segment_features (n_segments x D, any scale: rows are normalised at
/// use). segment < 0, or a segment whose feature is all zero, means "no label". For
/// per-voxel features (RayFronts' own maps) use segment[i] = i.
struct SegmentedPoints {
  PointList xyz;
  std::vector<std::int32_t> segment;
  FeatureMatrix segment_features;

  std::size_t size() const { return xyz.size(); }
};

/// The classes left out by the findanything protocol: "other", floor, wall, ceiling, door,
/// window (spec). Matched against whole class names, case-insensitively, so Replica's
/// "wall-cabinet" and "wall-plug" stay in.
std::vector<std::string> findAnythingExcludedClasses();
/// The classes ignored by the rayfronts protocol: wall, floor, ceiling, door, window,
/// background, unlabelled / unlabeled (spec). Same matching.
std::vector<std::string> rayFrontsIgnoredClasses();
/// Whether class `name` is in `list` (whole name, ASCII case-insensitive, surrounding
/// blanks ignored). An empty name is always "in" (it is the unlabelled class).
bool classNameIn(const std::string& name, const std::vector<std::string>& list);

struct FindAnythingOptions {
  /// Never predicted and never counted (their GT points still take part in the nearest-point
  /// search, so a vertex on a wall is dropped instead of matched to the nearest chair).
  std::vector<std::string> excluded = findAnythingExcludedClasses();
};

struct RayFrontsOptions {
  std::vector<std::string> ignored = rayFrontsIgnoredClasses();
  double logit_scale = 100;          ///< p = softmax(logit_scale * cos)
  double denoise_threshold = 0.5;    ///< a class whose max p over a chunk is below it is removed there
  double prediction_threshold = 0.1; ///< top p below it = no label (a miss)
  std::size_t chunk_size = 10000;    ///< predicted voxels per denoising chunk; 0 = all in one chunk
  int k = 5;                         ///< nearest predicted voxels voting for each GT voxel
  /// false (RayFronts): the softmax runs over every named, non-ignored class of the GT table
  /// (RayFronts uses the dataset's whole class list). true: only over the classes present in
  /// this scene's GT.
  bool present_classes_only = false;
};

// ---- results ---------------------------------------------------------------------------

/// Confusion counts n[g][p]: g, p = class ids of class_names, plus the column kNone for
/// "no label" (a prediction without class, a RayFronts miss).
struct Confusion {
  static constexpr int kNone = -1;

  std::vector<std::string> class_names;
  std::vector<std::int64_t> counts;  ///< classes x (classes + 1), row-major; last column = kNone

  Confusion() = default;
  explicit Confusion(std::vector<std::string> names);
  int classes() const { return int(class_names.size()); }
  std::int64_t at(int g, int p) const { return counts[index(g, p)]; }
  void add(int g, int p, std::int64_t n = 1) { counts[index(g, p)] += n; }
  std::int64_t row(int g) const;    ///< GT units of class g (all columns, kNone included)
  std::int64_t col(int p) const;    ///< units predicted as p (kNone: the misses)
  std::int64_t total() const;
  /// The sum of several confusions, classes matched by name (synthetic scenes number their
  /// classes differently); unnamed classes ("") are left out, they are never counted.
  static Confusion pooled(const std::vector<const Confusion*>& parts);

 private:
  std::size_t index(int g, int p) const {
    return std::size_t(g) * (class_names.size() + 1) + (p == kNone ? class_names.size() : std::size_t(p));
  }
};

struct ClassScore {
  int class_id = 0;
  std::string name;
  std::int64_t gt = 0;    ///< row_c
  std::int64_t pred = 0;  ///< col_c
  std::int64_t tp = 0;    ///< n[c][c]
  double iou = 0;         ///< percent
  double recall = 0;      ///< percent
};

struct SemanticResult {
  std::string protocol;  ///< "findanything" or "rayfronts"
  std::string scene;     ///< scene name; "all" for the pooled result, "mean" for the mean
  double mAcc = 0, fmIoU = 0, mIoU = 0, acc = 0;  ///< percent
  std::int64_t units = 0;     ///< counted units (findanything: predicted points; rayfronts: GT voxels)
  std::int64_t dropped = 0;   ///< findanything: predicted points dropped; rayfronts: GT voxels ignored
  std::size_t kept_classes = 0;  ///< classes with row_c > 0 (the ones mAcc and mIoU average over)
  std::vector<ClassScore> per_class;  ///< classes with gt > 0 or pred > 0, by class id
  Confusion confusion;       ///< empty for the mean over scenes

  /// {"mAcc", "fmIoU", "mIoU", "acc", "protocol", "per_class": [{name, gt, pred, tp, iou,
  /// recall}]}; with details also "scene", "units", "dropped", "kept_classes".
  nlohmann::json toJson(bool details = false) const;
  /// A summary line and the per-class table (GitHub markdown).
  std::string toMarkdownTable() const;
};

/// The spec's metrics from a confusion: IoU_c = n[c][c] / max(1, row_c + col_c - n[c][c]),
/// recall_c = n[c][c] / max(1, row_c); kept classes = row_c > 0; mAcc = mean recall over
/// kept classes; mIoU = mean IoU over kept classes; f-mIoU = sum_c IoU_c row_c / total;
/// acc = sum_c n[c][c] / total. All in percent; 0 when nothing was counted.
SemanticResult scoreConfusion(const Confusion& confusion, const std::string& protocol, const std::string& scene);

// ---- protocols -------------------------------------------------------------------------

/// Per segment, the findanything label: arg-max cosine over `candidates` (class ids); -1 for
/// no segment feature or no candidate. Ties go to the lower class id.
std::vector<int> labelSegmentsByCosine(const FeatureMatrix& segment_features, const FeatureMatrix& class_text,
                                       const std::vector<int>& candidates);

/// Per predicted voxel, the rayfronts label (class id, or -1 = miss) with prompt denoising
/// per chunk (see semantic_eval.cpp for the exact steps); candidates = class ids.
std::vector<int> labelVoxelsRayFronts(const SegmentedPoints& voxels, const FeatureMatrix& class_text,
                                      const std::vector<int>& candidates, const RayFrontsOptions& opt = {});

/// The findanything protocol on one scene. `class_text` has one row per GT class id
/// (gt.class_names.size() rows; rows of classes that cannot be predicted are not read).
/// Throws std::invalid_argument on inconsistent inputs.
SemanticResult evaluateFindAnything(const SegmentedPoints& predicted, const LabelledPoints& gt,
                                    const FeatureMatrix& class_text, const FindAnythingOptions& opt = {},
                                    const std::string& scene = "");

/// The rayfronts protocol on one scene: `predicted` = occupied voxels with their features,
/// `gt_voxels` = GT voxelised at the map resolution (voxeliseMajority). `class_text` as
/// above, built with imagenetTemplates() for this protocol.
SemanticResult evaluateRayFronts(const SegmentedPoints& predicted, const LabelledPoints& gt_voxels,
                                 const FeatureMatrix& class_text, const RayFrontsOptions& opt = {},
                                 const std::string& scene = "");

/// Pooled result over scenes of one protocol: the summed confusion (classes matched by name)
/// scored once; scene = "all". Throws std::invalid_argument when protocols differ.
SemanticResult pooledResult(const std::vector<SemanticResult>& scenes);
/// Mean over scenes of one protocol (RayFronts' headline number): each metric averaged over
/// the scenes; per-class IoU and recall averaged over the scenes where the class has GT,
/// counts summed; scene = "mean", no confusion.
SemanticResult meanResult(const std::vector<SemanticResult>& scenes);

}  // namespace fa::eval
