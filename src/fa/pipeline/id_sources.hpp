#pragma once
// Id sources: where each frame's per-pixel segment ids K_t come from (system.md steps 3-4).
//   TrackedIds   class-agnostic masks from a segmenter, dense features from an image encoder
//                (the "networks", which the online scheduler runs in their own thread), and
//                tracking of the masks against the ids looked up in the map (the paper's
//                segment tracking); the ids are new or the map's
//   DatasetIds   the dataset's ground-truth instance ids (segments without features)
//   NoIds        geometry only
// makeIdSource picks one from the segmenter's name ("gt", "none", or a segmenter).
#include <cstddef>
#include <memory>
#include <string>

#include <opencv2/core.hpp>

#include "fa/core/frame.hpp"
#include "fa/core/segment_id.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/features/encoder.hpp"
#include "fa/segments/segmenter.hpp"
#include "fa/segments/tracker.hpp"

namespace fa::pipeline {

struct SemanticConfig;

/// One frame's work for the networks: its images (copies when the job goes to another
/// thread, kept between jobs) and labels, and what the networks return.
struct NetworkJob {
  std::size_t index = 0;  ///< the frame's index (seeds the sim backends)
  cv::Mat colour, depth;
  dataset::FrameLabels labels;
  bool has_labels = false;
  segments::MaskSet masks;
  features::PatchFeatures patches;
  double segment_ms = 0, encode_ms = 0;
};

class IdSource {
 public:
  virtual ~IdSource() = default;
  virtual std::string name() const = 0;
  /// Ids tracked against the map: the caller looks the map's ids up from the frame's depth
  /// before (they are tracked against) and runs infer() first.
  virtual bool tracked() const { return false; }
  /// Feature dimension of the segments (0: none).
  virtual int featureDim() const { return 0; }
  /// Ids from outside (a dataset's): the segment tables are filled from the map's ids at the
  /// end (SubmapManager::insertMapSegments).
  virtual bool external() const { return false; }
  /// tracked(): the job's inputs from a frame; `copy` copies the images (a job for another
  /// thread), otherwise the job refers to the frame's.
  virtual void prepare(const SensorFrame& frame, bool copy, NetworkJob& job) const {}
  /// tracked(): the networks (segmenter, then image encoder) on a prepared job. Runs in the
  /// networks' thread online: touches nothing but the job and the models.
  virtual void infer(NetworkJob& job) {}
  /// K_t of a frame (CV_32SC1, kNoSegment = none) for integration, or nullptr for none.
  /// tracked(): the job's masks tracked against `map_ids` with `depth`, new ids from `alloc`.
  /// Others read the frame's index. Throws fa::InputError naming a file that cannot be read.
  virtual const cv::Mat* ids(std::size_t index, const cv::Mat& depth, const cv::Mat& map_ids, const NetworkJob& job,
                             SegmentIdAllocator& alloc, segments::TrackStats* stats) = 0;
};

class NoIds : public IdSource {
 public:
  std::string name() const override { return "none"; }
  const cv::Mat* ids(std::size_t, const cv::Mat&, const cv::Mat&, const NetworkJob&, SegmentIdAllocator&,
                     segments::TrackStats*) override {
    return nullptr;
  }
};

/// The dataset's instance images as K_t.
class DatasetIds : public IdSource {
 public:
  explicit DatasetIds(const dataset::Dataset& ds) : ds_(ds) {}
  std::string name() const override { return "gt"; }
  bool external() const override { return true; }
  const cv::Mat* ids(std::size_t index, const cv::Mat&, const cv::Mat&, const NetworkJob&, SegmentIdAllocator&,
                     segments::TrackStats*) override;

 private:
  const dataset::Dataset& ds_;
  cv::Mat ids_;
};

/// Segmenter + image encoder + tracker. `labels` (may be nullptr) gives the sim backends
/// their per-frame ground truth.
class TrackedIds : public IdSource {
 public:
  TrackedIds(std::string name, std::unique_ptr<segments::Segmenter> segmenter, std::unique_ptr<features::ImageEncoder> encoder,
             const segments::TrackerConfig& tracking, const dataset::GroundTruth* labels);
  std::string name() const override { return name_; }
  bool tracked() const override { return true; }
  int featureDim() const override { return encoder_->dim(); }
  void prepare(const SensorFrame& frame, bool copy, NetworkJob& job) const override;
  void infer(NetworkJob& job) override;
  const cv::Mat* ids(std::size_t index, const cv::Mat& depth, const cv::Mat& map_ids, const NetworkJob& job,
                     SegmentIdAllocator& alloc, segments::TrackStats* stats) override;

 private:
  std::unique_ptr<segments::Segmenter> segmenter_;
  std::unique_ptr<features::ImageEncoder> encoder_;
  segments::SegmentTracker tracker_;
  const dataset::GroundTruth* labels_;
  bool need_labels_ = false;
  std::string name_;
  cv::Mat ids_;
};

/// The id source for a segmenter name ("gt": DatasetIds, "none": NoIds, else TrackedIds with
/// that segmenter and the encoder `encoder`). `gt` is the dataset's ground truth (nullptr
/// when none; the sim backends need it). Throws std::invalid_argument for an unknown backend,
/// one the dataset cannot feed, or an encoder without segments.
std::unique_ptr<IdSource> makeIdSource(const std::string& segmenter, const std::string& encoder, const SemanticConfig& sem,
                                       const dataset::Dataset& ds, const dataset::GroundTruth* gt);

}  // namespace fa::pipeline
