// Loop candidates by descriptor votes: a keyframe whose descriptors are noisy copies of an
// older one's is found first; unrelated keyframes score near zero; max_id is respected.
#include "fa/slam/keyframe_database.hpp"

#include <random>

#include <gtest/gtest.h>

namespace fa::slam {
namespace {

cv::Mat randomDescriptors(int n, std::mt19937& rng) {
  cv::Mat d(n, 32, CV_8UC1);
  std::uniform_int_distribution<int> byte(0, 255);
  for (int r = 0; r < n; ++r)
    for (int c = 0; c < 32; ++c) d.at<std::uint8_t>(r, c) = std::uint8_t(byte(rng));
  return d;
}

/// Flips each bit with probability p (two views of one point differ in ~10-15 % of the bits).
cv::Mat flipBits(const cv::Mat& d, double p, std::mt19937& rng) {
  cv::Mat out = d.clone();
  std::bernoulli_distribution flip(p);
  for (int r = 0; r < out.rows; ++r)
    for (int c = 0; c < 32; ++c)
      for (int b = 0; b < 8; ++b)
        if (flip(rng)) out.at<std::uint8_t>(r, c) ^= std::uint8_t(1 << b);
  return out;
}

TEST(KeyframeDatabase, FindsTheKeyframeANoisyViewCameFrom) {
  std::mt19937 rng(7);
  KeyframeDatabase db;
  std::vector<cv::Mat> kfs;
  for (int k = 0; k < 50; ++k) {
    kfs.push_back(randomDescriptors(500, rng));
    db.add(std::uint64_t(k), kfs.back());
  }
  const cv::Mat query = flipBits(kfs[17], 0.12, rng);
  const auto c = db.query(query, 49, 3, 0.0);
  ASSERT_FALSE(c.empty());
  EXPECT_EQ(c[0].id, 17u);
  std::printf("database: best %.3f, second %.3f\n", c[0].score, c.size() > 1 ? c[1].score : 0.0);
  EXPECT_GT(c[0].score, 0.5);
  // Unrelated keyframes of 500 descriptors collect chance votes: 1 - exp(-16 * 500 / 65536) = 0.115.
  if (c.size() > 1) EXPECT_LT(c[1].score, 0.25);
  // Keyframes newer than max_id are not candidates; min_score filters.
  const auto older = db.query(query, 10, 3, 0.0);
  for (const auto& x : older) EXPECT_LE(x.id, 10u);
  EXPECT_TRUE(db.query(query, 10, 3, 0.2).empty());
}

TEST(KeyframeDatabase, RejectsForeignDescriptorsAndOutOfOrderIds) {
  KeyframeDatabase db;
  EXPECT_THROW(db.add(0, cv::Mat(10, 64, CV_32FC1)), std::invalid_argument);
  db.add(3, cv::Mat(5, 32, CV_8UC1, cv::Scalar(1)));
  EXPECT_THROW(db.add(3, cv::Mat(5, 32, CV_8UC1, cv::Scalar(1))), std::invalid_argument);
  EXPECT_THROW(db.query(cv::Mat(2, 16, CV_8UC1), 5, 1, 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace fa::slam
