#pragma once
// Helpers shared by the libtorch translation units (clip_encoder.cpp, efficientsam_segmenter.cpp).
// Includes libtorch: include it from those files only (each costs ~15 s and ~0.8 GB to compile).
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <string>

#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <ATen/Parallel.h>
#include <torch/cuda.h>
#include <torch/script.h>

#include "fa/core/error.hpp"

namespace fa::torch_util {

/// The gist of a libtorch error: its last non-empty line (the interpreter's traceback comes first).
inline std::string lastLine(const std::string& what) {
  std::string last;
  std::size_t start = 0;
  while (start < what.size()) {
    const std::size_t end = std::min(what.find('\n', start), what.size());
    if (end > start) last = what.substr(start, end - start);
    start = end + 1;
  }
  return last;
}

/// libtorch's intra-op thread count is one per process: the first backend sets it; a later
/// one asking for another count is told so on stderr and runs with the first.
inline void setThreadsOnce(int threads, const char* setting) {
  static std::mutex mutex;
  static int chosen = 0;
  const int n = std::max(1, threads);
  std::lock_guard lock(mutex);
  if (chosen == 0) {
    at::set_num_threads(n);
    chosen = n;
  } else if (n != chosen) {
    std::fprintf(stderr, "fa: %s = %d ignored: libtorch already runs %d intra-op threads (one count per process)\n", setting, n,
                 chosen);
  }
}

/// "(1,3,224,224)".
inline std::string shapeOf(const torch::Tensor& t) {
  std::string s = "(";
  for (int64_t i = 0; i < t.dim(); ++i) {
    if (i) s += ',';
    s += std::to_string(t.size(i));
  }
  return s + ")";
}

/// Writes an 8-bit 3-channel image (H x W, channel order as given) into x as a (1,3,H,W) float
/// tensor with value(p, c) per pixel and channel. x is kept by the caller and reallocated only
/// when the size changes (a frame-sized buffer: no allocation per frame).
template <class F>
void toChw(const cv::Mat& image, torch::Tensor& x, F&& value) {
  const int h = image.rows, w = image.cols;
  if (!x.defined() || x.size(2) != h || x.size(3) != w) x = torch::empty({1, 3, h, w});
  float* dst = x.data_ptr<float>();
  for (int v = 0; v < h; ++v) {
    const auto* row = image.ptr<cv::Vec3b>(v);
    for (int u = 0; u < w; ++u)
      for (int c = 0; c < 3; ++c) dst[(std::size_t(c) * h + v) * w + u] = value(row[u][c], c);
  }
}

/// The device of a `device` setting: "cpu", "cuda" or "cuda:N". `setting` names the config key
/// in the error: an unknown name, or CUDA from a libtorch without it (Debian's is CPU-only).
inline torch::Device deviceOf(const std::string& name, const std::string& setting) {
  // fmt rather than std::string operator+ chains (GCC 12 warns falsely on those, -Wrestrict).
  torch::Device d(torch::kCPU);
  try {
    d = torch::Device(name);
  } catch (const c10::Error&) {
    throw std::invalid_argument(fmt::format("{} = '{}': not a device (cpu, cuda or cuda:N)", setting, name));
  }
  if (!d.is_cpu() && !d.is_cuda()) throw std::invalid_argument(fmt::format("{} = '{}': only cpu and cuda are supported", setting, name));
  if (d.is_cuda() && !torch::cuda::is_available())
    throw std::invalid_argument(fmt::format("{} = '{}': this libtorch has no CUDA or sees no GPU (Debian's libtorch is CPU-only; "
                                            "link a CUDA build of libtorch 1.13, or use cpu)",
                                            setting, name));
  if (d.is_cuda() && d.has_index() && d.index() >= int(torch::cuda::device_count()))
    throw std::invalid_argument(fmt::format("{} = '{}': there are only {} CUDA devices", setting, name, torch::cuda::device_count()));
  return d;
}

/// Loads a TorchScript module onto a device in eval mode; fa::InputError naming the file when
/// it is missing or not a TorchScript archive.
inline torch::jit::Module loadModule(const std::filesystem::path& file, const torch::Device& device = torch::kCPU) {
  if (!std::filesystem::exists(file)) throw InputError(file, "model file not found (fa models tiny DIR writes test models)");
  try {
    auto m = torch::jit::load(file.string(), device);
    m.eval();
    return m;
  } catch (const c10::Error& e) {
    throw InputError(file, std::string("not a loadable TorchScript model: ") + e.what_without_backtrace());
  }
}

}  // namespace fa::torch_util
