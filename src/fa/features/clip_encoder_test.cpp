// The clip backend with tiny TorchScript models the test builds (no weights, no Python).
#include "fa/features/clip_encoder.hpp"
#include "fa/sim/test_scene.hpp"

#include <cmath>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "fa/core/error.hpp"
#include "fa/dataset/test_util.hpp"
#include "fa/sim/writer.hpp"

namespace fa::features {
namespace {

using dataset::test::TempDir;
using dataset::test::quoted;
using dataset::test::runFa;

const std::filesystem::path kVocab = std::filesystem::path(FA_SHARED_DATA_DIR) / "clip" / "bpe_simple_vocab_16e6.txt.gz";

TEST(ClipEncoder, TinyImageModelMeetsTheContract) {
  TempDir dir("clip");
  writeTinyClipModels(dir.path(), 24);
  ClipConfig cfg;
  cfg.models = dir.path().string();
  auto enc = makeClipImageEncoder(cfg);
  EXPECT_EQ(enc->dim(), 24);  // read from the model
  cv::Mat colour(480, 640, CV_8UC3);
  cv::randu(colour, 0, 255);
  PatchFeatures a, b;
  enc->encode({&colour, nullptr, nullptr, 0}, a);
  EXPECT_EQ(a.rows, 24);
  EXPECT_EQ(a.cols, 32);  // 640x480 -> 448x336 -> 32x24
  EXPECT_EQ(a.image_width, 640);
  for (int r = 0; r < a.rows; ++r)
    for (int c = 0; c < a.cols; ++c) {
      double n2 = 0;
      for (int d = 0; d < a.dim; ++d) n2 += double(a.cell(r, c)[d]) * a.cell(r, c)[d];
      ASSERT_NEAR(n2, 1.0, 1e-4);
    }
  enc->encode({&colour, nullptr, nullptr, 1}, b);
  EXPECT_EQ(a.data, b.data);  // deterministic
  cv::Mat wide(680, 1200, CV_8UC3, cv::Scalar(10, 200, 30));
  enc->encode({&wide, nullptr, nullptr, 0}, a);
  EXPECT_EQ(a.rows, 24);
  EXPECT_EQ(a.cols, 42);
}

TEST(ClipEncoder, TinyTextModelEmbedsAndCaches) {
  if (!std::filesystem::exists(kVocab)) GTEST_SKIP() << "../shared/data/clip is absent";
  TempDir dir("cliptext");
  writeTinyClipModels(dir.path(), 16);
  std::filesystem::copy_file(kVocab, dir / kVocab.filename().string());
  ClipConfig cfg;
  cfg.models = dir.path().string();
  auto text = makeClipTextEncoder(cfg);
  EXPECT_EQ(text->dim(), 16);
  const auto a = text->embed("a photo of a chair."), b = text->embed("a photo of a chair."), c = text->embed("kitchen");
  ASSERT_EQ(a.size(), 16u);
  EXPECT_EQ(a, b);
  double n2 = 0, dot = 0;
  for (std::size_t i = 0; i < a.size(); ++i) n2 += double(a[i]) * a[i], dot += double(a[i]) * c[i];
  EXPECT_NEAR(n2, 1.0, 1e-5);
  EXPECT_LT(dot, 0.999);
}

TEST(ClipEncoder, MissingOrWrongModelsAreRejectedByName) {
  TempDir dir("clipbad");
  ClipConfig cfg;
  cfg.models = dir.path().string();
  try {
    makeClipImageEncoder(cfg);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("clip_image.pt"), std::string::npos) << e.what();
  }
  dataset::test::writeText(dir / "clip_image.pt", "not a model");
  EXPECT_THROW(makeClipImageEncoder(cfg), InputError);
  // A model of the wrong contract (the text model loaded as the image model).
  writeTinyClipModels(dir.path(), 8);
  cfg.image_model = "clip_text.pt";
  try {
    makeClipImageEncoder(cfg);
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("clip_text.pt"), std::string::npos) << e.what();
  }
}

// The device setting: cpu runs; a device this libtorch cannot use is refused by setting name
// (Debian's libtorch has no CUDA; with a CUDA build the same code path runs on the GPU).
TEST(ClipEncoder, DeviceSetting) {
  TempDir dir("clipdevice");
  writeTinyClipModels(dir.path(), 8);
  ClipConfig cfg;
  cfg.models = dir.path().string();
  cfg.device = "cpu";
  EXPECT_EQ(makeClipImageEncoder(cfg)->dim(), 8);
  for (const char* bad : {"tpu", "cuda:x", hasCuda() ? "cuda:99" : "cuda"}) {
    cfg.device = bad;
    try {
      makeClipImageEncoder(cfg);
      FAIL() << bad;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("clip.device"), std::string::npos) << e.what();
    }
  }
}

// fa map with the clip encoder and the tiny models, then fa query on the saved map.
TEST(ClipEncoder, MapAndQueryWithTinyModels) {
  if (!std::filesystem::exists(kVocab)) GTEST_SKIP() << "../shared/data/clip is absent";
  TempDir dir("clipmap");
  auto sc = sim::test::smallScene(128, 96, 8, 5);
  sim::writeSyntheticDataset(sc, dir / "scene", false);
  const auto t = runFa("models tiny " + quoted(dir / "models") + " --vocab " + quoted(kVocab));
  ASSERT_EQ(t.exit_code, 0) << t.err;
  const auto m = runFa("map -q " + quoted(dir / "scene") + " --out " + quoted(dir / "map") + " --encoder clip --models " +
                       quoted(dir / "models"));
  ASSERT_EQ(m.exit_code, 0) << m.err;
  // The map remembers its encoder and model folder: the query needs neither repeated.
  const auto q = runFa("query -q " + quoted(dir / "map") + " chair --json");
  ASSERT_EQ(q.exit_code, 0) << q.err;
  const auto j = nlohmann::json::parse(q.out);
  EXPECT_FALSE(j["top"].empty());
  // An explicit model folder still wins (here a wrong one: refused, naming it).
  const auto wrong = runFa("query -q " + quoted(dir / "map") + " chair --set clip.models=" + quoted(dir / "nowhere"));
  EXPECT_NE(wrong.exit_code, 0);
  EXPECT_NE(wrong.err.find("nowhere"), std::string::npos) << wrong.err;
}

}  // namespace
}  // namespace fa::features
