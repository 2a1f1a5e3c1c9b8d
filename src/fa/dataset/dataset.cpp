#include "fa/dataset/dataset.hpp"

#include "fa/core/error.hpp"

namespace fa::dataset {

cv::Mat Dataset::loadInstances(std::size_t) const {
  throw InputError(root_, "this dataset (" + format() + ") has no instance ground truth");
}

std::string detectFormat(const std::filesystem::path& root) { throw InputError(root, "not implemented"); }
std::unique_ptr<Dataset> openDataset(const std::filesystem::path& root, const DatasetConfig&) {
  throw InputError(root, "not implemented");
}

}  // namespace fa::dataset
