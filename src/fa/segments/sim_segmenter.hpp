#pragma once
// SIMULATION backend of the class-agnostic segmenter (step 4, system.md): imitates
// EfficientSAM's "segment everything" masks from the ground-truth instance and part images,
// so that the pipeline can run and be scored without network weights. It is not a
// segmentation method; docs/sim-backends.md ("sim segmenter") describes the model.
//
// Model, per frame (all randomness is a hash of (seed, frame index, ids), so a frame's
// masks are a pure function of its labels, its index and the seed):
//  1. Prompts. A grid of grid_points x grid_points positive point prompts at the cell centres
//     ((j+0.5)/n W, (i+0.5)/n H), as eSAM's everything mode (6 x 6 = 36 on the robot). A prompt
//     returns the segment under it; a segment no prompt lands on is missed, as with the real
//     grid. grid_points = 0 prompts every visible segment once (an idealised dense grid).
//  2. Granularity. Each instance with two or more visible parts is returned either whole or
//     as its parts (the part under each prompt). The choice is persistent, like SAM's with a
//     fixed grid: an instance keeps a choice drawn from (seed, instance) and redraws it in a
//     frame with part_redraw_probability; either way P(parts) = part_probability. Each prompt
//     flips to the other granularity with prompt_flip_probability (SAM's multimask ambiguity),
//     which yields nested masks (a part inside its whole) that NMS keeps or removes by IoU.
//  3. Structure. Instances of structure_classes (wall, floor, ceiling) covering at least
//     structure_split_min_area of the image come back, with structure_split_probability, as
//     2..structure_max_pieces pieces cut by straight lines across the longer side of their box
//     (SAM splits big planes at shading changes); otherwise as one big mask.
//  4. Merges. Two touching instances, both smaller than merge_max_area of the image and not
//     structure, are returned as one mask with merge_probability per pair and frame (chains
//     merge transitively). Prompts on any member return the merged mask.
//  5. Misses. A segment smaller than small_area of the image is dropped with
//     small_miss_probability, any other with miss_probability (models eSAM's predicted-IoU and
//     stability filters, which reject most small and thin segments).
//  6. Boundary. Each mask is eroded (r < 0) or dilated (r > 0) by r px, r uniform in
//     [-boundary_noise_px, boundary_noise_px] (rectangular structuring element).
//  7. Filters. Masks under min_mask_area px are dropped (eSAM removes islands under 100 px),
//     then greedy NMS at nms_iou on mask IoU, highest score first; the output stays in that
//     order.
//  8. Score. The predicted IoU is the mask's true IoU with its own ground-truth segment
//     (exact: erosion and dilation give nested masks) plus N(0, score_noise), clamped to
//     [score_min, score_max].
//  9. Latency. With latency_ms > 0 the call sleeps that long before returning: the time a
//     network on the robot takes (the online pipeline's tests run against it).
// What it leaves out: holes and islands inside a mask are not removed; a merged or pieced
// mask is as confident as any other; masks never bleed across void (id 0) except by dilation.
//
// Cost: one pass over the label images (runs of equal ids, bounding boxes, areas, touching
// pairs), then per mask a compare and at most one erosion/dilation inside its box. Scratch
// buffers are members, so reuse one object across frames. Not thread-safe: one object per
// thread.
#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/dataset/ground_truth.hpp"
#include "fa/segments/segmenter.hpp"

namespace fa::segments {

struct SimSegmenterConfig {
  std::uint64_t seed = 1;                ///< seeds every random choice (with frame and ids)
  int grid_points = 6;                   ///< point prompts per image side; 0 = every segment
  double part_probability = 0.4;         ///< P(an instance with >= 2 visible parts comes as parts)
  double part_redraw_probability = 0.2;  ///< per frame, P(the granularity is redrawn, not persistent)
  double prompt_flip_probability = 0.1;  ///< per prompt, P(it returns the other granularity)
  std::string structure_classes = "wall,floor,ceiling";  ///< comma-separated class names
  double structure_split_min_area = 0.05;     ///< fraction of the image from which structure splits
  double structure_split_probability = 0.5;   ///< P(a large structure instance comes in pieces)
  int structure_max_pieces = 3;               ///< most pieces per split structure instance (>= 2)
  double merge_max_area = 0.01;          ///< fraction of the image below which touching instances may merge
  double merge_probability = 0.2;        ///< per touching small pair and frame, P(one mask for both)
  double small_area = 0.002;             ///< fraction of the image below which a segment is small
  double small_miss_probability = 0.3;   ///< P(a small segment is missed)
  double miss_probability = 0.02;        ///< P(any other segment is missed)
  int boundary_noise_px = 2;             ///< px, largest erosion/dilation of a mask boundary
  int min_mask_area = 100;               ///< px, smaller masks are dropped
  double nms_iou = 0.7;                  ///< mask IoU above which the lower-scored mask is dropped
  double score_noise = 0.03;             ///< standard deviation of predicted minus true IoU
  double score_min = 0.7;                ///< lowest predicted IoU reported (eSAM keeps > 0.7)
  double score_max = 1.0;                ///< highest predicted IoU reported
  double latency_ms = 0;                 ///< ms of simulated inference time per frame (the call
                                         ///< sleeps): imitates a network slower than the frame rate

  template <class V>
  void visit(V&& v) {
    v("seed", seed, "", "seed of every random choice (with frame index and ids)");
    v("grid_points", grid_points, "points/side", "point-prompt grid per image side (0 = every segment)");
    v("part_probability", part_probability, "", "P(an instance with >= 2 visible parts comes as its parts)");
    v("part_redraw_probability", part_redraw_probability, "", "per frame, P(granularity redrawn, not persistent)");
    v("prompt_flip_probability", prompt_flip_probability, "", "per prompt, P(the other granularity: nested masks)");
    v("latency_ms", latency_ms, "ms", "simulated inference time per frame (sleeps; imitates a slow network)");
    v("structure_classes", structure_classes, "", "comma-separated structure class names (split into pieces)");
    v("structure_split_min_area", structure_split_min_area, "fraction", "image fraction from which structure splits");
    v("structure_split_probability", structure_split_probability, "", "P(a large structure instance comes in pieces)");
    v("structure_max_pieces", structure_max_pieces, "", "most pieces of a split structure instance (>= 2)");
    v("merge_max_area", merge_max_area, "fraction", "image fraction below which touching instances may merge");
    v("merge_probability", merge_probability, "", "per touching small pair and frame, P(merged into one mask)");
    v("small_area", small_area, "fraction", "image fraction below which a segment is small");
    v("small_miss_probability", small_miss_probability, "", "P(a small segment is missed)");
    v("miss_probability", miss_probability, "", "P(any other segment is missed)");
    v("boundary_noise_px", boundary_noise_px, "px", "largest erosion/dilation of a mask boundary");
    v("min_mask_area", min_mask_area, "px", "smaller masks are dropped");
    v("nms_iou", nms_iou, "", "mask IoU above which the lower-scored mask is suppressed");
    v("score_noise", score_noise, "", "standard deviation of predicted minus true IoU");
    v("score_min", score_min, "", "lowest predicted IoU reported");
    v("score_max", score_max, "", "highest predicted IoU reported");
  }
};

/// The simulation backend. Needs SegmenterInput::labels (instance image, part image
/// optional); colour and depth are ignored. The tables give each instance's class, to tell
/// structure from objects; ids beyond the tables are treated as objects.
class SimSegmenter final : public Segmenter {
 public:
  /// Throws std::invalid_argument for a config out of range (probabilities outside [0, 1],
  /// negative sizes, structure_max_pieces < 2, score_min > score_max).
  SimSegmenter(const SimSegmenterConfig& cfg, const dataset::GroundTruthTables& tables);

  std::string name() const override { return "sim"; }
  bool needsGroundTruth() const override { return true; }
  /// Throws std::invalid_argument when in.labels is null or its instance image is not
  /// CV_32SC1 (or its part image, when present, is not CV_32SC1 of the same size).
  void segment(const SegmenterInput& in, MaskSet& out) override;

  const SimSegmenterConfig& config() const { return cfg_; }

 private:
  // Per instance id, valid in the frame whose generation it carries (lazy reset).
  struct InstanceStat {
    std::uint32_t generation = 0;
    int area = 0;
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;  // inclusive bounding box
    int first_part = -1;                 // index into parts_, chained by PartStat::next
    int part_count = 0;
    int parent = 0;                      // union-find over merges (self = root)
    int group_size = 1;                  // members of the merge group (valid at the root)
    bool parts_level = false;            // frame decision: returned as parts
    bool split = false;                  // frame decision: structure returned in pieces
    int first_piece = -1, piece_count = 0;  // indices into pieces_
  };
  struct PartStat {
    int part = 0, area = 0;
    int x0 = 0, y0 = 0, x1 = 0, y1 = 0;
    int next = -1;
  };
  struct Piece {
    cv::Rect rect;  // the cut stripe of the instance's box
  };
  // One mask to produce: a whole instance, one of its parts or pieces, or a merge group.
  enum class Kind : std::uint8_t { Whole, Part, Piece, Group };
  struct Candidate {
    Kind kind = Kind::Whole;
    int instance = 0;  // the instance, or the group root
    int index = 0;     // part index into parts_ / piece index into pieces_
    bool operator==(const Candidate& o) const { return kind == o.kind && instance == o.instance && index == o.index; }
  };

  InstanceStat& stat(int id);
  void gatherStats(const cv::Mat& instance, const cv::Mat& part);
  void addTouchingPair(int a, int b);
  int findRoot(int id);
  void decide(std::size_t frame, int image_area);
  void addCandidate(const Candidate& c);
  void promptCandidates(const cv::Mat& instance, const cv::Mat& part, std::size_t frame);
  void everySegmentCandidates();
  void produce(const Candidate& c, const cv::Mat& instance, const cv::Mat& part, std::size_t frame,
               int image_area, MaskSet& out);
  int partIndexOf(const InstanceStat& s, int part) const;

  SimSegmenterConfig cfg_;
  std::vector<char> is_structure_;  // per instance id, from the tables

  // Per-frame scratch, kept across frames.
  std::uint32_t generation_ = 0;
  std::vector<InstanceStat> stats_;
  std::vector<int> visible_;         // instance ids seen this frame, in first-seen order
  std::vector<PartStat> parts_;
  std::vector<Piece> pieces_;
  std::vector<std::uint64_t> pair_table_;  // open-addressing set of touching pairs (0 = empty)
  std::vector<std::uint32_t> pair_slots_;  // used slots, to clear and to iterate
  std::uint64_t last_pair_ = 0;            // the pair inserted last (boundaries repeat it)
  std::vector<Candidate> candidates_;
  std::vector<unsigned char> buf_a_, buf_b_;  // mask scratch, image-sized once grown
};

}  // namespace fa::segments
