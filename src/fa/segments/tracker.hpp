#pragma once
// Step 4 of the pipeline, second half: segment tracking in image space, "as fine as possible".
// The segmenter's masks E_t and the map segments R_t looked up in the active submap from the
// current depth (OccupancyMap::lookupSegments, before integration) are partitioned greedily into
// the per-pixel id image K_t that is integrated with the depth. The algorithm is the released
// FindAnything code (reference-notes.md, "The released FindAnything code"), with its thresholds
// as config fields and its bugs fixed (32-bit ids with an overflow check, every size test at the
// one image resolution):
//
//  1. A mask loses its pixels with invalid depth (not finite or <= 0). With N = width x height
//     and m = floor(min_mask_fraction N) (399 px at 1200x680), a mask keeping k of its n pixels
//     is dropped if k < m, or if k < min_kept_fraction n and k < small_mask_factor m, or if k = 0.
//  2. Map segments are the ids of map_ids other than kNoId and kNotMapped; |R| counts the
//     pixels of R over the whole image. |E| is a kept mask's valid-depth pixel count and
//     |R and E| counts E's pixels whose map id is R.
//  3. Masks are taken smallest |E| first (ties: lower mask index first). For each mask E:
//     a. "finer map segment wins": every R with |R| < finer_size_ratio |E| and
//        |R and E| > finer_overlap |R| keeps its own id on the still-unclaimed pixels of
//        R and E;
//     b. the still-unclaimed rest of E goes to the map segment R* with the best
//        IoU = |R and E| / (|R| + |E| - |R and E|) if that IoU > iou_threshold, else to one new
//        id (taken only if the rest is not empty). R* is chosen among ALL map segments
//        overlapping E, the finer ones of (a) included: a re-observed object whose mask slightly
//        exceeds its map segment then keeps that one id on its whole mask instead of spawning a
//        sliver id every frame. Ties on IoU go to the smaller |R|, then the smaller id (what
//        scanning the segments smallest first with a strict "better" test gives).
//     Claimed pixels are never reassigned, so smaller masks win overlaps. Pixels covered by no
//     kept mask (or with invalid depth) stay 0 (kNoId) and never overwrite a voxel id.
//  With prefer_smallest = false (the --no-oversegmentation ablation) masks are taken largest
//  first (ties: lower mask index first) and rule (a) is off.
//
// Cost: one pass over map_ids and depth (|R| per id, a dense per-pixel segment index that also
// marks invalid depth), one pass over each mask's box to filter it and tally the map segments
// inside it, one more over each kept mask's box to write K. All buffers are members and reused across frames. Not thread-safe:
// one object per thread.
#include <cstdint>
#include <stdexcept>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <tsl/robin_map.h>

#include "fa/core/segment_id.hpp"
#include "fa/segments/segmenter.hpp"

namespace fa::segments {

struct TrackerConfig {
  double min_mask_fraction = 0.00049;  ///< a mask keeping fewer valid-depth pixels than floor(this x image
                                       ///< pixels) is dropped (399 px at 1200x680)
  double min_kept_fraction = 0.9;      ///< ... or if it kept less than this share of its pixels
  double small_mask_factor = 10;       ///<     and is smaller than this many times the minimum
  double finer_size_ratio = 1.2;       ///< a map segment R is "finer" than mask E if |R| < ratio |E| ...
  double finer_overlap = 0.8;          ///<     and |R and E| / |R| > this
  double iou_threshold = 0.25;         ///< the rest of a mask joins the best-IoU map segment above this, else a new id
  bool prefer_smallest = true;         ///< false = the --no-oversegmentation ablation: masks largest first,
                                       ///< no finer-segment rule

  template <class V>
  void visit(V&& v) {
    v("min_mask_fraction", min_mask_fraction, "", "share of the image pixels a mask must keep (valid depth) to be used");
    v("min_kept_fraction", min_kept_fraction, "", "a mask keeping less than this share of its pixels is dropped ...");
    v("small_mask_factor", small_mask_factor, "", "... if it is also smaller than this many times the minimum size");
    v("finer_size_ratio", finer_size_ratio, "", "map segment R is finer than mask E if |R| < ratio |E| ...");
    v("finer_overlap", finer_overlap, "", "... and |R and E| / |R| > this: R keeps its id inside E");
    v("iou_threshold", iou_threshold, "", "the rest of a mask takes the best-IoU map segment's id above this, else a new id");
    v("prefer_smallest", prefer_smallest, "", "masks smallest first with the finer-segment rule (false: largest first, no finer rule)");
  }
};

/// Counts of one track() call.
struct TrackStats {
  int masks_in = 0;       ///< masks in the mask set
  int masks_kept = 0;     ///< masks that passed the size / valid-depth filter
  int masks_matched = 0;  ///< kept masks whose best map segment passed iou_threshold
  int new_ids = 0;        ///< ids handed out (next_id advanced by this much)
  int finer_kept = 0;     ///< (mask, map segment) pairs where the finer-segment rule applied
};

class SegmentTracker {
 public:
  /// Throws std::invalid_argument for a config out of range (a negative fraction, factor,
  /// ratio or threshold, or min_kept_fraction / finer_overlap / iou_threshold above 1).
  explicit SegmentTracker(const TrackerConfig& cfg = {});

  /// Builds the per-pixel id image K (CV_32SC1, 0 = no id) of one frame from the segmenter's masks, the frame's
  /// depth (CV_32FC1 metres, 0 = invalid) and the map ids looked up from that depth before integration
  /// (CV_32SC1, unsigned bits: kNotMapped, kNoId or a segment id). Every new id comes from `ids`, the map's one
  /// allocator (32-bit, never 0 or kNotMapped; std::overflow_error once exhausted).
  /// All images must have the mask set's size (throw std::invalid_argument otherwise). Reuses internal buffers.
  ///
  /// Also throws std::invalid_argument if depth or map_ids has another type, if a mask's pixels are
  /// not CV_8UC1 of its box's size, or if a non-empty box is not inside the image (empty boxes are skipped).
  /// An exhausted allocator: frames that need no new id still work, the first one that needs one throws
  /// std::overflow_error (K is then unspecified). Mask::area and Mask::score are not read (the pixels are
  /// counted). K must not share data with depth or map_ids.
  TrackStats track(const MaskSet& masks, const cv::Mat& depth, const cv::Mat& map_ids, SegmentIdAllocator& ids,
                   cv::Mat& K);

  const TrackerConfig& config() const { return cfg_; }

 private:
  struct MaskInfo {
    int index = 0;           // in MaskSet::masks
    int kept = 0;            // |E|: valid-depth pixels
    int tally_begin = 0;     // [tally_begin, tally_end) in tallies_
    int tally_end = 0;
  };

  TrackerConfig cfg_;
  // Scratch kept across frames.
  cv::Mat seg_index_;                            // CV_32SC1: dense index of the pixel's map segment, -1 if none,
                                                 // -2 where the depth is invalid
  tsl::robin_map<std::uint32_t, int> id_index_;  // segment id -> dense index
  std::vector<std::uint32_t> seg_id_;            // dense index -> id
  std::vector<int> seg_size_;                    // dense index -> |R|
  std::vector<int> count_;                       // dense index -> |R and E| of the mask being tallied (0 otherwise)
  std::vector<std::uint8_t> finer_;              // dense index -> 1 if finer than the mask being written
  std::vector<int> touched_;                     // dense indices with count_ != 0
  std::vector<std::pair<int, int>> tallies_;     // (dense index, |R and E|) of every kept mask
  std::vector<MaskInfo> kept_;                   // the kept masks, in processing order once sorted
};

}  // namespace fa::segments
