#pragma once
// Segment ids: the type, its sentinels, and the one allocator that hands out new ids.
//
// A segment id names one class-agnostic segment (system.md step 4). Tracked ids are handed out
// by a single SegmentIdAllocator, owned by the per-frame mapper (fa/pipeline/semantic_mapper.hpp):
// every submap's tracked segments draw from it, so a tracked id names one segment of one
// submap. Ids given from outside (a dataset's instance ids) are not allocated and may repeat
// across submaps.
#include <cstdint>
#include <limits>
#include <stdexcept>

namespace fa {

using SegmentId = std::uint32_t;
inline constexpr SegmentId kNoSegment = 0;  ///< observed, but no segment id
/// Unknown / outside the map (the lookups' "not mapped"); never allocated.
inline constexpr SegmentId kUnmappedSegment = std::numeric_limits<SegmentId>::max();

class SegmentIdAllocator {
 public:
  /// The first id handed out is `first` (>= 1): 1 for a new map, one past the largest id of a
  /// map read from disk.
  explicit SegmentIdAllocator(SegmentId first = 1) : next_(first) {
    if (first == kNoSegment) throw std::invalid_argument("SegmentIdAllocator: ids start at 1");
  }
  /// A new id. Throws std::overflow_error once the 32-bit ids are exhausted.
  SegmentId allocate() {
    if (next_ == kUnmappedSegment) throw std::overflow_error("segment ids exhausted (32 bits)");
    return next_++;
  }
  /// The id the next allocate() returns (ids below it are taken).
  SegmentId peek() const { return next_; }
  /// Whether another id can be handed out.
  bool exhausted() const { return next_ == kUnmappedSegment; }

 private:
  SegmentId next_;
};

}  // namespace fa
