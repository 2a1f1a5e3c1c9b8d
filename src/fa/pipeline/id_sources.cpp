#include "fa/pipeline/id_sources.hpp"

#include <chrono>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/features/encoders.hpp"
#include "fa/pipeline/map_builder.hpp"
#include "fa/segments/segmenters.hpp"

namespace fa::pipeline {

const cv::Mat* DatasetIds::ids(std::size_t index, const cv::Mat&, const cv::Mat&, const NetworkJob&, SegmentIdAllocator&,
                               segments::TrackStats*) {
  ids_ = ds_.loadInstances(index);
  return &ids_;
}

TrackedIds::TrackedIds(std::string name, std::unique_ptr<segments::Segmenter> segmenter,
                       std::unique_ptr<features::ImageEncoder> encoder, const segments::TrackerConfig& tracking,
                       const dataset::GroundTruth* labels)
    : segmenter_(std::move(segmenter)), encoder_(std::move(encoder)), tracker_(tracking), labels_(labels), name_(std::move(name)) {
  need_labels_ = segmenter_->needsGroundTruth() || encoder_->needsGroundTruth();
  if (need_labels_ && !labels_)
    throw std::invalid_argument("the sim backends read ground-truth labels, and this source has none: use --segmenter graph --encoder none "
                                "on data without labels");
}

void TrackedIds::prepare(const SensorFrame& frame, bool copy, NetworkJob& job) const {
  job.index = frame.index;
  if (copy) {
    frame.colour.copyTo(job.colour);
    frame.depth.copyTo(job.depth);
  } else {
    job.colour = frame.colour;
    job.depth = frame.depth;
  }
  job.has_labels = need_labels_;
  if (need_labels_) labels_->load(frame.index, job.labels);
}

void TrackedIds::infer(NetworkJob& job) {
  using Clock = std::chrono::steady_clock;
  const dataset::FrameLabels* labels = job.has_labels ? &job.labels : nullptr;
  const auto t0 = Clock::now();
  segmenter_->segment({&job.colour, &job.depth, labels, job.index}, job.masks);
  const auto t1 = Clock::now();
  if (encoder_->dim() > 0) encoder_->encode({&job.colour, &job.depth, labels, job.index}, job.patches);
  const auto t2 = Clock::now();
  job.segment_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
  job.encode_ms = std::chrono::duration<double, std::milli>(t2 - t1).count();
}

const cv::Mat* TrackedIds::ids(std::size_t, const cv::Mat& depth, const cv::Mat& map_ids, const NetworkJob& job,
                               SegmentIdAllocator& alloc, segments::TrackStats* stats) {
  const auto st = tracker_.track(job.masks, depth, map_ids, alloc, ids_);
  if (stats) *stats = st;
  return &ids_;
}

std::unique_ptr<IdSource> makeIdSource(const std::string& segmenter, const std::string& encoder, const SemanticConfig& sem,
                                       const dataset::Dataset& ds, const dataset::GroundTruth* gt) {
  if (segmenter == "gt" || segmenter == "none") {
    if (encoder != "none" && !encoder.empty()) {
      // Checked like the tracked path: an unknown name is reported before the missing segments.
      features::makeImageEncoder(encoder, sem.sim_encoder, gt ? &gt->tables() : nullptr, sem.clip);
      if (segmenter == "none") throw std::invalid_argument("an image encoder needs segments: choose a segmenter other than 'none'");
      // The dataset's ids come without features: an encoder would give a table of zero features.
      throw std::invalid_argument("segmenter 'gt' (the dataset's instance ids) fuses no features: use --encoder none with it");
    }
    if (segmenter == "none") return std::make_unique<NoIds>();
    if (!ds.hasInstances())
      throw std::invalid_argument(fmt::format("segmenter 'gt' needs a dataset with instance images ({} has none)", ds.format()));
    return std::make_unique<DatasetIds>(ds);
  }
  auto seg = segments::makeSegmenter(segmenter, sem.sim_segmenter, sem.graph_segmenter, gt ? &gt->tables() : nullptr, sem.efficientsam);
  auto enc = features::makeImageEncoder(encoder.empty() ? "none" : encoder, sem.sim_encoder, gt ? &gt->tables() : nullptr, sem.clip);
  if ((seg->needsGroundTruth() || enc->needsGroundTruth()) && !gt)
    throw std::invalid_argument(fmt::format("the sim backends read ground-truth labels, and {} has none: use --segmenter graph "
                                            "--encoder none on data without labels",
                                            ds.root().string()));
  return std::make_unique<TrackedIds>(segmenter, std::move(seg), std::move(enc), sem.tracking, gt);
}

}  // namespace fa::pipeline
