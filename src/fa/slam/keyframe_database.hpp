#pragma once
// Loop-closure candidates by descriptor votes (issue 6): an inverted index of the keyframes'
// ORB descriptors by multi-index hashing (Norouzi, Punjani and Fleet, "Fast search in Hamming
// space with multi-index hashing", CVPR 2012).
//
// Each 256-bit descriptor is cut into 16 chunks of 16 bits. A query descriptor votes once for
// every keyframe that holds a descriptor equal to it on at least one chunk. Two descriptors of
// one scene point differ in roughly 10-15 % of their bits, so they share some chunk with high
// probability; unrelated descriptors share a given chunk with probability about 2^-16. A
// keyframe's score is the fraction of the query's descriptors that voted for it.
//
// Why by hand: Debian bookworm packages no bag-of-words library for binary descriptors
// (DBoW2 / DBoW3 are not packaged), and OpenCV's FLANN LSH index cannot grow keyframe by
// keyframe without being rebuilt.
#include <cstdint>
#include <unordered_map>
#include <vector>

#include <opencv2/core.hpp>

namespace fa::slam {

class KeyframeDatabase {
 public:
  static constexpr int kDescriptorBytes = 32;  ///< ORB
  static constexpr int kChunks = kDescriptorBytes / 2;

  /// Adds a keyframe's descriptors (CV_8UC1, 32 bytes per row). Ids must increase.
  void add(std::uint64_t id, const cv::Mat& descriptors);

  struct Candidate {
    std::uint64_t id = 0;
    double score = 0;  ///< fraction of the query's descriptors that voted for it
  };
  /// The keyframes with id <= max_id, best score first, at most max_results of them, each with
  /// a score of at least min_score.
  std::vector<Candidate> query(const cv::Mat& descriptors, std::uint64_t max_id, std::size_t max_results,
                               double min_score) const;
  std::size_t size() const { return ids_.size(); }

 private:
  static std::uint32_t key(int chunk, const std::uint8_t* d) {
    return std::uint32_t(chunk) << 16 | std::uint32_t(d[2 * chunk]) << 8 | d[2 * chunk + 1];
  }
  std::unordered_map<std::uint32_t, std::vector<std::uint32_t>> index_;  // chunk key -> keyframe indices (once each)
  std::vector<std::uint64_t> ids_;
  // Scratch of query(): votes and the last query descriptor that voted, per keyframe.
  mutable std::vector<std::uint32_t> votes_, last_voter_;
};

}  // namespace fa::slam
