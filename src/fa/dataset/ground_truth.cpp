#include "fa/dataset/ground_truth.hpp"

#include "fa/dataset/euroc.hpp"
#include "fa/dataset/replica_sem.hpp"
#include "fa/dataset/synthetic.hpp"

namespace fa::dataset {

const std::string& GroundTruthTables::className(int class_id) const {
  static const std::string none;
  return class_id >= 0 && std::size_t(class_id) < class_names.size() ? class_names[std::size_t(class_id)] : none;
}

namespace {

class SyntheticGroundTruth final : public GroundTruth {
 public:
  explicit SyntheticGroundTruth(const SyntheticDataset& ds) : ds_(ds) {
    tables_.class_names = ds.classNames();
    tables_.instance_class = ds.instanceClasses();
    tables_.instance_room = ds.instanceRooms();
    tables_.part_names = ds.partNames();
    tables_.part_class = ds.partClasses();
    tables_.room_names = ds.roomNames();
    tables_.room_types = ds.roomTypes();
  }
  void load(std::size_t i, FrameLabels& out) const override {
    out.instance = ds_.loadLabels(i, "instance");
    out.part = ds_.loadLabels(i, "part");
  }

 private:
  const SyntheticDataset& ds_;
};

// The simulator's EuRoC / ASL export (mav0/fa_labels/): labels rectified like the left image.
class EurocGroundTruth final : public GroundTruth {
 public:
  explicit EurocGroundTruth(const EurocDataset& ds) : ds_(ds) { tables_ = ds.labelTables(); }
  void load(std::size_t i, FrameLabels& out) const override {
    out.instance = ds_.loadLabels(i, "instance");
    out.part = ds_.loadLabels(i, "part");
  }

 private:
  const EurocDataset& ds_;
};

class ReplicaSemGroundTruth final : public GroundTruth {
 public:
  explicit ReplicaSemGroundTruth(const ReplicaSemDataset& ds) : ds_(ds) {
    // Replica's class ids start at 1 and keep their values here; a class with id 0 (none in
    // office0) or a negative id is treated as void.
    int max_class = 0;
    for (const auto& [id, name] : ds.classNames()) max_class = std::max(max_class, id);
    tables_.class_names.assign(std::size_t(max_class) + 1, "");
    for (const auto& [id, name] : ds.classNames())
      if (id > 0) tables_.class_names[std::size_t(id)] = name;
    const auto& i2c = ds.instanceToClass();
    tables_.instance_class.assign(i2c.size(), 0);
    for (std::size_t k = 1; k < i2c.size(); ++k) tables_.instance_class[k] = i2c[k] > 0 ? i2c[k] : 0;
  }
  void load(std::size_t i, FrameLabels& out) const override {
    out.instance = ds_.loadInstances(i);
    out.part.release();
  }

 private:
  const ReplicaSemDataset& ds_;
};

}  // namespace

std::unique_ptr<GroundTruth> openGroundTruth(const Dataset& ds) {
  if (const auto* s = dynamic_cast<const SyntheticDataset*>(&ds)) return std::make_unique<SyntheticGroundTruth>(*s);
  if (const auto* e = dynamic_cast<const EurocDataset*>(&ds); e && e->hasInstances())
    return std::make_unique<EurocGroundTruth>(*e);
  if (const auto* r = dynamic_cast<const ReplicaSemDataset*>(&ds); r && r->hasClassInfo())
    return std::make_unique<ReplicaSemGroundTruth>(*r);
  return nullptr;
}

}  // namespace fa::dataset
