#include "fa/core/image_io.hpp"

#include <cstdio>
#include <fstream>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>

#include "fa/core/error.hpp"

namespace fa {
namespace fs = std::filesystem;

std::vector<unsigned char> readFileBytes(const fs::path& file) {
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(file, "file does not exist");
  if (fs::is_directory(file, ec)) throw InputError(file, "is a directory, expected a file");
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file, "cannot open file for reading");
  in.seekg(0, std::ios::end);
  const auto size = in.tellg();
  if (size < 0) throw InputError(file, "cannot read file");
  std::vector<unsigned char> bytes(static_cast<std::size_t>(size));
  in.seekg(0);
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), size)) throw InputError(file, "read error");
  return bytes;
}

namespace {

bool isJpeg(const std::vector<unsigned char>& b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF; }
bool isPng(const std::vector<unsigned char>& b) {
  static const unsigned char sig[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  return b.size() >= 8 && std::equal(sig, sig + 8, b.begin());
}

void checkComplete(const fs::path& file, const std::vector<unsigned char>& b) {
  if (b.empty()) throw InputError(file, "file is empty");
  if (isJpeg(b)) {
    // A complete JPEG ends with the EOI marker FF D9 (allow trailing padding zeros).
    std::size_t n = b.size();
    while (n > 2 && b[n - 1] == 0) --n;
    if (n < 4 || b[n - 2] != 0xFF || b[n - 1] != 0xD9)
      throw InputError(file, "truncated JPEG (no end-of-image marker)");
  } else if (isPng(b)) {
    static const unsigned char iend[8] = {'I', 'E', 'N', 'D', 0xAE, 0x42, 0x60, 0x82};
    if (b.size() < 20 || !std::equal(iend, iend + 8, b.end() - 8))
      throw InputError(file, "truncated PNG (no IEND chunk at the end)");
  }
}

cv::Mat decode(const fs::path& file, int flags) {
  const auto bytes = readFileBytes(file);
  checkComplete(file, bytes);
  cv::Mat img;
  try {
    img = cv::imdecode(bytes, flags);
  } catch (const cv::Exception& e) {
    throw InputError(file, std::string("cannot decode image: ") + e.what());
  }
  if (img.empty()) throw InputError(file, "not a readable image (corrupt or unsupported format)");
  return img;
}

}  // namespace

std::string matTypeName(int type) {
  static const char* depths[] = {"8U", "8S", "16U", "16S", "32S", "32F", "64F", "16F"};
  return fmt::format("{}C{}", depths[CV_MAT_DEPTH(type)], CV_MAT_CN(type));
}

cv::Mat readColour(const fs::path& file) {
  cv::Mat img = decode(file, cv::IMREAD_COLOR);
  if (img.type() != CV_8UC3) throw InputError(file, "expected an 8-bit colour image, got " + matTypeName(img.type()));
  return img;
}

cv::Mat readU16(const fs::path& file) {
  cv::Mat img = decode(file, cv::IMREAD_UNCHANGED);
  if (img.type() != CV_16UC1)
    throw InputError(file, "expected a 16-bit single-channel PNG, got " + matTypeName(img.type()));
  return img;
}

void readDepth(const fs::path& file, double scale, int expected_width, int expected_height, cv::Mat& out) {
  const cv::Mat raw = readU16(file);
  if (expected_width > 0 && expected_height > 0 && (raw.cols != expected_width || raw.rows != expected_height))
    throw InputError(file, fmt::format("depth image is {}x{}, expected {}x{}", raw.cols, raw.rows, expected_width,
                                       expected_height));
  raw.convertTo(out, CV_32F, 1.0 / scale);
}

void writeFileAtomic(const fs::path& file, const void* data, std::size_t size) {
  const fs::path tmp = file.string() + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw InputError(tmp, "cannot open for writing");
    out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
    out.flush();
    if (!out) throw InputError(tmp, "write failed (disk full?)");
  }
  std::error_code ec;
  fs::rename(tmp, file, ec);
  if (ec) {
    fs::remove(tmp, ec);
    throw InputError(file, "cannot move the finished file into place");
  }
}

void writeFileAtomic(const fs::path& file, const std::string& text) { writeFileAtomic(file, text.data(), text.size()); }

void writeImage(const fs::path& file, const cv::Mat& image, const std::vector<int>& params) {
  std::vector<unsigned char> buf;
  if (!cv::imencode(file.extension().string(), image, buf, params))
    throw InputError(file, "cannot encode image");
  writeFileAtomic(file, buf.data(), buf.size());
}

}  // namespace fa
