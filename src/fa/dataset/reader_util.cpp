#include "fa/dataset/reader_util.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <fstream>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"

namespace fa::dataset::detail {
namespace fs = std::filesystem;

namespace {

void requireFolder(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw InputError(dir, "folder does not exist");
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return s;
}

}  // namespace

std::vector<NumberedFile> listNumbered(const fs::path& dir, std::string_view prefix, std::string_view suffix) {
  requireFolder(dir);
  std::vector<NumberedFile> out;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if (name.size() <= prefix.size() + suffix.size()) continue;
    if (!name.starts_with(prefix) || !name.ends_with(suffix)) continue;
    const std::string_view digits(name.data() + prefix.size(), name.size() - prefix.size() - suffix.size());
    if (!std::all_of(digits.begin(), digits.end(), [](unsigned char c) { return std::isdigit(c); })) continue;
    long number = 0;
    const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), number);
    if (ec != std::errc() || ptr != digits.data() + digits.size()) continue;
    out.push_back({number, entry.path()});
  }
  std::sort(out.begin(), out.end(), [](const NumberedFile& a, const NumberedFile& b) {
    return a.number != b.number ? a.number < b.number : a.path < b.path;
  });
  return out;
}

std::vector<fs::path> listByExtension(const fs::path& dir, const std::vector<std::string>& extensions) {
  requireFolder(dir);
  std::vector<fs::path> out;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    const std::string ext = lower(entry.path().extension().string());
    if (std::find(extensions.begin(), extensions.end(), ext) != extensions.end()) out.push_back(entry.path());
  }
  std::sort(out.begin(), out.end(),
            [](const fs::path& a, const fs::path& b) { return a.filename().string() < b.filename().string(); });
  return out;
}

void requireFile(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file does not exist");
  if (!fs::is_regular_file(file, ec)) throw InputError(file, "is not a regular file");
}

std::vector<double> parseNumbers(std::string_view text, const fs::path& file, std::size_t line_no) {
  std::vector<double> out;
  std::size_t i = 0;
  while (i < text.size()) {
    while (i < text.size() && std::isspace(static_cast<unsigned char>(text[i]))) ++i;
    if (i == text.size()) break;
    std::size_t j = i;
    while (j < text.size() && !std::isspace(static_cast<unsigned char>(text[j]))) ++j;
    std::string_view token = text.substr(i, j - i);
    // from_chars rejects a leading '+', which some writers emit.
    const std::string_view digits = token.starts_with('+') ? token.substr(1) : token;
    double v = 0;
    const auto [ptr, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), v);
    if (ec != std::errc() || ptr != digits.data() + digits.size()) {
      if (line_no > 0) throw InputError(file, fmt::format("line {}: '{}' is not a number", line_no, token));
      throw InputError(file, fmt::format("'{}' is not a number", token));
    }
    out.push_back(v);
    i = j;
  }
  return out;
}

std::vector<TextLine> readDataLines(const fs::path& file) {
  requireFile(file);
  std::ifstream in(file);
  if (!in) throw InputError(file, "cannot open file for reading");
  std::vector<TextLine> out;
  std::string line;
  std::size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (const auto hash = line.find('#'); hash != std::string::npos) line.erase(hash);
    const auto first = line.find_first_not_of(" \t\r\n");
    if (first == std::string::npos) continue;
    const auto last = line.find_last_not_of(" \t\r\n");
    out.push_back({number, line.substr(first, last - first + 1)});
  }
  if (in.bad()) throw InputError(file, "read error");
  return out;
}

double effectiveDepthScale(const DatasetConfig& cfg, double format_scale) {
  return cfg.depth_scale > 0 ? cfg.depth_scale : format_scale;
}

void checkPoseCount(const fs::path& trajectory, std::size_t poses, std::size_t frames) {
  if (poses < frames)
    throw InputError(trajectory, fmt::format("has {} poses but the folder has {} frames", poses, frames));
}

cv::Size depthImageSize(const fs::path& file) {
  const cv::Mat raw = readU16(file);
  return raw.size();
}

void loadColourResized(const fs::path& file, int width, int height, cv::Mat& out) {
  cv::Mat decoded = readColour(file);
  if (decoded.cols == width && decoded.rows == height) {
    out = std::move(decoded);
    return;
  }
  const bool shrinking = decoded.cols > width || decoded.rows > height;
  cv::resize(decoded, out, cv::Size(width, height), 0, 0, shrinking ? cv::INTER_AREA : cv::INTER_LINEAR);
}

void loadDepthChecked(const fs::path& file, double scale, const PinholeCamera& camera, cv::Mat& out) {
  readDepth(file, scale, camera.width, camera.height, out);
}

cv::Mat loadLabelIds(const fs::path& file, const PinholeCamera& camera, const char* what) {
  const cv::Mat raw = readU16(file);
  if (raw.cols != camera.width || raw.rows != camera.height)
    throw InputError(file, fmt::format("{} image is {}x{}, expected {}x{}", what, raw.cols, raw.rows, camera.width,
                                       camera.height));
  cv::Mat ids;
  raw.convertTo(ids, CV_32S);
  return ids;
}

}  // namespace fa::dataset::detail
