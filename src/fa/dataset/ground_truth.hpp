#pragma once
// Per-pixel ground-truth labels of the datasets that have them (our synthetic scenes and
// Replica office0 with instances), in one form: what the simulation backends (sim encoder,
// sim segmenter) read instead of running networks, and what evaluation scores against.
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/dataset/dataset.hpp"

namespace fa::dataset {

/// The label tables of a dataset. Ids index the vectors; index 0 means "none" everywhere.
struct GroundTruthTables {
  std::vector<std::string> class_names;  ///< class id -> name ("chair"); "" where unused
  std::vector<int> instance_class;       ///< instance id -> class id (0 = none / void)
  std::vector<int> instance_room;        ///< instance id -> room id (0 = none); may be empty
  std::vector<std::string> part_names;   ///< part id -> part name ("seat"); empty without parts
  std::vector<int> part_class;           ///< part id -> class id
  std::vector<std::string> room_names;   ///< room id -> name ("kitchen 1"); empty without rooms
  std::vector<std::string> room_types;   ///< room id -> type ("kitchen")

  bool hasParts() const { return part_names.size() > 1; }
  bool hasRooms() const { return room_names.size() > 1; }
  /// Class id of an instance id, 0 when out of range.
  int classOf(int instance) const {
    return instance > 0 && std::size_t(instance) < instance_class.size() ? instance_class[std::size_t(instance)] : 0;
  }
  const std::string& className(int class_id) const;
};

/// One frame's labels.
struct FrameLabels {
  cv::Mat instance;  ///< CV_32SC1, instance id per pixel, 0 = none
  cv::Mat part;      ///< CV_32SC1, part id per pixel (0 = none); empty when the dataset has no parts
};

class GroundTruth {
 public:
  virtual ~GroundTruth() = default;
  const GroundTruthTables& tables() const { return tables_; }
  /// Loads the labels of frame i, reusing the buffers when they fit. Throws fa::InputError
  /// naming the file on any problem.
  virtual void load(std::size_t i, FrameLabels& out) const = 0;

 protected:
  GroundTruthTables tables_;
};

/// The ground truth of a dataset opened with openDataset (synthetic, replica-sem with
/// info_semantic.json, or euroc with mav0/fa_labels/); nullptr when the dataset has none.
/// Keeps a reference to `ds`.
std::unique_ptr<GroundTruth> openGroundTruth(const Dataset& ds);

}  // namespace fa::dataset
