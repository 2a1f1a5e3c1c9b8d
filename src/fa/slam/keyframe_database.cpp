#include "fa/slam/keyframe_database.hpp"

#include <algorithm>
#include <stdexcept>

namespace fa::slam {

void KeyframeDatabase::add(std::uint64_t id, const cv::Mat& descriptors) {
  if (!descriptors.empty() && (descriptors.type() != CV_8UC1 || descriptors.cols != kDescriptorBytes))
    throw std::invalid_argument("KeyframeDatabase::add: descriptors must be CV_8UC1 with 32 bytes per row (ORB)");
  if (!ids_.empty() && id <= ids_.back()) throw std::invalid_argument("KeyframeDatabase::add: keyframe ids must increase");
  const auto index = std::uint32_t(ids_.size());
  ids_.push_back(id);
  for (int r = 0; r < descriptors.rows; ++r) {
    const std::uint8_t* d = descriptors.ptr<std::uint8_t>(r);
    for (int c = 0; c < kChunks; ++c) {
      auto& list = index_[key(c, d)];
      if (list.empty() || list.back() != index) list.push_back(index);
    }
  }
}

std::vector<KeyframeDatabase::Candidate> KeyframeDatabase::query(const cv::Mat& descriptors, std::uint64_t max_id,
                                                                 std::size_t max_results, double min_score) const {
  std::vector<Candidate> out;
  if (descriptors.empty() || ids_.empty()) return out;
  if (descriptors.type() != CV_8UC1 || descriptors.cols != kDescriptorBytes)
    throw std::invalid_argument("KeyframeDatabase::query: descriptors must be CV_8UC1 with 32 bytes per row (ORB)");
  // Keyframes up to max_id: a prefix of ids_ (ids increase).
  const auto n = std::size_t(std::upper_bound(ids_.begin(), ids_.end(), max_id) - ids_.begin());
  if (n == 0) return out;
  votes_.assign(n, 0);
  last_voter_.assign(n, ~0u);
  for (int r = 0; r < descriptors.rows; ++r) {
    const std::uint8_t* d = descriptors.ptr<std::uint8_t>(r);
    for (int c = 0; c < kChunks; ++c) {
      const auto it = index_.find(key(c, d));
      if (it == index_.end()) continue;
      for (std::uint32_t k : it->second) {
        if (k >= n) break;  // lists are in keyframe order
        if (last_voter_[k] == std::uint32_t(r)) continue;
        last_voter_[k] = std::uint32_t(r);
        ++votes_[k];
      }
    }
  }
  for (std::size_t k = 0; k < n; ++k) {
    const double score = double(votes_[k]) / double(descriptors.rows);
    if (score >= min_score) out.push_back({ids_[k], score});
  }
  std::sort(out.begin(), out.end(), [](const Candidate& a, const Candidate& b) { return a.score > b.score || (a.score == b.score && a.id < b.id); });
  if (out.size() > max_results) out.resize(max_results);
  return out;
}

}  // namespace fa::slam
