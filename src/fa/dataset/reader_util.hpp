#pragma once
// Helpers shared by the dataset readers (not part of the public dataset API).
// Every function throws fa::InputError naming the offending file.
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "fa/core/camera.hpp"
#include "fa/core/transform.hpp"
#include "fa/dataset/dataset.hpp"

namespace fa::dataset::detail {

/// A file whose name is prefix + decimal digits + suffix, with the number parsed.
struct NumberedFile {
  long number = 0;
  std::filesystem::path path;
};

/// Files in `dir` named prefix + digits + suffix ("depth" + "000012" + ".png"), sorted by
/// number. Throws if `dir` is not a folder.
std::vector<NumberedFile> listNumbered(const std::filesystem::path& dir, std::string_view prefix,
                                       std::string_view suffix);

/// Regular files in `dir` whose extension (lower-cased, with the dot) is one of `extensions`,
/// sorted by file name. Throws if `dir` is not a folder.
std::vector<std::filesystem::path> listByExtension(const std::filesystem::path& dir,
                                                   const std::vector<std::string>& extensions);

/// Throws "file does not exist" unless `file` is an existing regular file.
void requireFile(const std::filesystem::path& file);

/// Splits `text` on whitespace and parses every token as a double (nan/inf accepted).
/// Errors name `file` and, when line_no > 0, the 1-based line number and the bad token.
std::vector<double> parseNumbers(std::string_view text, const std::filesystem::path& file, std::size_t line_no);

/// Lines of a text file with comments (from '#') and surrounding whitespace removed;
/// each entry keeps its 1-based line number. Blank lines are dropped.
struct TextLine {
  std::size_t number = 0;
  std::string text;
};
std::vector<TextLine> readDataLines(const std::filesystem::path& file);

/// cfg.depth_scale when positive, else the format's own raw-units-per-metre value.
double effectiveDepthScale(const DatasetConfig& cfg, double format_scale);

/// Throws, naming the trajectory file and both counts, when it has fewer poses than frames.
void checkPoseCount(const std::filesystem::path& trajectory, std::size_t poses, std::size_t frames);

/// Image size of a 16-bit depth PNG (decodes it, so also checks that it is readable).
cv::Size depthImageSize(const std::filesystem::path& file);

/// Decodes a colour image into `out` (CV_8UC3 BGR). When its size differs from
/// width x height it is resized to that size (into `out`, reusing its buffer).
void loadColourResized(const std::filesystem::path& file, int width, int height, cv::Mat& out);

/// Loads depth (metres, CV_32FC1, reusing `out`), checked against the camera size.
void loadDepthChecked(const std::filesystem::path& file, double scale, const PinholeCamera& camera, cv::Mat& out);

/// Loads a 16-bit id PNG (instances, classes, parts, rooms) as CV_32SC1, checked against the
/// camera size; `what` names the image in the error.
cv::Mat loadLabelIds(const std::filesystem::path& file, const PinholeCamera& camera, const char* what = "instance");

}  // namespace fa::dataset::detail
