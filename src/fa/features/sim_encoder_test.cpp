// The sim and none encoders: grid rule, unit norm, determinism, the embedding space's
// structure (related names, room types, templates), mixtures, parts, context, a slow
// per-pixel reference of the fast histogram path, a rendered synthetic scene, the factory.
#include "fa/features/sim_encoder.hpp"
#include "fa/sim/test_scene.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <set>

#include <gtest/gtest.h>

#include "fa/core/config.hpp"
#include "fa/dataset/dataset.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/features/encoders.hpp"
#include "fa/features/none_encoder.hpp"
#include "fa/features/sim_vocabulary.hpp"
#include "fa/sim/writer.hpp"

namespace fa::features {
namespace {

using dataset::FrameLabels;
using dataset::GroundTruthTables;

float dot(const float* a, const float* b, int n) {
  double s = 0;
  for (int i = 0; i < n; ++i) s += double(a[i]) * b[i];
  return float(s);
}
float dot(const std::vector<float>& a, const float* b) { return dot(a.data(), b, int(a.size())); }
float dot(const std::vector<float>& a, const std::vector<float>& b) { return dot(a.data(), b.data(), int(a.size())); }

// Classes 1..: chair, table, sofa, fridge, oven, sink, wall, office chair, bed, microwave.
// Instances: 1 chair (office), 2 table (office), 3 sofa (office), 4 fridge (kitchen),
// 5 oven (kitchen), 6 sink (kitchen), 7 wall (office), 8 chair (kitchen), 9 bed (no room).
// Parts: 1 chair seat, 2 chair backrest, 3 table top.
GroundTruthTables smallTables() {
  GroundTruthTables t;
  t.class_names = {"", "chair", "table", "sofa", "fridge", "oven", "sink", "wall", "office chair", "bed", "microwave"};
  t.instance_class = {0, 1, 2, 3, 4, 5, 6, 7, 1, 9};
  t.instance_room = {0, 1, 1, 1, 2, 2, 2, 1, 2, 0};
  t.part_names = {"", "seat", "backrest", "top"};
  t.part_class = {0, 1, 1, 2};
  t.room_names = {"", "office 1", "kitchen 1"};
  t.room_types = {"", "office", "kitchen"};
  return t;
}

FrameLabels uniformLabels(int w, int h, int instance, int part = 0) {
  FrameLabels l;
  l.instance = cv::Mat(h, w, CV_32SC1, cv::Scalar(instance));
  l.part = cv::Mat(h, w, CV_32SC1, cv::Scalar(part));
  return l;
}

// Blocks of random instances (0..9) and parts, so cells hold mixtures and boundaries.
FrameLabels randomLabels(int w, int h, unsigned seed) {
  FrameLabels l;
  l.instance.create(h, w, CV_32SC1);
  l.part.create(h, w, CV_32SC1);
  std::uint64_t s = seed;
  const int block = 7;
  for (int v = 0; v < h; v += block)
    for (int u = 0; u < w; u += block) {
      const int inst = int(sim_detail::splitmix64(s) % 10);
      const int part = inst == 1 ? 1 + int(sim_detail::splitmix64(s) % 2) : inst == 2 ? 3 : 0;
      const cv::Rect r(u, v, std::min(block, w - u), std::min(block, h - v));
      l.instance(r).setTo(inst);
      l.part(r).setTo(part);
    }
  return l;
}

// The defaults without the fixed per-instance confusion: which class an instance is confused
// with is a seeded draw, so tests of the embedding structure leave it out (the view noise
// stays) and InstanceConfusionIsPersistent tests it on its own.
SimEncoderConfig noInstanceConfusion() {
  SimEncoderConfig cfg;
  cfg.instance_confusion = 0;
  return cfg;
}

PatchFeatures encode(SimImageEncoder& enc, const FrameLabels& l, std::size_t frame = 0) {
  EncoderInput in;
  in.labels = &l;
  in.frame_index = frame;
  PatchFeatures f;
  enc.encode(in, f);
  return f;
}

// Mean cosine over all cells between the features and a text embedding.
float meanCos(const PatchFeatures& f, const std::vector<float>& t) {
  double s = 0;
  for (int r = 0; r < f.rows; ++r)
    for (int c = 0; c < f.cols; ++c) s += dot(t, f.cell(r, c));
  return float(s / (f.rows * f.cols));
}

TEST(SimEncoder, GridSizeRule) {
  const SimEncoderConfig cfg;
  const auto g1 = simPatchGrid(cfg, 640, 480);  // 448x336
  EXPECT_EQ(g1.cols, 32);
  EXPECT_EQ(g1.rows, 24);
  const auto g2 = simPatchGrid(cfg, 1200, 680);  // 592.9x336 -> 588x336
  EXPECT_EQ(g2.cols, 42);
  EXPECT_EQ(g2.rows, 24);
  const auto g3 = simPatchGrid(cfg, 480, 640);  // portrait: the width is the shorter side
  EXPECT_EQ(g3.cols, 24);
  EXPECT_EQ(g3.rows, 32);
  const auto g4 = simPatchGrid(cfg, 336, 336);
  EXPECT_EQ(g4.cols, 24);
  EXPECT_EQ(g4.rows, 24);

  // encode() uses the same rule and records the image size.
  SimImageEncoder enc(cfg, smallTables());
  const auto f = encode(enc, uniformLabels(1200, 680, 1));
  EXPECT_EQ(f.rows, 24);
  EXPECT_EQ(f.cols, 42);
  EXPECT_EQ(f.dim, 768);
  EXPECT_EQ(f.image_width, 1200);
  EXPECT_EQ(f.image_height, 680);
  EXPECT_EQ(f.data.size(), std::size_t(24 * 42 * 768));
}

TEST(SimEncoder, FeaturesAreUnitNorm) {
  SimImageEncoder enc(SimEncoderConfig{}, smallTables());
  for (const auto& [w, h] : {std::pair{640, 480}, std::pair{1200, 680}, std::pair{101, 77}}) {
    const auto f = encode(enc, randomLabels(w, h, 3));
    ASSERT_FALSE(f.empty());
    for (int r = 0; r < f.rows; ++r)
      for (int c = 0; c < f.cols; ++c) ASSERT_NEAR(dot(f.cell(r, c), f.cell(r, c), f.dim), 1.0f, 1e-4f) << r << "," << c;
  }
}

TEST(SimEncoder, DeterministicPerSeedAndFrame) {
  const auto labels = randomLabels(640, 480, 7);
  SimEncoderConfig cfg;
  cfg.seed = 11;
  SimImageEncoder a(cfg, smallTables()), b(cfg, smallTables());
  const auto fa5 = encode(a, labels, 5);
  encode(b, randomLabels(320, 240, 1), 2);  // another frame first: no state may leak
  const auto fb5 = encode(b, labels, 5);
  EXPECT_EQ(fa5.data, fb5.data);  // bit-identical

  // Another frame (view): different noise, same content.
  const auto fa6 = encode(a, labels, 6);
  double max_diff = 0, mean_cos = 0;
  for (std::size_t i = 0; i < fa5.data.size(); ++i) max_diff = std::max(max_diff, double(std::fabs(fa5.data[i] - fa6.data[i])));
  for (int r = 0; r < fa5.rows; ++r)
    for (int c = 0; c < fa5.cols; ++c) mean_cos += dot(fa5.cell(r, c), fa6.cell(r, c), fa5.dim);
  mean_cos /= fa5.rows * fa5.cols;
  EXPECT_GT(max_diff, 1e-2);
  EXPECT_LT(mean_cos, 0.99);
  EXPECT_GT(mean_cos, 0.6);

  // Another seed: different noise too.
  cfg.seed = 12;
  SimImageEncoder c(cfg, smallTables());
  EXPECT_NE(encode(c, labels, 5).data, fa5.data);
}

TEST(SimEncoder, ChairPatchMatchesChairText) {
  const auto gt = smallTables();
  SimImageEncoder enc(noInstanceConfusion(), gt);
  SimTextEncoder text(SimEncoderConfig{}, &gt);
  const auto f = encode(enc, uniformLabels(640, 480, 1));  // all chair (no part)
  const auto chair = text.embed("a photo of a chair.");
  const auto sofa = text.embed("a photo of a sofa.");
  int chair_wins = 0, top1 = 0;
  std::vector<std::vector<float>> others;
  for (const auto& n : builtinSimNames())
    if (n != "chair") others.push_back(text.embed("a photo of a " + n + "."));
  double other_mean = 0;
  for (int r = 0; r < f.rows; ++r)
    for (int c = 0; c < f.cols; ++c) {
      const float cc = dot(chair, f.cell(r, c));
      chair_wins += cc > dot(sofa, f.cell(r, c));
      float best_other = -1;
      for (const auto& o : others) {
        const float co = dot(o, f.cell(r, c));
        best_other = std::max(best_other, co);
        other_mean += co;
      }
      top1 += cc > best_other;
    }
  const int cells = f.rows * f.cols;
  other_mean /= double(cells) * double(others.size());
  EXPECT_GT(chair_wins, cells * 95 / 100);  // the confusion noise may flip a few cells
  EXPECT_GT(top1, cells * 9 / 10);  // among ~150 names, chair is the arg-max almost everywhere
  EXPECT_GT(meanCos(f, chair), other_mean + 0.3);
  EXPECT_GT(meanCos(f, chair), 0.6);
}

TEST(SimEncoder, RelatedNamesCorrelateMoreThanUnrelated) {
  SimVocabulary v{SimEncoderConfig{}};
  auto cs = [&](const char* a, const char* b) { return dot(v.embedding(a), v.embedding(b)); };
  EXPECT_GT(cs("chair", "office chair"), cs("chair", "fridge") + 0.25);
  EXPECT_GT(cs("exit sign", "sign"), cs("exit sign", "sofa") + 0.1);
  EXPECT_GT(cs("fire extinguisher", "fire alarm"), cs("fire extinguisher", "bed") + 0.25);
  EXPECT_GT(cs("fire extinguisher", "smoke detector"), cs("fire extinguisher", "bed") + 0.1);
  EXPECT_GT(cs("fire extinguisher", "defibrillator"), 0.4);
  EXPECT_GT(cs("toilet", "bathtub"), 0.4);
  EXPECT_GT(cs("fridge", "refrigerator"), 0.75);  // alias (Replica's name for it)
  EXPECT_GT(cs("tv", "tv screen"), 0.75);
  EXPECT_LT(cs("fridge", "refrigerator"), 0.99);  // but not the same name

  // Over every built-in name pair: CLIP-like spread, unrelated pairs low.
  const auto names = builtinSimNames();
  std::vector<float> all;
  for (std::size_t i = 0; i < names.size(); ++i)
    for (std::size_t j = i + 1; j < names.size(); ++j) all.push_back(cs(names[i].c_str(), names[j].c_str()));
  std::sort(all.begin(), all.end());
  const float median = all[all.size() / 2];
  EXPECT_GT(median, 0.05f);
  EXPECT_LT(median, 0.3f);
  EXPECT_LT(all[all.size() * 95 / 100], 0.5f);
}

TEST(SimEncoder, RoomTypicalObjectsCorrelateWithTheRoomType) {
  SimTextEncoder t{SimEncoderConfig{}};
  auto mean = [&](const std::vector<const char*>& objs, const char* room) {
    const auto r = t.embed(room);
    double s = 0;
    for (const char* o : objs) s += dot(t.embed(std::string("a photo of a ") + o + "."), r);
    return s / double(objs.size());
  };
  const std::vector<const char*> kitchen = {"fridge", "oven", "sink", "microwave"};
  const std::vector<const char*> other = {"bed", "sofa", "desk", "toilet", "chair"};
  EXPECT_GT(mean(kitchen, "kitchen"), mean(other, "kitchen") + 0.08);
  // Each room type's objects prefer their own room type.
  const std::vector<std::pair<const char*, std::vector<const char*>>> typical = {
      {"kitchen", kitchen}, {"bedroom", {"bed", "nightstand"}}, {"bathroom", {"toilet", "bathtub"}},
      {"office", {"desk", "monitor", "office chair"}}, {"corridor", {"exit sign", "fire extinguisher"}}};
  for (const auto& [room, objs] : typical)
    for (const auto& [other_room, unused] : typical)
      if (std::string(room) != other_room) {
        EXPECT_GT(mean(objs, room), mean(objs, other_room) + 0.05) << room << " vs " << other_room;
      }
}

TEST(SimEncoder, TextResolvesPromptTemplates) {
  const auto gt = smallTables();
  SimTextEncoder t(SimEncoderConfig{}, &gt);
  EXPECT_EQ(t.resolve("a photo of a fire extinguisher."), "fire extinguisher");
  EXPECT_EQ(t.resolve("A photo of the Fire-Extinguisher!"), "fire extinguisher");
  EXPECT_EQ(t.resolve("a sculpture of a chair."), "chair");  // "sculpture" is a Replica class
  EXPECT_EQ(t.resolve("a photo of the office chair."), "office chair");
  EXPECT_EQ(t.resolve("a photo of a set of clothing."), "set of clothing");
  EXPECT_EQ(t.resolve("a photo of a chair seat."), "chair seat");  // a part of the tables
  EXPECT_EQ(t.resolve("a blurry photo of a zebra."), "zebra");     // unknown: its own words
  EXPECT_EQ(t.resolve("kitchen"), "kitchen");

  auto cs = [&](const std::string& a, const std::string& b) { return dot(t.embed(a), t.embed(b)); };
  // Templates perturb a little, differently per template.
  EXPECT_GT(cs("a photo of a chair.", "chair"), 0.98);
  EXPECT_LT(cs("a photo of a chair.", "chair"), 0.99999);
  EXPECT_GT(cs("a photo of a chair.", "a sculpture of a chair."), 0.97);
  EXPECT_NEAR(cs("base cabinet", "base-cabinet"), 1.0, 1e-5);
  // Unknown text still works and shares words with known names.
  EXPECT_GT(cs("sign", "exit sign"), cs("sign", "sofa") + 0.1);
  const auto z = t.embed("a photo of a zebra.");
  EXPECT_NEAR(dot(z, z), 1.0, 1e-5);
}

TEST(SimEncoder, HalfChairHalfTablePatchIsCloseToBoth) {
  const auto gt = smallTables();
  SimImageEncoder enc(noInstanceConfusion(), gt);
  SimTextEncoder text(SimEncoderConfig{}, &gt);
  // Cells are 20x20 px at 640x480: split every cell in its middle column.
  FrameLabels l = uniformLabels(640, 480, 1);
  for (int u = 0; u < 640; ++u)
    if (u % 20 >= 10) l.instance.col(u).setTo(2);
  const auto f = encode(enc, l);
  const float chair = meanCos(f, text.embed("a photo of a chair.")), table = meanCos(f, text.embed("a photo of a table."));
  const float fridge = meanCos(f, text.embed("a photo of a fridge.")), toilet = meanCos(f, text.embed("a photo of a toilet."));
  EXPECT_GT(chair, 0.45);
  EXPECT_GT(table, 0.45);
  EXPECT_NEAR(chair, table, 0.12);
  EXPECT_GT(std::min(chair, table), std::max(fridge, toilet) + 0.25);
  // A pure chair patch is closer to chair than the mixed one.
  const auto pure = encode(enc, uniformLabels(640, 480, 1));
  EXPECT_GT(meanCos(pure, text.embed("a photo of a chair.")), chair + 0.1);
}

TEST(SimEncoder, PartsShowInTheFeatures) {
  const auto gt = smallTables();
  SimImageEncoder enc(noInstanceConfusion(), gt);
  SimTextEncoder text(SimEncoderConfig{}, &gt);
  const auto seat = encode(enc, uniformLabels(640, 480, 1, 1));
  const auto back = encode(enc, uniformLabels(640, 480, 1, 2));
  const auto q = text.embed("a photo of a chair seat.");
  EXPECT_GT(meanCos(seat, q), meanCos(back, q) + 0.1);
  // Both still say "chair" first.
  const auto chair = text.embed("a photo of a chair.");
  EXPECT_GT(meanCos(seat, chair), meanCos(seat, q));
  EXPECT_GT(meanCos(back, chair), 0.6);
  // part_weight 0 hides the parts.
  SimEncoderConfig no_parts;
  no_parts.part_weight = 0;
  SimImageEncoder enc0(no_parts, gt);
  EXPECT_NEAR(meanCos(encode(enc0, uniformLabels(640, 480, 1, 1)), q),
              meanCos(encode(enc0, uniformLabels(640, 480, 1, 2)), q), 0.02);
}

TEST(SimEncoder, RoomContextIsMixedIn) {
  const auto gt = smallTables();
  SimImageEncoder enc(noInstanceConfusion(), gt);
  SimTextEncoder text(SimEncoderConfig{}, &gt);
  const auto kitchen = text.embed("a photo of a kitchen."), office = text.embed("a photo of an office.");
  const auto in_office = encode(enc, uniformLabels(640, 480, 1));   // chair 1, office
  const auto in_kitchen = encode(enc, uniformLabels(640, 480, 8));  // chair 8, kitchen
  EXPECT_GT(meanCos(in_kitchen, kitchen), meanCos(in_office, kitchen) + 0.1);
  EXPECT_GT(meanCos(in_office, office), meanCos(in_kitchen, office) + 0.1);
  // context_weight 0 removes it.
  SimEncoderConfig cfg;
  cfg.context_weight = 0;
  cfg.instance_confusion = 0;
  SimImageEncoder enc0(cfg, gt);
  EXPECT_NEAR(meanCos(encode(enc0, uniformLabels(640, 480, 8)), kitchen),
              meanCos(encode(enc0, uniformLabels(640, 480, 1)), kitchen), 0.02);
}

TEST(SimEncoder, BackgroundAndUnknownIdsEncodeAsBackground) {
  const auto gt = smallTables();
  SimImageEncoder enc(noInstanceConfusion(), gt);
  SimTextEncoder text(SimEncoderConfig{}, &gt);
  const auto bg = encode(enc, uniformLabels(320, 240, 0));
  const auto out_of_range = encode(enc, uniformLabels(320, 240, 1000));
  const auto b = text.embed("background");
  EXPECT_GT(meanCos(bg, b), 0.6);
  EXPECT_GT(meanCos(out_of_range, b), 0.6);
  EXPECT_LT(meanCos(bg, text.embed("a photo of a chair.")), 0.4);
}

// Each instance leans, in every view, towards one fixed class among the most similar of the
// scene's: an error fusion over views cannot average away.
TEST(SimEncoder, InstanceConfusionIsPersistent) {
  const auto gt = smallTables();
  SimEncoderConfig on;
  on.instance_confusion = 1.0;  // strong, so the lean is well above the view noise
  SimImageEncoder with(on, gt), without(noInstanceConfusion(), gt);
  SimVocabulary vocab(on);
  const int D = on.dim;
  std::vector<std::string> scene;  // the scene's classes other than chair
  for (const int c : std::set<int>(gt.instance_class.begin(), gt.instance_class.end()))
    if (c > 0 && gt.class_names[std::size_t(c)] != "chair") scene.push_back(gt.class_names[std::size_t(c)]);
  auto fused = [&](SimImageEncoder& enc, int instance) {  // mean over 10 views, all cells
    std::vector<float> m(std::size_t(D), 0.0f);
    for (std::size_t fr = 0; fr < 10; ++fr) {
      const auto f = encode(enc, uniformLabels(320, 240, instance), fr);
      for (std::size_t i = 0; i < f.data.size(); ++i) m[i % std::size_t(D)] += f.data[i];
    }
    sim_detail::normalise(m.data(), D);
    return m;
  };
  for (const int instance : {1, 8}) {  // two chairs
    const auto a = fused(with, instance), b = fused(without, instance);
    // The class whose cosine rises most is the confuser.
    std::string confuser;
    float rise = -1;
    for (const auto& n : scene)
      if (const float d = dot(vocab.embedding(n), a) - dot(vocab.embedding(n), b); d > rise) rise = d, confuser = n;
    EXPECT_GT(rise, 0.05) << "instance " << instance;
    // ... and it is one of chair's 5 most similar scene classes.
    std::vector<std::pair<float, std::string>> sim;
    for (const auto& n : scene) sim.emplace_back(-dot(vocab.embedding(n), vocab.embedding("chair")), n);
    std::sort(sim.begin(), sim.end());
    bool near = false;
    for (std::size_t k = 0; k < 5 && k < sim.size(); ++k) near |= sim[k].second == confuser;
    EXPECT_TRUE(near) << confuser;
    // The lean is the same in every view: frames 0 and 9 agree on it.
    const auto f0 = encode(with, uniformLabels(320, 240, instance), 0), f9 = encode(with, uniformLabels(320, 240, instance), 9);
    EXPECT_NEAR(meanCos(f0, vocab.embedding(confuser)), meanCos(f9, vocab.embedding(confuser)), 0.05);
  }
}

// The fast path (run-length histogram per cell) against the definition, computed pixel by
// pixel with the PatchFeatures cell rule, without noise.
TEST(SimEncoder, MatchesPerPixelReference) {
  SimEncoderConfig cfg;
  cfg.noise_sigma = 0;
  cfg.confusion_sigma = 0;
  cfg.instance_confusion = 0;
  auto gt = smallTables();
  SimImageEncoder enc(cfg, gt);
  SimVocabulary vocab(cfg);
  const int D = cfg.dim;
  const float pw = float(cfg.part_weight), cw = float(cfg.context_weight);
  for (const auto& [w, h] : {std::pair{640, 480}, std::pair{101, 77}, std::pair{30, 200}}) {
    const auto labels = randomLabels(w, h, unsigned(w + h));
    const auto f = encode(enc, labels, 3);
    ASSERT_EQ(f.rows, simPatchGrid(cfg, w, h).rows);
    // Frame-dominant room and scene mean, the fallbacks of the context.
    std::map<int, long> room_pixels;
    for (int v = 0; v < h; ++v)
      for (int u = 0; u < w; ++u)
        if (const int i = labels.instance.at<int>(v, u); i > 0 && gt.instance_room[std::size_t(i)] > 0)
          room_pixels[gt.instance_room[std::size_t(i)]]++;
    int frame_room = 0;
    long best = 0;
    for (const auto& [r, n] : room_pixels)
      if (n > best) frame_room = r, best = n;
    double max_err = 0;
    for (int r = 0; r < f.rows; ++r)
      for (int c = 0; c < f.cols; ++c) {
        std::vector<double> mix(std::size_t(D), 0.0);
        std::map<int, long> inst_pixels;
        for (int v = 0; v < h; ++v)
          for (int u = 0; u < w; ++u) {
            if (v * f.rows / h != r || u * f.cols / w != c) continue;
            const int i = labels.instance.at<int>(v, u), p = labels.part.at<int>(v, u);
            const int cls = gt.classOf(i);
            if (cls == 0) {
              const auto& e = vocab.embedding("background");
              for (int d = 0; d < D; ++d) mix[std::size_t(d)] += e[std::size_t(d)];
              continue;
            }
            inst_pixels[i]++;
            const auto& e = vocab.embedding(gt.class_names[std::size_t(cls)]);
            if (p > 0) {
              const auto& ep = vocab.embedding(gt.class_names[std::size_t(gt.part_class[std::size_t(p)])] + " " +
                                               gt.part_names[std::size_t(p)]);
              for (int d = 0; d < D; ++d) mix[std::size_t(d)] += (1 - pw) * e[std::size_t(d)] + pw * ep[std::size_t(d)];
            } else {
              for (int d = 0; d < D; ++d) mix[std::size_t(d)] += e[std::size_t(d)];
            }
          }
        double n = 0;
        for (double x : mix) n += x * x;
        n = std::sqrt(n);
        int dom = 0;
        long dom_n = 0;
        for (const auto& [i, k] : inst_pixels)  // ascending ids: ties go to the lowest
          if (k > dom_n) dom = i, dom_n = k;
        int room = dom > 0 ? gt.instance_room[std::size_t(dom)] : 0;
        if (room == 0) room = frame_room;
        ASSERT_GT(room, 0);  // these tables always give a room
        const auto& ctx = vocab.embedding(gt.room_types[std::size_t(room)]);
        std::vector<double> ref(static_cast<std::size_t>(D));
        double rn = 0;
        for (int d = 0; d < D; ++d) {
          ref[std::size_t(d)] = (n > 0 ? mix[std::size_t(d)] / n : 0.0) + cw * ctx[std::size_t(d)];
          rn += ref[std::size_t(d)] * ref[std::size_t(d)];
        }
        for (int d = 0; d < D; ++d)
          max_err = std::max(max_err, std::fabs(ref[std::size_t(d)] / std::sqrt(rn) - f.cell(r, c)[d]));
      }
    EXPECT_LT(max_err, 2e-5) << w << "x" << h;
  }
}

TEST(SimEncoder, RejectsMissingOrBadLabels) {
  SimImageEncoder enc(SimEncoderConfig{}, smallTables());
  EXPECT_TRUE(enc.needsGroundTruth());
  PatchFeatures f;
  EncoderInput in;
  try {
    enc.encode(in, f);
    FAIL() << "no labels must throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("labels"), std::string::npos) << e.what();
  }
  FrameLabels l;
  l.instance = cv::Mat(48, 64, CV_16UC1, cv::Scalar(1));  // wrong type
  in.labels = &l;
  EXPECT_THROW(enc.encode(in, f), std::invalid_argument);
  l = uniformLabels(64, 48, 1);
  l.part = cv::Mat(10, 10, CV_32SC1, cv::Scalar(0));  // wrong size
  EXPECT_THROW(enc.encode(in, f), std::invalid_argument);
  SimEncoderConfig bad;
  bad.part_weight = 1.5;
  EXPECT_THROW(SimImageEncoder(bad, smallTables()), std::invalid_argument);
}

// A rendered synthetic scene: real tables (classes, parts, rooms) and labels. The arg-max
// over the scene's class prompts matches the dominant class of most clean cells.
TEST(SimEncoder, ClassifiesCellsOfARenderedSyntheticScene) {
  dataset::test::TempDir dir("sim_encoder");
  auto sc = sim::test::smallScene(160, 120, 4, 5);
  sc.depth_noise = "none";
  sim::writeSyntheticDataset(sc, dir.path(), false);
  const auto ds = dataset::openDataset(dir.path());
  const auto gt = dataset::openGroundTruth(*ds);
  ASSERT_TRUE(gt);
  const auto& tables = gt->tables();
  auto enc = makeImageEncoder("sim", SimEncoderConfig{}, &tables);
  auto text = makeTextEncoder("sim", SimEncoderConfig{}, &tables);
  std::vector<std::vector<float>> prompts;
  for (const auto& n : tables.class_names) prompts.push_back(text->embed("a photo of a " + n + "."));
  int clean = 0, correct = 0;
  FrameLabels labels;
  PatchFeatures f;
  for (std::size_t i = 0; i < ds->size(); ++i) {
    gt->load(i, labels);
    EncoderInput in;
    in.labels = &labels;
    in.frame_index = i;
    enc->encode(in, f);
    ASSERT_EQ(f.rows, simPatchGrid(SimEncoderConfig{}, 160, 120).rows);
    for (int r = 0; r < f.rows; ++r)
      for (int c = 0; c < f.cols; ++c) {
        std::map<int, int> hist;
        int total = 0;
        for (int v = r * 120 / f.rows; v < (r + 1) * 120 / f.rows; ++v)
          for (int u = c * 160 / f.cols; u < (c + 1) * 160 / f.cols; ++u)
            hist[tables.classOf(labels.instance.at<int>(v, u))]++, total++;
        const auto dom = std::max_element(hist.begin(), hist.end(), [](auto& a, auto& b) { return a.second < b.second; });
        if (dom->first == 0 || dom->second < total * 9 / 10) continue;  // mixed or background
        ++clean;
        int best = 1;
        for (int k = 1; k < int(prompts.size()); ++k)
          if (!tables.class_names[std::size_t(k)].empty() && dot(prompts[std::size_t(k)], f.cell(r, c)) > dot(prompts[std::size_t(best)], f.cell(r, c)))
            best = k;
        correct += best == dom->first;
      }
  }
  ASSERT_GT(clean, 100);
  const double acc = double(correct) / clean;
  EXPECT_GT(acc, 0.6) << correct << " / " << clean;
  EXPECT_LT(acc, 1.0) << "the simulated features should not be perfect";
}

// Every tunable binds to the configuration schema with a unit and help, and can be set.
TEST(SimEncoder, ConfigBindsEveryField) {
  SimEncoderConfig cfg;
  ConfigSchema schema;
  schema.section("encoder", cfg);
  EXPECT_GE(schema.fields().size(), 20u);
  for (const auto& f : schema.fields()) EXPECT_FALSE(f.help.empty()) << f.key;
  schema.applyOverride("encoder.noise_sigma=0.2");
  schema.applyOverride("encoder.seed=42");
  schema.applyOverride("encoder.input_height=224");
  EXPECT_DOUBLE_EQ(cfg.noise_sigma, 0.2);
  EXPECT_EQ(cfg.seed, 42u);
  EXPECT_EQ(simPatchGrid(cfg, 640, 480).rows, 16);  // 224 / 14
  EXPECT_EQ(simPatchGrid(cfg, 640, 480).cols, 21);  // 298.7 / 14 = 21.3
}

TEST(NoneEncoder, GivesEmptyFeatures) {
  auto enc = makeImageEncoder("none", SimEncoderConfig{}, nullptr);
  EXPECT_EQ(enc->name(), "none");
  EXPECT_EQ(enc->dim(), 0);
  EXPECT_FALSE(enc->needsGroundTruth());
  PatchFeatures f;
  f.rows = 3, f.cols = 4, f.dim = 5;
  f.data.assign(60, 1.0f);  // leftovers of a previous frame are cleared
  cv::Mat colour(480, 640, CV_8UC3, cv::Scalar::all(0));
  EncoderInput in;
  in.colour = &colour;
  enc->encode(in, f);
  EXPECT_TRUE(f.empty());
  EXPECT_TRUE(f.data.empty());
  EXPECT_EQ(f.image_width, 640);
  EXPECT_EQ(f.image_height, 480);
}

TEST(NoneEncoder, HasNoTextSideAndUnknownNamesThrow) {
  const auto gt = smallTables();
  auto message = [](auto&& make) {
    try {
      make();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("(no exception)");
  };
  const auto unknown = message([&] { makeImageEncoder("dino", SimEncoderConfig{}, &gt); });
  EXPECT_NE(unknown.find("dino"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("clip"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("sim"), std::string::npos) << unknown;
  EXPECT_NE(unknown.find("none"), std::string::npos) << unknown;
  const auto none_text = message([&] { makeTextEncoder("none", SimEncoderConfig{}, &gt); });
  EXPECT_NE(none_text.find("sim"), std::string::npos) << none_text;
  EXPECT_NE(message([&] { makeTextEncoder("dino", SimEncoderConfig{}, &gt); }).find("valid"), std::string::npos);
  EXPECT_NE(message([&] { makeImageEncoder("sim", SimEncoderConfig{}, nullptr); }).find("ground-truth"),
            std::string::npos);
  EXPECT_EQ(makeImageEncoder("sim", SimEncoderConfig{}, &gt)->dim(), 768);
  EXPECT_EQ(makeTextEncoder("sim", SimEncoderConfig{}, nullptr)->dim(), 768);
  // The known names include the dataset's own, parts as "class part".
  const auto names = simKnownNames(&gt);
  EXPECT_TRUE(std::binary_search(names.begin(), names.end(), "chair seat"));
  EXPECT_TRUE(std::binary_search(names.begin(), names.end(), "fire extinguisher"));
  EXPECT_TRUE(std::binary_search(names.begin(), names.end(), "base cabinet"));
}

}  // namespace
}  // namespace fa::features
