// The two 3-D semantic protocols of eval-protocol.md on hand-made scenes whose confusions
// and metrics are worked out by hand below, plus the ground-truth construction (PLY reader,
// majority voxels, a generated synthetic scene, Replica office0 when the shared data is there).
#include "fa/eval/semantic_eval.hpp"
#include "fa/sim/test_scene.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <set>
#include <tuple>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/eval/ground_truth_points.hpp"
#include "fa/sim/writer.hpp"

namespace fa::eval {
namespace {

using Vec3f = Eigen::Vector3f;

FeatureMatrix rows(std::initializer_list<std::vector<float>> r) {
  FeatureMatrix m(Eigen::Index(r.size()), Eigen::Index(r.begin()->size()));
  Eigen::Index i = 0;
  for (const auto& row : r) {
    for (std::size_t j = 0; j < row.size(); ++j) m(i, Eigen::Index(j)) = row[j];
    ++i;
  }
  return m;
}

FeatureMatrix axes(int n_classes, int dim, const std::vector<int>& axis_of_class) {
  FeatureMatrix m = FeatureMatrix::Zero(n_classes, dim);
  for (int c = 0; c < n_classes; ++c)
    if (axis_of_class[std::size_t(c)] >= 0) m(c, axis_of_class[std::size_t(c)]) = 1;
  return m;
}

// ---- text side ---------------------------------------------------------------------------

TEST(SemanticEval, ImagenetTemplatesAreCLIPs80) {
  const auto t = imagenetTemplates();
  ASSERT_EQ(t.size(), 80u);
  EXPECT_EQ(t.front(), "a bad photo of a {}.");
  EXPECT_EQ(t.back(), "a tattoo of the {}.");
  EXPECT_EQ(std::set<std::string>(t.begin(), t.end()).size(), 80u);
  EXPECT_EQ(std::count(t.begin(), t.end(), "a photo of a {}."), 1);
  for (const auto& s : t) {
    const auto at = s.find("{}");
    ASSERT_NE(at, std::string::npos) << s;
    EXPECT_EQ(s.find("{}", at + 1), std::string::npos) << s;
  }
  EXPECT_EQ(fillTemplate("a {} in a video game.", "chair"), "a chair in a video game.");
  EXPECT_EQ(fillTemplate(kFindAnythingPrompt, "fire extinguisher"), "a photo of a fire extinguisher.");
}

TEST(SemanticEval, EmbedClassesNormalisesAveragesNormalises) {
  // A fake text encoder: "a X." -> (3, 4) (norm 5), "the X." -> (0, 2) (norm 2), unnormalised.
  // Normalised: (0.6, 0.8) and (0, 1); mean (0.3, 0.9); normalised (1, 3) / sqrt(10).
  auto embed = [](const std::string& text) -> std::vector<float> {
    return text.rfind("a ", 0) == 0 ? std::vector<float>{3, 4} : std::vector<float>{0, 2};
  };
  const auto e = embedClasses({"chair", "table"}, {"a {}.", "the {}."}, embed);
  ASSERT_EQ(e.rows(), 2);
  ASSERT_EQ(e.cols(), 2);
  for (int r = 0; r < 2; ++r) {
    EXPECT_NEAR(e(r, 0), 1 / std::sqrt(10.0), 1e-6);
    EXPECT_NEAR(e(r, 1), 3 / std::sqrt(10.0), 1e-6);
  }
  std::vector<std::string> seen;
  embedClasses({"lamp"}, {"a photo of a {}."}, [&](const std::string& s) {
    seen.push_back(s);
    return std::vector<float>{1, 0};
  });
  EXPECT_EQ(seen, std::vector<std::string>{"a photo of a lamp."});
  EXPECT_THROW(embedClasses({"x"}, {}, embed), std::invalid_argument);
}

TEST(SemanticEval, ExcludedClassesMatchWholeNamesCaseInsensitively) {
  const auto fa = findAnythingExcludedClasses();
  EXPECT_TRUE(classNameIn("wall", fa));
  EXPECT_TRUE(classNameIn("Wall", fa));
  EXPECT_TRUE(classNameIn(" FLOOR ", fa));
  EXPECT_TRUE(classNameIn("other", fa));
  EXPECT_TRUE(classNameIn("", fa));  // unnamed = unlabelled
  EXPECT_FALSE(classNameIn("wall-cabinet", fa));  // Replica classes that merely start with "wall"
  EXPECT_FALSE(classNameIn("wall-plug", fa));
  EXPECT_FALSE(classNameIn("door handle", fa));
  const auto rf = rayFrontsIgnoredClasses();
  EXPECT_TRUE(classNameIn("window", rf));
  EXPECT_TRUE(classNameIn("Unlabelled", rf));
  EXPECT_TRUE(classNameIn("background", rf));
  EXPECT_FALSE(classNameIn("other", rf));
}

// ---- findanything ------------------------------------------------------------------------

// Classes: 0 "" (unlabelled), 1 chair, 2 table, 3 wall, 4 lamp (not in this scene's GT).
// Text embeddings: chair = e0, table = e1, wall = e2, lamp = e3.
struct FindAnythingScene {
  LabelledPoints gt;
  SegmentedPoints pred;
  FeatureMatrix text = axes(5, 4, {-1, 0, 1, 2, 3});

  FindAnythingScene() {
    gt.class_names = {"", "chair", "table", "wall", "lamp"};
    const std::vector<std::pair<Vec3f, int>> g = {
        {{0.0f, 0, 0}, 1}, {{0.1f, 0, 0}, 1},  // chair
        {{1.0f, 0, 0}, 2}, {{1.1f, 0, 0}, 2},  // table
        {{5.0f, 0, 0}, 3},                     // wall
        {{8.0f, 0, 0}, 0},                     // unlabelled
    };
    for (const auto& [p, c] : g) gt.xyz.push_back(p), gt.class_id.push_back(c);
    // Segments (unnormalised on purpose):
    //   s0 (3, 0.6, 0, 2.7)   best chair (lamp 2.7 < chair 3)       -> chair
    //   s1 (0, 2, 0, 0)       table                                  -> table
    //   s2 (0.2, 0.5, 0, 1)   best lamp, but lamp is absent from the GT: best present = table
    //   s3 (0.1, 0, 5, 0)     best wall, but wall is excluded: chair (0.1) beats table (0)
    pred.segment_features = rows({{3, 0.6f, 0, 2.7f}, {0, 2, 0, 0}, {0.2f, 0.5f, 0, 1}, {0.1f, 0, 5, 0}});
    const std::vector<std::pair<Vec3f, int>> p = {
        {{0.01f, 0, 0}, 0},     // nearest GT chair, predicted chair   -> n[chair][chair]
        {{0.0f, 0.01f, 0}, 0},  // nearest GT chair, predicted chair   -> n[chair][chair]
        {{0.09f, 0, 0}, 2},     // nearest GT chair, predicted table   -> n[chair][table]
        {{0.12f, 0, 0}, -1},    // nearest GT chair, no segment        -> n[chair][none]
        {{1.02f, 0, 0}, 1},     // nearest GT table, predicted table   -> n[table][table]
        {{1.04f, 0, 0}, 1},     // nearest GT table, predicted table   -> n[table][table]
        {{1.09f, 0, 0}, 3},     // nearest GT table, predicted chair   -> n[table][chair]
        {{4.9f, 0, 0}, 1},      // nearest GT wall (excluded)          -> dropped
        {{7.9f, 0, 0}, 0},      // nearest GT unlabelled               -> dropped
    };
    for (const auto& [x, s] : p) pred.xyz.push_back(x), pred.segment.push_back(s);
  }
};

TEST(SemanticEval, FindAnythingSegmentLabelsUseOnlyPresentClasses) {
  FindAnythingScene s;
  // Present and not excluded: chair (1), table (2). Lamp is absent, wall excluded.
  const auto labels = labelSegmentsByCosine(s.pred.segment_features, s.text, {1, 2});
  EXPECT_EQ(labels, (std::vector<int>{1, 2, 2, 1}));
  // With lamp and wall allowed, s0 stays chair, s2 becomes lamp, s3 wall.
  EXPECT_EQ(labelSegmentsByCosine(s.pred.segment_features, s.text, {1, 2, 3, 4}), (std::vector<int>{1, 2, 4, 3}));
  // Equal cosines: the lower class id wins.
  EXPECT_EQ(labelSegmentsByCosine(rows({{1, 1, 0, 0}}), s.text, {2, 1}), std::vector<int>{1});
  // A zero feature has no label.
  EXPECT_EQ(labelSegmentsByCosine(rows({{0, 0, 0, 0}}), s.text, {1, 2}), std::vector<int>{-1});
}

TEST(SemanticEval, FindAnythingHandMadeScene) {
  FindAnythingScene s;
  const auto r = evaluateFindAnything(s.pred, s.gt, s.text, {}, "hand");
  // Confusion (rows GT, columns predicted):
  //            chair table none | row
  //   chair      2     1     1  |  4
  //   table      1     2     0  |  3
  //   col        3     3
  // IoU chair = 2 / (4 + 3 - 2) = 40 %, IoU table = 2 / (3 + 3 - 2) = 50 %
  // recall chair = 2/4 = 50 %, recall table = 2/3 = 66.67 %
  // mAcc = 58.33, mIoU = 45, f-mIoU = (0.4 * 4 + 0.5 * 3) / 7 = 44.29, acc = 4/7 = 57.14
  const auto& c = r.confusion;
  EXPECT_EQ(c.at(1, 1), 2);
  EXPECT_EQ(c.at(1, 2), 1);
  EXPECT_EQ(c.at(1, Confusion::kNone), 1);
  EXPECT_EQ(c.at(2, 2), 2);
  EXPECT_EQ(c.at(2, 1), 1);
  EXPECT_EQ(c.row(3), 0);  // wall: excluded, never counted
  EXPECT_EQ(c.col(4), 0);  // lamp: absent from the GT, never predicted
  EXPECT_EQ(c.col(3), 0);
  EXPECT_EQ(r.units, 7);
  EXPECT_EQ(r.dropped, 2);
  EXPECT_EQ(r.kept_classes, 2u);
  EXPECT_EQ(r.protocol, "findanything");
  EXPECT_EQ(r.scene, "hand");
  EXPECT_NEAR(r.mAcc, 100 * (0.5 + 2.0 / 3) / 2, 1e-9);
  EXPECT_NEAR(r.mIoU, 45, 1e-9);
  EXPECT_NEAR(r.fmIoU, 100 * 3.1 / 7, 1e-9);
  EXPECT_NEAR(r.acc, 100 * 4.0 / 7, 1e-9);
  ASSERT_EQ(r.per_class.size(), 2u);
  EXPECT_EQ(r.per_class[0].name, "chair");
  EXPECT_EQ(r.per_class[0].gt, 4);
  EXPECT_EQ(r.per_class[0].pred, 3);
  EXPECT_EQ(r.per_class[0].tp, 2);
  EXPECT_NEAR(r.per_class[0].iou, 40, 1e-9);
  EXPECT_NEAR(r.per_class[0].recall, 50, 1e-9);
  EXPECT_EQ(r.per_class[1].name, "table");
  EXPECT_NEAR(r.per_class[1].iou, 50, 1e-9);
}

TEST(SemanticEval, FindAnythingExcludedSetIsAParameter) {
  FindAnythingScene s;
  // Without exclusions the wall becomes a class: s3 -> wall (its best cosine); the point at
  // 4.9 (s1 = table) on the wall is counted as n[wall][table]; the one on the unlabelled
  // GT point is still dropped (class 0 is never counted).
  FindAnythingOptions opt;
  opt.excluded.clear();
  const auto r = evaluateFindAnything(s.pred, s.gt, s.text, opt);
  EXPECT_EQ(r.dropped, 1);
  EXPECT_EQ(r.units, 8);
  EXPECT_EQ(r.confusion.at(3, 2), 1);
  EXPECT_EQ(r.confusion.at(2, 3), 1);  // 1.09 on the table, s3 now says wall
}

TEST(SemanticEval, InconsistentInputsAreRejected) {
  FindAnythingScene s;
  EXPECT_THROW(evaluateFindAnything(s.pred, s.gt, axes(4, 4, {-1, 0, 1, 2}), {}), std::invalid_argument);
  auto bad = s.pred;
  bad.segment[0] = 7;  // only 4 segments
  EXPECT_THROW(evaluateFindAnything(bad, s.gt, s.text, {}), std::invalid_argument);
  auto bad_gt = s.gt;
  bad_gt.class_id[0] = 9;
  EXPECT_THROW(evaluateFindAnything(s.pred, bad_gt, s.text, {}), std::invalid_argument);
}

// ---- rayfronts ---------------------------------------------------------------------------

// Classes: 0 "", 1 chair, 2 table, 3 lamp, 4 wall (ignored). Dimensions: e0..e3 = the text
// embeddings of chair, table, lamp, wall, e4 a filler. A feature with the softmax p over
// (chair, table, lamp) we want: cos_j = 0.3 + ln(p_j) / 100 (softmax(100 cos) = p exactly,
// the 0.3 cancels), plus `wall_cos` along the wall axis, and the filler to unit length.
FeatureMatrix rayFrontsText() { return axes(5, 5, {-1, 0, 1, 2, 3}); }

std::vector<float> featureFor(const std::array<double, 3>& p, double wall_cos = 0) {
  std::vector<float> f(5, 0);
  double n2 = wall_cos * wall_cos;
  for (int j = 0; j < 3; ++j) f[std::size_t(j)] = float(0.3 + std::log(p[std::size_t(j)]) / 100), n2 += f[std::size_t(j)] * f[std::size_t(j)];
  f[3] = float(wall_cos);
  f[4] = float(std::sqrt(1 - n2));
  return f;
}

SegmentedPoints voxelsWithProbabilities(const std::vector<std::array<double, 3>>& ps) {
  SegmentedPoints v;
  v.segment_features = FeatureMatrix::Zero(Eigen::Index(ps.size()), 5);
  for (std::size_t i = 0; i < ps.size(); ++i) {
    const auto f = featureFor(ps[i]);
    for (int j = 0; j < 5; ++j) v.segment_features(Eigen::Index(i), j) = f[std::size_t(j)];
    v.xyz.emplace_back(float(i), 0, 0);
    v.segment.push_back(std::int32_t(i));  // per-voxel features
  }
  return v;
}

TEST(SemanticEval, RayFrontsPromptDenoisingPerChunk) {
  // p over (chair, table, lamp):
  //   v0 (0.98, 0.01, 0.01)   v1 (0.15, 0.45, 0.40)   v2 (0.02, 0.90, 0.08)   v3 (0.05, 0.48, 0.47)
  const auto v = voxelsWithProbabilities({{0.98, 0.01, 0.01}, {0.15, 0.45, 0.40}, {0.02, 0.90, 0.08}, {0.05, 0.48, 0.47}});
  const auto text = rayFrontsText();
  const std::vector<int> cand = {1, 2, 3};
  RayFrontsOptions opt;
  // One chunk (the default 10,000 > 4): max p chair 0.98, table 0.90, lamp 0.47 -> lamp is
  // removed. v0 chair; v1 table (0.45 > 0.15); v2 table; v3 table (0.48).
  EXPECT_EQ(labelVoxelsRayFronts(v, text, cand, opt), (std::vector<int>{1, 2, 2, 2}));
  // Chunks of 2. {v0, v1}: max chair 0.98, table 0.45, lamp 0.40 -> table and lamp removed:
  // v0 chair, v1 chair (its p 0.15 is kept as it is, no re-softmax, and 0.15 >= 0.1).
  // {v2, v3}: max chair 0.05, table 0.90, lamp 0.47 -> chair and lamp removed: both table.
  opt.chunk_size = 2;
  EXPECT_EQ(labelVoxelsRayFronts(v, text, cand, opt), (std::vector<int>{1, 1, 2, 2}));
  // Chunks of 1: v1 alone (max 0.45) and v3 alone (max 0.48) lose every class -> misses.
  opt.chunk_size = 1;
  EXPECT_EQ(labelVoxelsRayFronts(v, text, cand, opt), (std::vector<int>{1, -1, 2, -1}));
  // No denoising: plain arg-max.
  opt.chunk_size = 0;
  opt.denoise_threshold = 0;
  EXPECT_EQ(labelVoxelsRayFronts(v, text, cand, opt), (std::vector<int>{1, 2, 2, 2}));
}

TEST(SemanticEval, RayFrontsMissBelowPredictionThreshold) {
  // One chunk: v0 (0.98, 0.01, 0.01), v1 (0.05, 0.48, 0.47), v2 (0.12, 0.46, 0.42).
  // Max p: chair 0.98, table 0.48, lamp 0.47 -> table and lamp removed.
  // v1: chair 0.05 < 0.1 -> miss. v2: chair 0.12 >= 0.1 -> chair.
  const auto v = voxelsWithProbabilities({{0.98, 0.01, 0.01}, {0.05, 0.48, 0.47}, {0.12, 0.46, 0.42}});
  const auto text = rayFrontsText();
  RayFrontsOptions opt;
  EXPECT_EQ(labelVoxelsRayFronts(v, text, {1, 2, 3}, opt), (std::vector<int>{1, -1, 1}));
  // Without denoising: v1 table (0.48), v2 table (0.46); with the threshold at 0.47, v2 misses.
  opt.denoise_threshold = 0;
  EXPECT_EQ(labelVoxelsRayFronts(v, text, {1, 2, 3}, opt), (std::vector<int>{1, 2, 2}));
  opt.prediction_threshold = 0.47;
  EXPECT_EQ(labelVoxelsRayFronts(v, text, {1, 2, 3}, opt), (std::vector<int>{1, 2, -1}));
  // A voxel without a segment or with a zero feature has no label.
  auto w = v;
  w.segment[0] = -1;
  w.segment_features.row(2).setZero();
  opt = {};
  EXPECT_EQ(labelVoxelsRayFronts(w, text, {1, 2, 3}, opt), (std::vector<int>{-1, -1, -1}));  // v1: chair max is now 0.05
}

// GT voxels 10 m apart, each with its own cluster of 5 predicted voxels at 1-5 cm (so its 5
// nearest predicted voxels are exactly its cluster). Segments: s0 = clearly chair
// (0.98, 0.01, 0.01), s1 = clearly table (0.01, 0.98, 0.01), both with a large wall cosine
// (0.6) that would win every voxel if the ignored wall took part in the softmax.
TEST(SemanticEval, RayFrontsHandMadeScene) {
  LabelledPoints gt;
  gt.class_names = {"", "chair", "table", "lamp", "wall"};
  SegmentedPoints pred;
  pred.segment_features = FeatureMatrix::Zero(2, 5);
  const auto f0 = featureFor({0.98, 0.01, 0.01}, 0.6), f1 = featureFor({0.01, 0.98, 0.01}, 0.6);
  for (int j = 0; j < 5; ++j) pred.segment_features(0, j) = f0[std::size_t(j)], pred.segment_features(1, j) = f1[std::size_t(j)];
  constexpr int C = 0, T = 1, M = -1;  // chair segment, table segment, miss (no segment)
  auto site = [&](float x, int gt_class, std::vector<int> cluster) {
    gt.xyz.emplace_back(x, 0, 0);
    gt.class_id.push_back(gt_class);
    for (std::size_t j = 0; j < cluster.size(); ++j) {
      pred.xyz.emplace_back(x + 0.01f * float(j + 1), 0, 0);
      pred.segment.push_back(cluster[j]);
    }
  };
  site(0, 1, {C, T, C, T, C});   // GT chair: chair 3, table 2          -> chair
  site(10, 1, {T, C, M, C, T});  // GT chair: chair 2, table 2, miss 1  -> tie: chair (id 1 < 2)
  site(20, 2, {M, T, C, T, M});  // GT table: miss 2, table 2, chair 1  -> tie: miss (smallest)
  site(30, 2, {T, T, C, T, T});  // GT table: table 4                   -> table
  site(40, 4, {C, C, C, C, C});  // GT wall: ignored                    -> not counted
  site(50, 3, {C, C, C, C, C});  // GT lamp: chair 5                    -> chair
  const auto r = evaluateRayFronts(pred, gt, rayFrontsText(), {}, "hand");
  // Confusion:
  //            chair table lamp none | row
  //   chair      2     0    0    0   |  2
  //   table      0     1    0    1   |  2
  //   lamp       1     0    0    0   |  1
  //   col        3     1    0
  // IoU chair = 2 / (2 + 3 - 2) = 66.67 %, table = 1 / (2 + 1 - 1) = 50 %, lamp = 0 / 1 = 0
  // recall chair 100 %, table 50 %, lamp 0 -> mAcc 50; mIoU (66.67 + 50 + 0) / 3 = 38.89
  // f-mIoU = (2/3 * 2 + 0.5 * 2 + 0 * 1) / 5 = 46.67; acc = 3 / 5 = 60
  const auto& c = r.confusion;
  EXPECT_EQ(c.at(1, 1), 2);
  EXPECT_EQ(c.at(2, 2), 1);
  EXPECT_EQ(c.at(2, Confusion::kNone), 1);
  EXPECT_EQ(c.at(3, 1), 1);
  EXPECT_EQ(c.row(4), 0);
  EXPECT_EQ(c.col(4), 0);
  EXPECT_EQ(r.units, 5);
  EXPECT_EQ(r.dropped, 1);
  EXPECT_EQ(r.kept_classes, 3u);
  EXPECT_EQ(r.protocol, "rayfronts");
  EXPECT_NEAR(r.mAcc, 50, 1e-9);
  EXPECT_NEAR(r.mIoU, 100 * (2.0 / 3 + 0.5) / 3, 1e-9);
  EXPECT_NEAR(r.fmIoU, 100 * (4.0 / 3 + 1) / 5, 1e-9);
  EXPECT_NEAR(r.acc, 60, 1e-9);

  // An empty map: every counted GT voxel is a miss.
  SegmentedPoints none;
  none.segment_features = FeatureMatrix::Zero(0, 5);
  const auto e = evaluateRayFronts(none, gt, rayFrontsText(), {});
  EXPECT_EQ(e.units, 5);
  EXPECT_EQ(e.confusion.col(Confusion::kNone), 5);
  EXPECT_EQ(e.mAcc, 0);
}

TEST(SemanticEval, RayFrontsEquidistantNeighboursKeepLowerIndices) {
  // Six predicted voxels at exactly 1 m from the GT voxel (+-x, +-y, +-z). Indices 0-2 say
  // table, 3-5 chair. The 5 nearest in (distance, index) order are 0-4: table 3, chair 2 ->
  // table. (Any other choice of 5 would give chair 3, table 2.)
  LabelledPoints gt;
  gt.class_names = {"", "chair", "table", "lamp", "wall"};
  gt.xyz.emplace_back(0, 0, 0);
  gt.class_id.push_back(2);
  SegmentedPoints pred;
  pred.segment_features = FeatureMatrix::Zero(2, 5);
  const auto f0 = featureFor({0.98, 0.01, 0.01}), f1 = featureFor({0.01, 0.98, 0.01});
  for (int j = 0; j < 5; ++j) pred.segment_features(0, j) = f0[std::size_t(j)], pred.segment_features(1, j) = f1[std::size_t(j)];
  const std::vector<Vec3f> at = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  for (std::size_t i = 0; i < at.size(); ++i) pred.xyz.push_back(at[i]), pred.segment.push_back(i < 3 ? 1 : 0);
  const auto r = evaluateRayFronts(pred, gt, rayFrontsText(), {});
  EXPECT_EQ(r.confusion.at(2, 2), 1);
  // Labels reversed: indices 0-2 say chair -> chair.
  std::reverse(pred.segment.begin(), pred.segment.end());
  EXPECT_EQ(evaluateRayFronts(pred, gt, rayFrontsText(), {}).confusion.at(2, 1), 1);
}

// ---- aggregation and output --------------------------------------------------------------

// Scene A (ids chair 1, table 2):  chair: chair 3, table 1;  table: table 2, none 2.
// Scene B (ids table 1, chair 2, sofa 3): table: table 4;  chair: chair 1, table 1;
//                                          sofa: chair 2.
std::vector<SemanticResult> twoScenes(const std::string& protocol) {
  Confusion a({"", "chair", "table"});
  a.add(1, 1, 3), a.add(1, 2, 1), a.add(2, 2, 2), a.add(2, Confusion::kNone, 2);
  Confusion b({"", "table", "chair", "sofa"});
  b.add(1, 1, 4), b.add(2, 2, 1), b.add(2, 1, 1), b.add(3, 2, 2);
  return {scoreConfusion(a, protocol, "A"), scoreConfusion(b, protocol, "B")};
}

TEST(SemanticEval, PooledAggregationSumsConfusionsByClassName) {
  const auto scenes = twoScenes("findanything");
  // Per scene. A: IoU chair 3/(4+3-3) = 75, table 2/(4+3-2) = 40; recall 75, 50.
  EXPECT_NEAR(scenes[0].mAcc, 62.5, 1e-9);
  EXPECT_NEAR(scenes[0].mIoU, 57.5, 1e-9);
  EXPECT_NEAR(scenes[0].fmIoU, 57.5, 1e-9);  // (0.75 * 4 + 0.4 * 4) / 8
  // B: IoU table 4/(4+5-4) = 80, chair 1/(2+3-1) = 25, sofa 0; recall 100, 50, 0.
  EXPECT_NEAR(scenes[1].mAcc, 50, 1e-9);
  EXPECT_NEAR(scenes[1].mIoU, 35, 1e-9);
  EXPECT_NEAR(scenes[1].fmIoU, 46.25, 1e-9);  // (0.8 * 4 + 0.25 * 2) / 8
  // Pooled by name:  chair: chair 4, table 2 (row 6);  table: table 6, none 2 (row 8);
  //                  sofa: chair 2 (row 2).  cols: chair 6, table 8.
  // IoU chair 4/(6+6-4) = 50, table 6/(8+8-6) = 60, sofa 0; recall 66.67, 75, 0.
  // mAcc 47.22, mIoU 36.67, f-mIoU (0.5 * 6 + 0.6 * 8) / 16 = 48.75, acc 10/16 = 62.5.
  const auto p = pooledResult(scenes);
  EXPECT_EQ(p.scene, "all");
  EXPECT_EQ(p.units, 16);
  EXPECT_NEAR(p.mAcc, 100 * (4.0 / 6 + 0.75) / 3, 1e-9);
  EXPECT_NEAR(p.mIoU, 100 * 1.1 / 3, 1e-9);
  EXPECT_NEAR(p.fmIoU, 48.75, 1e-9);
  EXPECT_NEAR(p.acc, 62.5, 1e-9);
  ASSERT_EQ(p.confusion.class_names, (std::vector<std::string>{"chair", "table", "sofa"}));
  EXPECT_EQ(p.confusion.at(0, 0), 4);
  EXPECT_EQ(p.confusion.at(0, 1), 2);
  EXPECT_EQ(p.confusion.at(1, Confusion::kNone), 2);
  EXPECT_EQ(p.confusion.at(2, 0), 2);
  // Mean over scenes (RayFronts' headline): mAcc (62.5 + 50) / 2, mIoU (57.5 + 35) / 2,
  // f-mIoU (57.5 + 46.25) / 2, acc (62.5 + 62.5) / 2; per class IoU averaged over the scenes
  // with GT of the class: chair (75 + 25) / 2 = 50, table (40 + 80) / 2 = 60, sofa 0.
  const auto m = meanResult(twoScenes("rayfronts"));
  EXPECT_EQ(m.scene, "mean");
  EXPECT_EQ(m.protocol, "rayfronts");
  EXPECT_NEAR(m.mAcc, 56.25, 1e-9);
  EXPECT_NEAR(m.mIoU, 46.25, 1e-9);
  EXPECT_NEAR(m.fmIoU, 51.875, 1e-9);
  EXPECT_NEAR(m.acc, 62.5, 1e-9);
  ASSERT_EQ(m.per_class.size(), 3u);
  EXPECT_EQ(m.per_class[0].name, "chair");
  EXPECT_NEAR(m.per_class[0].iou, 50, 1e-9);
  EXPECT_EQ(m.per_class[0].gt, 6);
  EXPECT_NEAR(m.per_class[1].iou, 60, 1e-9);
  EXPECT_NEAR(m.per_class[2].iou, 0, 1e-9);
  // Protocols are never mixed.
  auto mixed = twoScenes("findanything");
  mixed[1].protocol = "rayfronts";
  EXPECT_THROW(pooledResult(mixed), std::invalid_argument);
  EXPECT_THROW(meanResult({}), std::invalid_argument);
}

TEST(SemanticEval, JsonKeysAndMarkdownTable) {
  const auto r = twoScenes("findanything")[0];
  const auto j = r.toJson();
  std::set<std::string> keys;
  for (const auto& [k, v] : j.items()) keys.insert(k);
  EXPECT_EQ(keys, (std::set<std::string>{"mAcc", "fmIoU", "mIoU", "acc", "protocol", "per_class"}));
  EXPECT_EQ(j["protocol"], "findanything");
  EXPECT_DOUBLE_EQ(j["mAcc"].get<double>(), 62.5);
  ASSERT_EQ(j["per_class"].size(), 2u);
  std::set<std::string> class_keys;
  for (const auto& [k, v] : j["per_class"][0].items()) class_keys.insert(k);
  EXPECT_EQ(class_keys, (std::set<std::string>{"name", "gt", "pred", "tp", "iou", "recall"}));
  EXPECT_EQ(j["per_class"][0]["name"], "chair");
  EXPECT_EQ(j["per_class"][0]["tp"], 3);
  const auto d = r.toJson(true);
  EXPECT_EQ(d["scene"], "A");
  EXPECT_EQ(d["units"], 8);
  const auto md = r.toMarkdownTable();
  EXPECT_NE(md.find("**findanything** A: mAcc 62.50, f-mIoU 57.50, mIoU 57.50, acc 62.50"), std::string::npos) << md;
  EXPECT_NE(md.find("| class | GT | pred | TP | IoU % | recall % |"), std::string::npos);
  EXPECT_NE(md.find("| chair | 4 | 3 | 3 | 75.00 | 75.00 |"), std::string::npos) << md;
}

// ---- ground truth ------------------------------------------------------------------------

namespace fs = std::filesystem;
using dataset::test::TempDir;

template <class T>
void put(std::string& buf, T v) {
  buf.append(reinterpret_cast<const char*>(&v), sizeof(v));
}

/// A PLY laid out exactly as fa sim's writeGtPoints writes gt_points.ply.
std::string tinyGtPly(const std::vector<std::tuple<Vec3f, int, int>>& pts, std::size_t declared = 0) {
  std::string buf = fmt::format(
      "ply\nformat binary_little_endian 1.0\ncomment FindAnything labelled ground-truth surface points, frame W\n"
      "element vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty int instance\n"
      "property int class\nproperty int part\nproperty int room\nend_header\n",
      declared ? declared : pts.size());
  for (const auto& [p, inst, cls] : pts) {
    for (int k = 0; k < 3; ++k) put<float>(buf, p[k]);
    put<std::int32_t>(buf, inst);
    put<std::int32_t>(buf, cls);
    put<std::int32_t>(buf, 7);  // part
    put<std::int32_t>(buf, 1);  // room
  }
  return buf;
}

TEST(GroundTruthPoints, ReadsTheSimulatorsPlyLayout) {
  TempDir dir("gt_ply");
  const std::vector<std::string> names = {"unlabelled", "wall", "chair"};
  dataset::test::writeText(dir / "gt_points.ply", tinyGtPly({{{1.5f, -2, 0.25f}, 4, 2}, {{0, 0, 3}, 1, 1}, {{-1, 1, 1}, 0, 0}}));
  const auto pts = readLabelledPointsPly(dir / "gt_points.ply", names);
  ASSERT_EQ(pts.size(), 3u);
  EXPECT_EQ(pts.xyz[0], Vec3f(1.5f, -2, 0.25f));
  EXPECT_EQ(pts.class_id, (std::vector<int>{2, 1, 0}));
  EXPECT_EQ(pts.instance, (std::vector<int>{4, 1, 0}));
  EXPECT_EQ(pts.class_names, names);

  auto expectError = [&](const std::string& body, const std::string& what) {
    dataset::test::writeText(dir / "bad.ply", body);
    try {
      readLabelledPointsPly(dir / "bad.ply", names);
      ADD_FAILURE() << "no error for " << what;
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), dir / "bad.ply");
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
  };
  expectError(tinyGtPly({{{0, 0, 0}, 1, 1}}, 5), "truncated");
  expectError(tinyGtPly({{{0, 0, 0}, 1, 3}}), "class id 3 outside the class table");
  expectError("hello\n", "not a PLY file");
  expectError("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n", "not supported");
  expectError("ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\nend_header\n", "x, y, z");
  EXPECT_THROW(readLabelledPointsPly(dir / "missing.ply", names), InputError);
}

TEST(GroundTruthPoints, VoxeliseByMajorityVote) {
  LabelledPoints p;
  p.class_names = {"", "chair", "table", "lamp"};
  auto add = [&](float x, float y, float z, int c) { p.xyz.emplace_back(x, y, z), p.class_id.push_back(c); };
  // voxel (0,0,0) of 0.1 m: chair 2, table 1 -> chair
  add(0.01f, 0.02f, 0.03f, 1), add(0.05f, 0.05f, 0.05f, 1), add(0.09f, 0.01f, 0.01f, 2);
  // voxel (-1,0,0): table 1, chair 1 -> tie -> chair (lower id)
  add(-0.05f, 0.01f, 0.01f, 2), add(-0.01f, 0.01f, 0.01f, 1);
  // voxel (0,0,1): unlabelled 2, lamp 1 -> unlabelled (class 0 votes like any class)
  add(0.01f, 0.01f, 0.11f, 0), add(0.02f, 0.01f, 0.12f, 0), add(0.03f, 0.01f, 0.13f, 3);
  const auto v = voxeliseMajority(p, 0.1);
  ASSERT_EQ(v.size(), 3u);
  // Sorted by (z, y, x) index: (-1,0,0), (0,0,0), (0,0,1); centres at (i + 0.5) * 0.1.
  EXPECT_TRUE(v.xyz[0].isApprox(Vec3f(-0.05f, 0.05f, 0.05f)));
  EXPECT_EQ(v.class_id[0], 1);
  EXPECT_TRUE(v.xyz[1].isApprox(Vec3f(0.05f, 0.05f, 0.05f)));
  EXPECT_EQ(v.class_id[1], 1);
  EXPECT_TRUE(v.xyz[2].isApprox(Vec3f(0.05f, 0.05f, 0.15f)));
  EXPECT_EQ(v.class_id[2], 0);
  EXPECT_EQ(v.class_names, p.class_names);
  EXPECT_THROW(voxeliseMajority(p, 0), std::invalid_argument);

  // RayFronts' rule: unlabelled (and the listed classes) win only voxels without other votes.
  // (0,0,1): unlabelled 2, lamp 1 -> lamp. (0,0,2): table 3 (abstaining), chair 1 -> chair.
  // (0,0,3): unlabelled 1, table 2, both abstaining -> table (most votes among them).
  add(0.01f, 0.01f, 0.21f, 2), add(0.01f, 0.01f, 0.22f, 2), add(0.01f, 0.01f, 0.23f, 2), add(0.01f, 0.01f, 0.24f, 1);
  add(0.01f, 0.01f, 0.31f, 0), add(0.01f, 0.01f, 0.32f, 2), add(0.01f, 0.01f, 0.33f, 2);
  const auto plain = voxeliseMajority(p, 0.1);
  const auto rf = voxeliseMajority(p, 0.1, std::vector<std::string>{"Table"});
  ASSERT_EQ(plain.size(), 5u);
  ASSERT_EQ(rf.size(), 5u);
  EXPECT_EQ(plain.class_id, (std::vector<int>{1, 1, 0, 2, 2}));
  EXPECT_EQ(rf.class_id, (std::vector<int>{1, 1, 3, 1, 2}));
  // Only class 0 abstaining: an empty list.
  EXPECT_EQ(voxeliseMajority(p, 0.1, std::vector<std::string>{}).class_id, (std::vector<int>{1, 1, 3, 2, 2}));
}

TEST(GroundTruthPoints, GeneratedSyntheticScene) {
  TempDir dir("gt_sim");
  auto cfg = sim::test::smallScene(96, 72, 3, 5);
  cfg.depth_noise = "none";
  cfg.stereo = false;
  const auto summary = sim::writeSyntheticDataset(cfg, dir.path(), false);

  const auto pts = syntheticGroundTruth(dir.path());
  EXPECT_EQ(pts.size(), summary.gt_points);
  ASSERT_GT(pts.size(), 100u);
  EXPECT_EQ(pts.instance.size(), pts.size());
  std::set<std::string> classes;
  for (int c : pts.class_id) classes.insert(pts.class_names.at(std::size_t(c)));
  EXPECT_TRUE(classes.count("wall"));
  EXPECT_TRUE(classes.count("floor"));
  EXPECT_GE(classes.size(), 5u);

  // Back-projected labels of the 3 frames: voxels with names from the same table, and every
  // labelled voxel lies within a voxel diagonal of some labelled surface point.
  BackProjectOptions five_cm;
  five_cm.voxel_size = 0.05;
  const auto vox = backProjectGroundTruth(dir.path(), five_cm);
  ASSERT_GT(vox.size(), 100u);
  EXPECT_EQ(vox.class_names, pts.class_names);
  // Majority voxels of the surface points at 5 cm keep the classes.
  const auto gv = voxeliseMajority(pts, 0.05);
  EXPECT_LE(gv.size(), pts.size());
  std::set<int> a(pts.class_id.begin(), pts.class_id.end()), b(gv.class_id.begin(), gv.class_id.end());
  EXPECT_TRUE(std::includes(a.begin(), a.end(), b.begin(), b.end()));

  // Not a synthetic scene / no ground truth: named errors.
  TempDir other("gt_replica");
  dataset::test::makeTinyReplica(other.path());
  EXPECT_THROW(syntheticGroundTruth(other.path()), InputError);
  EXPECT_THROW(backProjectGroundTruth(other.path()), InputError);
}

TEST(GroundTruthPoints, ReplicaOffice0BackProjected) {
  FA_SHARED_FOLDER_OR_SKIP(dir, "replica-office0-sem");
  BackProjectOptions five_cm;
  five_cm.voxel_size = 0.05;
  const auto t0 = std::chrono::steady_clock::now();
  const auto vox = backProjectGroundTruth(dir, five_cm);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::map<int, std::size_t> per_class;
  for (int c : vox.class_id) ++per_class[c];
  std::size_t labelled = 0;
  for (const auto& [c, n] : per_class) labelled += c > 0 ? n : 0;
  const std::size_t classes = per_class.size() - per_class.count(0);
  std::string list;
  for (const auto& [c, n] : per_class) list += fmt::format(" {}:{}", c > 0 ? vox.class_names.at(std::size_t(c)) : "(none)", n);
  std::printf("office0 GT at 5 cm, 81 frames, every pixel: %zu voxels (%zu labelled), %zu classes, %.1f s\n%s\n",
              vox.size(), labelled, classes, seconds, list.c_str());
  RecordProperty("voxels", int(vox.size()));
  RecordProperty("classes", int(classes));
  // Measured: 29,294 voxels, 25,703 labelled, 22 classes (the rest are Replica's void
  // instances); the bounds leave room for changes in the readers, not for a broken geometry.
  EXPECT_GT(vox.size(), 20000u);
  EXPECT_LT(vox.size(), 60000u);
  EXPECT_GE(classes, 15u);
  EXPECT_GT(double(labelled), 0.8 * double(vox.size()));
  std::set<std::string> names;
  for (const auto& [c, n] : per_class) names.insert(vox.class_names.at(std::size_t(c)));
  for (const char* expected : {"wall", "floor", "chair", "table"}) EXPECT_TRUE(names.count(expected)) << expected;

  // A perfect map at real size: the GT voxels themselves, each in the segment of its class,
  // with one-hot class features (text embeddings = the identity).
  const auto n_classes = Eigen::Index(vox.class_names.size());
  const FeatureMatrix text = FeatureMatrix::Identity(n_classes, n_classes);
  SegmentedPoints map;
  map.xyz = vox.xyz;
  map.segment.assign(vox.class_id.begin(), vox.class_id.end());
  map.segment_features = FeatureMatrix::Identity(n_classes, n_classes);
  map.segment_features(0, 0) = 0;  // class 0: no feature, no label
  const auto t1 = std::chrono::steady_clock::now();
  const auto fa = evaluateFindAnything(map, vox, text, {}, "office0");
  const auto t2 = std::chrono::steady_clock::now();
  const auto rf = evaluateRayFronts(map, vox, text, {}, "office0");
  const auto t3 = std::chrono::steady_clock::now();
  std::printf("perfect map: findanything mAcc %.2f f-mIoU %.2f (%.2f s), rayfronts mAcc %.2f f-mIoU %.2f (%.2f s)\n",
              fa.mAcc, fa.fmIoU, std::chrono::duration<double>(t2 - t1).count(), rf.mAcc, rf.fmIoU,
              std::chrono::duration<double>(t3 - t2).count());
  // Every predicted point sits on its own GT voxel: the findanything protocol is exact.
  EXPECT_DOUBLE_EQ(fa.mAcc, 100);
  EXPECT_DOUBLE_EQ(fa.fmIoU, 100);
  // RayFronts' 5-nearest vote blurs class borders (misses and ignored classes vote too).
  EXPECT_GT(rf.fmIoU, 60);
  EXPECT_GT(rf.mAcc, 50);
}

}  // namespace
}  // namespace fa::eval
