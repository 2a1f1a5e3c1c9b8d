#include "fa/features/segment_table.hpp"

#include <cmath>
#include <fstream>
#include <map>
#include <random>

#include <gtest/gtest.h>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/dataset/test_util.hpp"

namespace fa::features {
namespace {

PatchFeatures randomFeatures(int rows, int cols, int dim, int W, int H, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n;
  PatchFeatures F;
  F.rows = rows, F.cols = cols, F.dim = dim, F.image_width = W, F.image_height = H;
  F.data.resize(std::size_t(rows * cols * dim));
  for (auto& x : F.data) x = n(rng);
  return F;
}

cv::Mat randomIds(int W, int H, int n_ids, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  cv::Mat K(H, W, CV_32SC1, cv::Scalar(0));
  for (int k = 0; k < 3 * n_ids; ++k) {
    const int x = int(rng() % W), y = int(rng() % H), w = 1 + int(rng() % (W / 2)), h = 1 + int(rng() % (H / 2));
    K(cv::Rect(x, y, std::min(w, W - x), std::min(h, H - y))).setTo(int(1 + rng() % n_ids));
  }
  return K;
}

// The slow, obviously correct reference: materialise every pixel's feature (nearest cell or
// bilinear interpolation of the cell-centre features) and average per id.
std::map<std::uint32_t, std::pair<double, std::vector<double>>> referenceSums(const cv::Mat& K, const PatchFeatures& F,
                                                                              bool bilinear) {
  std::map<std::uint32_t, std::pair<double, std::vector<double>>> out;
  const int W = K.cols, H = K.rows;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const auto id = std::uint32_t(K.at<int>(v, u));
      if (!id) continue;
      std::vector<double> f(std::size_t(F.dim), 0.0);
      if (!bilinear) {
        const float* c = F.cell(v * F.rows / H, u * F.cols / W);
        for (int d = 0; d < F.dim; ++d) f[std::size_t(d)] = c[d];
      } else {
        const double gx = std::clamp((u + 0.5) * F.cols / W - 0.5, 0.0, double(F.cols - 1));
        const double gy = std::clamp((v + 0.5) * F.rows / H - 0.5, 0.0, double(F.rows - 1));
        const int x0 = std::min(int(gx), F.cols - 2), y0 = std::min(int(gy), F.rows - 2);
        const double ax = gx - x0, ay = gy - y0;
        for (int d = 0; d < F.dim; ++d)
          f[std::size_t(d)] = (1 - ax) * (1 - ay) * F.cell(y0, x0)[d] + ax * (1 - ay) * F.cell(y0, x0 + 1)[d] +
                              (1 - ax) * ay * F.cell(y0 + 1, x0)[d] + ax * ay * F.cell(y0 + 1, x0 + 1)[d];
      }
      auto& [n, sum] = out[id];
      if (sum.empty()) sum.assign(std::size_t(F.dim), 0.0);
      n += 1;
      for (int d = 0; d < F.dim; ++d) sum[std::size_t(d)] += f[std::size_t(d)];
    }
  return out;
}

void expectMatchesReference(const std::string& sampling) {
  const int W = 64, H = 48, dim = 16;
  FusionConfig cfg;
  cfg.sampling = sampling;
  cfg.storage = "fp32";
  SegmentTable table(dim, cfg);
  std::map<std::uint32_t, std::pair<double, std::vector<double>>> total;
  for (int frame = 0; frame < 4; ++frame) {
    const auto F = randomFeatures(6, 8, dim, W, H, 10 + frame);
    const auto K = randomIds(W, H, 5, 20 + frame);
    table.fuse(K, F, frame);
    for (auto& [id, ns] : referenceSums(K, F, sampling == "bilinear")) {
      auto& [n, sum] = total[id];
      if (sum.empty()) sum.assign(std::size_t(dim), 0.0);
      n += ns.first;
      for (int d = 0; d < dim; ++d) sum[std::size_t(d)] += ns.second[std::size_t(d)];
    }
  }
  ASSERT_EQ(table.size(), total.size());
  std::vector<float> f(dim);
  for (auto& [id, ns] : total) {
    const int r = table.row(id);
    ASSERT_GE(r, 0);
    EXPECT_NEAR(table.segments()[std::size_t(r)].pixels, ns.first, 1e-3);
    // Equation (1) over several frames is the overall mean: compare directions.
    table.feature(std::size_t(r), f.data());
    double norm = 0;
    for (double x : ns.second) norm += x * x;
    norm = std::sqrt(norm);
    for (int d = 0; d < dim; ++d) EXPECT_NEAR(f[std::size_t(d)], ns.second[std::size_t(d)] / norm, 2e-4) << sampling;
  }
}

TEST(SegmentTable, NearestFusionEqualsPerPixelMean) { expectMatchesReference("nearest"); }
TEST(SegmentTable, BilinearFusionEqualsPerPixelMean) { expectMatchesReference("bilinear"); }

TEST(SegmentTable, Fp16StaysCloseToFp32) {
  FusionConfig c16, c32;
  c32.storage = "fp32";
  SegmentTable a(32, c16), b(32, c32);
  for (int frame = 0; frame < 5; ++frame) {
    const auto F = randomFeatures(6, 8, 32, 64, 48, frame);
    const auto K = randomIds(64, 48, 6, 100 + frame);
    a.fuse(K, F, frame);
    b.fuse(K, F, frame);
  }
  ASSERT_EQ(a.size(), b.size());
  const auto A = a.featureMatrix(), B = b.featureMatrix();
  for (Eigen::Index r = 0; r < A.rows(); ++r) EXPECT_GT(A.row(r).dot(B.row(r)), 0.9999f);
  EXPECT_LT(a.featureBytes() * 2, b.featureBytes() + 64);
}

TEST(SegmentTable, CosinesMatchTheRowByRowReference) {
  // The fast similarity against feature() row by row in double, fp16 and fp32 storage, a
  // dimension that is not a multiple of 8, and a segment without features.
  for (const char* storage : {"fp16", "fp32"}) {
    FusionConfig c;
    c.storage = storage;
    SegmentTable t(37, c);
    for (int frame = 0; frame < 4; ++frame) t.fuse(randomIds(64, 48, 9, 200 + frame), randomFeatures(6, 8, 37, 64, 48, frame), frame);
    const cv::Mat none(48, 64, CV_32SC1, cv::Scalar(4242));
    t.fuse(none, PatchFeatures{}, 9);  // a segment with pixels but no feature
    std::mt19937 rng(5);
    std::normal_distribution<float> g;
    std::vector<float> q(37);
    double n = 0;
    for (auto& v : q) v = g(rng), n += double(v) * v;
    for (auto& v : q) v = float(v / std::sqrt(n));
    std::vector<float> fast(t.size());
    t.cosines(q.data(), fast.data());
    std::vector<float> f(37);
    int without = 0;
    for (std::size_t r = 0; r < t.size(); ++r) {
      t.feature(r, f.data());
      double dot = 0, nf = 0;
      for (int i = 0; i < 37; ++i) dot += double(f[std::size_t(i)]) * q[std::size_t(i)], nf += double(f[std::size_t(i)]) * f[std::size_t(i)];
      if (nf == 0) {
        EXPECT_EQ(fast[r], -1.f) << storage << " row " << r;
        ++without;
      } else {
        EXPECT_NEAR(fast[r], dot, 2e-6) << storage << " row " << r;
      }
    }
    EXPECT_GT(t.size(), 2u) << storage;
    EXPECT_EQ(without, 1) << storage;
  }
}

TEST(SegmentTable, NoFusionKeepsTheFirstFeature) {
  FusionConfig cfg;
  cfg.fuse = false;
  cfg.storage = "fp32";
  SegmentTable t(8, cfg);
  cv::Mat K(48, 64, CV_32SC1, cv::Scalar(7));
  const auto F0 = randomFeatures(6, 8, 8, 64, 48, 1), F1 = randomFeatures(6, 8, 8, 64, 48, 2);
  t.fuse(K, F0, 0);
  const auto first = t.featureMatrix();
  t.fuse(K, F1, 1);
  EXPECT_EQ((t.featureMatrix() - first).norm(), 0.f);
  EXPECT_EQ(t.segments()[0].pixels, 2.0 * 64 * 48);
}

TEST(SegmentTable, EmptyFramesAndUnknownIdsLeaveNoNaN) {
  SegmentTable t(8);
  cv::Mat K(48, 64, CV_32SC1, cv::Scalar(0));
  K(cv::Rect(0, 0, 10, 10)).setTo(-1);  // kNotMapped bits: not a segment
  const auto F = randomFeatures(6, 8, 8, 64, 48, 3);
  const auto st = t.fuse(K, F, 0);
  EXPECT_EQ(st.segments, 0);
  EXPECT_EQ(t.size(), 0u);
  K(cv::Rect(20, 20, 5, 5)).setTo(3);
  t.fuse(K, F, 1);
  ASSERT_EQ(t.size(), 1u);
  EXPECT_TRUE(t.featureMatrix().allFinite());
  EXPECT_EQ(t.nextId(), 4u);
}

TEST(SegmentTable, SaveLoadRoundTripAndBadFiles) {
  const dataset::test::TempDir dir("segtab");
  SegmentTable t(16);
  for (int frame = 0; frame < 3; ++frame) t.fuse(randomIds(64, 48, 4, 50 + frame), randomFeatures(6, 8, 16, 64, 48, frame), frame);
  const auto file = dir / "segments.fasegs";
  t.save(file);
  const auto u = SegmentTable::load(file);
  ASSERT_EQ(u.size(), t.size());
  EXPECT_EQ(u.nextId(), t.nextId());
  EXPECT_EQ((u.featureMatrix() - t.featureMatrix()).norm(), 0.f);
  for (std::size_t r = 0; r < t.size(); ++r) {
    EXPECT_EQ(u.segments()[r].id, t.segments()[r].id);
    EXPECT_EQ(u.segments()[r].pixels, t.segments()[r].pixels);
  }
  u.save(dir / "again.fasegs");
  const auto a = readFileBytes(file), b = readFileBytes(dir / "again.fasegs");
  EXPECT_EQ(a, b);
  // Truncated, flipped and foreign files.
  writeFileAtomic(dir / "short.fasegs", a.data(), a.size() - 10);
  EXPECT_THROW(SegmentTable::load(dir / "short.fasegs"), InputError);
  auto c = a;
  c[c.size() / 2] ^= 0x40;
  writeFileAtomic(dir / "flip.fasegs", c.data(), c.size());
  EXPECT_THROW(SegmentTable::load(dir / "flip.fasegs"), InputError);
  writeFileAtomic(dir / "foreign.fasegs", std::string("ply\nformat binary_little_endian 1.0\n"));
  try {
    SegmentTable::load(dir / "foreign.fasegs");
    FAIL();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("foreign.fasegs"), std::string::npos);
  }
  EXPECT_THROW(SegmentTable::load(dir / "missing.fasegs"), InputError);
}

}  // namespace
}  // namespace fa::features
