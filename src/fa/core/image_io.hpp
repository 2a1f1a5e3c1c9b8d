#pragma once
// Checked image and file I/O. Every failure throws fa::InputError naming the file.
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace fa {

/// Reads a whole file; throws if it is missing or unreadable.
std::vector<unsigned char> readFileBytes(const std::filesystem::path& file);

/// Decodes a colour image (JPEG or PNG) to CV_8UC3 BGR. Detects missing, empty,
/// truncated (JPEG without end-of-image marker, PNG without IEND) and undecodable files.
cv::Mat readColour(const std::filesystem::path& file);

/// Reads a 16-bit single-channel PNG (depth or labels) as CV_16UC1; rejects other types.
cv::Mat readU16(const std::filesystem::path& file);

/// Reads a 16-bit depth PNG and converts it to CV_32FC1 metres (value / scale; 0 stays 0).
/// Checks the size when expected_width/height are positive. `out` is reused when it
/// already has the right size and type (no per-frame allocation).
void readDepth(const std::filesystem::path& file, double scale, int expected_width, int expected_height,
               cv::Mat& out);

/// Writes bytes to `file` atomically: a temporary file in the same folder, then rename.
void writeFileAtomic(const std::filesystem::path& file, const void* data, std::size_t size);
void writeFileAtomic(const std::filesystem::path& file, const std::string& text);
/// Encodes an image by the file's extension (.png, .jpg) and writes it atomically.
void writeImage(const std::filesystem::path& file, const cv::Mat& image, const std::vector<int>& params = {});

/// Human-readable OpenCV type name ("8UC3", "16UC1", ...).
std::string matTypeName(int type);

}  // namespace fa
