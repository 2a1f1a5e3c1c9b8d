// EfficientSAM's everything-mode post-processing on hand-made decoder outputs with known
// survivors, the efficientsam backend with the tiny TorchScript model, and end to end.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/script.h>

#include "fa/core/error.hpp"
#include "fa/features/clip_encoder.hpp"  // hasCuda()
#include "fa/dataset/test_util.hpp"
#include "fa/segments/efficientsam_segmenter.hpp"
#include "fa/segments/everything.hpp"
#include "fa/segments/segmenters.hpp"
#include "fa/sim/test_scene.hpp"
#include "fa/sim/writer.hpp"

namespace fa::segments {
namespace {

using dataset::test::TempDir;
namespace test = dataset::test;

constexpr int kSize = 64;  // decoded side in these cases

// Logits of a disc (centre cx, cy, radius r in decoded pixels): slope `s` per pixel.
void disc(float* plane, float cx, float cy, float r, float s) {
  for (int y = 0; y < kSize; ++y)
    for (int x = 0; x < kSize; ++x) plane[y * kSize + x] = s * (r - std::hypot(x + 0.5f - cx, y + 0.5f - cy));
}

struct Decoded {
  int queries;
  std::vector<float> logits, iou;
  explicit Decoded(int q) : queries(q), logits(std::size_t(q) * 3 * kSize * kSize, -10.f), iou(std::size_t(q) * 3, 0.f) {}
  float* plane(int q, int k) { return logits.data() + (std::size_t(q) * 3 + std::size_t(k)) * kSize * kSize; }
};

TEST(Everything, PromptGridAtCellCentres) {
  const auto g = promptGrid(2, 100, 50);
  ASSERT_EQ(g.size(), 4u);
  EXPECT_FLOAT_EQ(g[0].x, 25.f);
  EXPECT_FLOAT_EQ(g[0].y, 12.5f);
  EXPECT_FLOAT_EQ(g[3].x, 75.f);
  EXPECT_FLOAT_EQ(g[3].y, 37.5f);
}

TEST(Everything, StabilityCountsTheTwoThresholds) {
  const std::vector<float> l = {2.f, 0.5f, -0.5f, -2.f};  // > +1: 1; > -1: 3
  EXPECT_FLOAT_EQ(stabilityScore(l.data(), l.size(), 1.f), 1.f / 3.f);
  const std::vector<float> none = {-5.f, -5.f};
  EXPECT_EQ(stabilityScore(none.data(), none.size(), 1.f), 0.f);
}

TEST(Everything, KeepsTheBestCandidateAndFiltersByIoUAndStability) {
  EfficientSamConfig cfg;
  cfg.min_region_px = 0;
  Decoded d(4);
  // Query 0: candidate 2 has the best IoU (candidates are not sorted) and is a steep disc: kept.
  disc(d.plane(0, 0), 16, 16, 6, 20), disc(d.plane(0, 1), 16, 16, 9, 20), disc(d.plane(0, 2), 16, 16, 12, 20);
  d.iou[0] = 0.75f, d.iou[1] = 0.8f, d.iou[2] = 0.95f;
  // Query 1: steep but predicted IoU 0.6 < 0.7: dropped.
  disc(d.plane(1, 0), 48, 16, 8, 20);
  d.iou[3] = 0.6f;
  // Query 2: good IoU but shallow logits (stability (r-1/s)^2/(r+1/s)^2 with s = 0.2 is low): dropped.
  disc(d.plane(2, 0), 16, 48, 8, 0.2f);
  d.iou[6] = 0.9f;
  // Query 3: a steep disc far from the others: kept.
  disc(d.plane(3, 1), 48, 48, 7, 20);
  d.iou[10] = 0.85f;
  MaskSet out;
  selectEverythingMasks(d.logits.data(), d.iou.data(), d.queries, kSize, 128, 128, cfg, out);
  ASSERT_EQ(out.masks.size(), 2u);
  EXPECT_EQ(out.width, 128);
  // Sorted by score: query 0's candidate 2 (radius 12 decoded px = 24 image px) first.
  EXPECT_FLOAT_EQ(out.masks[0].score, 0.95f);
  EXPECT_NEAR(out.masks[0].area, M_PI * 24 * 24, 0.05 * M_PI * 24 * 24);
  EXPECT_NEAR(out.masks[0].box.x + out.masks[0].box.width / 2.0, 32, 2);
  EXPECT_FLOAT_EQ(out.masks[1].score, 0.85f);
  EXPECT_NEAR(out.masks[1].box.x + out.masks[1].box.width / 2.0, 96, 2);
  EXPECT_NEAR(out.masks[1].box.y + out.masks[1].box.height / 2.0, 96, 2);
}

TEST(Everything, SuppressesDuplicates) {
  EfficientSamConfig cfg;
  cfg.min_region_px = 0;
  Decoded d(2);
  disc(d.plane(0, 0), 30, 30, 10, 20);
  disc(d.plane(1, 0), 31, 30, 10, 20);  // nearly the same disc, lower IoU: suppressed
  d.iou[0] = 0.9f, d.iou[3] = 0.8f;
  MaskSet out;
  selectEverythingMasks(d.logits.data(), d.iou.data(), 2, kSize, 64, 64, cfg, out);
  ASSERT_EQ(out.masks.size(), 1u);
  EXPECT_FLOAT_EQ(out.masks[0].score, 0.9f);
  cfg.nms_iou = 0.99f;  // looser suppression keeps both
  selectEverythingMasks(d.logits.data(), d.iou.data(), 2, kSize, 64, 64, cfg, out);
  EXPECT_EQ(out.masks.size(), 2u);
}

TEST(Everything, RemovesSmallHolesAndIslands) {
  cv::Mat m(60, 60, CV_8UC1, cv::Scalar(0));
  cv::rectangle(m, cv::Rect(5, 5, 30, 30), cv::Scalar(255), cv::FILLED);  // 900 px object
  cv::rectangle(m, cv::Rect(15, 15, 3, 3), cv::Scalar(0), cv::FILLED);     // 9 px hole
  cv::rectangle(m, cv::Rect(50, 50, 4, 4), cv::Scalar(255), cv::FILLED);   // 16 px island
  cv::rectangle(m, cv::Rect(0, 40, 3, 3), cv::Scalar(0), cv::FILLED);      // nothing (background)
  EXPECT_TRUE(removeSmallRegions(m, 20));
  EXPECT_EQ(cv::countNonZero(m), 900);  // hole filled, island gone
  EXPECT_EQ(m.at<std::uint8_t>(16, 16), 255);
  EXPECT_EQ(m.at<std::uint8_t>(51, 51), 0);
  EXPECT_FALSE(removeSmallRegions(m, 20));  // nothing left to change
  // A large hole stays a hole.
  cv::rectangle(m, cv::Rect(10, 10, 10, 10), cv::Scalar(0), cv::FILLED);
  EXPECT_FALSE(removeSmallRegions(m, 20));
  EXPECT_EQ(cv::countNonZero(m), 800);
}

TEST(Everything, ConfigIsValidated) {
  EfficientSamConfig cfg;
  cfg.grid = 0;
  try {
    cfg.validate();
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("efficientsam.grid"), std::string::npos) << e.what();
  }
}

// ---- the backend with the tiny TorchScript model -------------------------------------

cv::Mat colourImage(int w, int h) {
  cv::Mat c(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) c.at<cv::Vec3b>(y, x) = cv::Vec3b(std::uint8_t(x * 2), std::uint8_t(y * 2), 90);
  return c;
}

TEST(EfficientSam, TinyModelGivesOneDiscPerPrompt) {
  TempDir dir("esam");
  writeTinyEfficientSamModel(dir.path());
  EfficientSamConfig cfg;
  cfg.models = dir.path().string();
  cfg.grid = 3;
  auto seg = makeEfficientSamSegmenter(cfg, 120, 90);
  EXPECT_EQ(seg->name(), "efficientsam");
  const cv::Mat colour = colourImage(120, 90);
  SegmenterInput in;
  in.colour = &colour;
  MaskSet a, b;
  seg->segment(in, a);
  seg->segment(in, b);
  // The tiny model's best candidate is the middle disc (radius 0.12 of each side) around each
  // of the 9 prompts; neighbours are 1/3 apart, so none suppresses another.
  ASSERT_EQ(a.masks.size(), 9u);
  EXPECT_EQ(a.width, 120);
  EXPECT_EQ(a.height, 90);
  const auto grid = promptGrid(3, 120, 90);
  for (const auto& p : grid) {
    bool found = false;
    for (const auto& m : a.masks) {
      const cv::Point c(m.box.x + m.box.width / 2, m.box.y + m.box.height / 2);
      found = found || (std::abs(c.x - p.x) <= 2 && std::abs(c.y - p.y) <= 2);
    }
    EXPECT_TRUE(found) << p;
  }
  const double ellipse = M_PI * 0.12 * 120 * 0.12 * 90;
  EXPECT_NEAR(a.masks[4].area, ellipse, 0.1 * ellipse);
  EXPECT_NEAR(a.masks[0].score, 1.0 / (1.0 + std::exp(-2.5)), 1e-5);
  // Deterministic.
  ASSERT_EQ(b.masks.size(), a.masks.size());
  for (std::size_t i = 0; i < a.masks.size(); ++i) {
    EXPECT_EQ(a.masks[i].box, b.masks[i].box);
    EXPECT_EQ(cv::countNonZero(a.masks[i].pixels != b.masks[i].pixels), 0);
  }
  // Half resolution: the same masks within the resampling, at full image size.
  cfg.half_resolution = true;
  auto half = makeEfficientSamSegmenter(cfg, 120, 90);
  MaskSet h;
  half->segment(in, h);
  ASSERT_EQ(h.masks.size(), 9u);
  EXPECT_EQ(h.width, 120);
  EXPECT_NEAR(h.masks[4].area, a.masks[4].area, 0.1 * a.masks[4].area);
}

TEST(EfficientSam, ModelsOutsideTheContractAreRejected) {
  TempDir dir("esambad");
  EfficientSamConfig cfg;
  cfg.models = dir.path().string();
  auto expectError = [&](const std::string& needle) {
    try {
      makeEfficientSamSegmenter(cfg, 64, 48);
      FAIL() << "accepted a model without " << needle;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("efficientsam.pt"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  expectError("not found");
  {
    torch::jit::Module m("NoMethods");
    m.define("def forward(self, x):\n    return x\n");
    m.save((dir / "efficientsam.pt").string());
  }
  expectError("get_image_embeddings");
  {
    torch::jit::Module m("WrongShape");  // masks of 2 candidates instead of 3
    m.define(R"(
def get_image_embeddings(self, images):
    return torch.adaptive_avg_pool2d(images, [64, 64])

def predict_masks(self, emb, points, labels, multimask: bool, input_h: int, input_w: int, output_h: int, output_w: int):
    b = points.size(0)
    q = points.size(1)
    return torch.zeros(b, q, 2, output_h, output_w), torch.zeros(b, q, 2)
)");
    m.save((dir / "efficientsam.pt").string());
  }
  expectError("contract is (1,36,3,256,256)");
  std::filesystem::path garbage = dir / "efficientsam.pt";
  test::writeText(garbage, "not a model");
  expectError("not a loadable TorchScript model");
}

TEST(EfficientSam, DeviceSetting) {
  TempDir dir("esamdevice");
  writeTinyEfficientSamModel(dir.path());
  EfficientSamConfig cfg;
  cfg.models = dir.path().string();
  EXPECT_NO_THROW(makeEfficientSamSegmenter(cfg, 64, 48));  // cpu
  cfg.device = features::hasCuda() ? "cuda:99" : "cuda";
  try {
    makeEfficientSamSegmenter(cfg, 64, 48);
    FAIL() << "accepted " << cfg.device;
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("efficientsam.device"), std::string::npos) << e.what();
  }
}

// fa map with both real backends and the tiny models, then fa query on the saved map.
TEST(EfficientSam, MapAndQueryWithTinyModels) {
  const auto vocab = std::filesystem::path(FA_SHARED_DATA_DIR) / "clip" / "bpe_simple_vocab_16e6.txt.gz";
  if (!std::filesystem::exists(vocab)) GTEST_SKIP() << "../shared/data/clip is absent";
  TempDir dir("esammap");
  auto sc = sim::test::smallScene(128, 96, 8, 5);
  sim::writeSyntheticDataset(sc, dir / "scene", false);
  const auto t = test::runFa("models tiny " + test::quoted(dir / "models") + " --vocab " + test::quoted(vocab));
  ASSERT_EQ(t.exit_code, 0) << t.err;
  const auto m = test::runFa("map -q " + test::quoted(dir / "scene") + " --out " + test::quoted(dir / "map") +
                             " --encoder clip --segmenter efficientsam --models " + test::quoted(dir / "models"));
  ASSERT_EQ(m.exit_code, 0) << m.err;
  const auto j_map = nlohmann::json::parse(std::ifstream(dir / "map" / "map.json"));
  EXPECT_GT(j_map["segments"].get<int>(), 0) << j_map.dump();
  const auto q = test::runFa("query -q " + test::quoted(dir / "map") + " chair --json --set clip.models=" +
                             test::quoted(dir / "models"));
  ASSERT_EQ(q.exit_code, 0) << q.err;
  const auto j = nlohmann::json::parse(q.out);
  EXPECT_FALSE(j["top"].empty());
}

}  // namespace
}  // namespace fa::segments
