// The only translation unit that includes libtorch (see clip_encoder.hpp).
#include "fa/features/clip_encoder.hpp"

#include <ATen/Parallel.h>
#include <torch/script.h>

#include <cmath>
#include <map>
#include <mutex>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/torch_util.hpp"
#include "fa/features/clip_tokenizer.hpp"

namespace fa::features {
namespace {

namespace fs = std::filesystem;

using torch_util::lastLine;
using torch_util::loadModule;
using torch_util::shapeOf;


/// The grid size for an image: each side resized so that the shorter becomes input_height,
/// rounded to whole patches.
std::pair<int, int> inputSize(int width, int height, const ClipConfig& cfg) {
  const double s = double(cfg.input_height) / std::min(width, height);
  const int w = std::max(1, int(std::lround(width * s / cfg.patch_px))) * cfg.patch_px;
  const int h = std::max(1, int(std::lround(height * s / cfg.patch_px))) * cfg.patch_px;
  return {w, h};
}

class ClipImageEncoder final : public ImageEncoder {
 public:
  explicit ClipImageEncoder(const ClipConfig& cfg)
      : cfg_(cfg), file_(fs::path(cfg.models) / cfg.image_model), device_(torch_util::deviceOf(cfg.device, "clip.device")) {
    torch_util::setThreadsOnce(cfg.threads, "clip.threads");
    module_ = loadModule(file_, device_);
    // Contract check and warm-up (the first calls of a TorchScript module are slow).
    const auto [w, h] = inputSize(640, 480, cfg);
    for (int k = 0; k < 2; ++k) {
      const auto out = run(torch::zeros({1, 3, h, w}));
      if (out.dim() != 4 || out.size(0) != 1 || out.size(2) != h / cfg.patch_px || out.size(3) != w / cfg.patch_px)
        throw InputError(file_, fmt::format("image encoder gives shape {} for a (1,3,{},{}) input; the contract is "
                                            "(1,D,{},{})", shapeOf(out), h, w, h / cfg.patch_px, w / cfg.patch_px));
      dim_ = int(out.size(1));
    }
  }
  std::string name() const override { return "clip"; }
  int dim() const override { return dim_; }
  void encode(const EncoderInput& in, PatchFeatures& out) override {
    if (!in.colour || in.colour->empty() || in.colour->type() != CV_8UC3)
      throw std::invalid_argument("clip encoder: needs a CV_8UC3 colour image");
    const auto [w, h] = inputSize(in.colour->cols, in.colour->rows, cfg_);
    cv::resize(*in.colour, resized_, cv::Size(w, h), 0, 0, cv::INTER_AREA);
    cv::cvtColor(resized_, rgb_, cv::COLOR_BGR2RGB);
    // HWC -> CHW with CLIP's normalisation.
    static const float kMean[3] = {0.48145466f, 0.4578275f, 0.40821073f}, kStd[3] = {0.26862954f, 0.26130258f, 0.27577711f};
    torch_util::toChw(rgb_, input_, [](std::uint8_t p, int c) { return (p * (1.f / 255.f) - kMean[c]) / kStd[c]; });
    const auto f = run(input_);
    const int rows = int(f.size(2)), cols = int(f.size(3));
    out.rows = rows, out.cols = cols, out.dim = dim_;
    out.image_width = in.colour->cols, out.image_height = in.colour->rows;
    out.data.resize(std::size_t(rows) * cols * dim_);
    const float* src = f.data_ptr<float>();  // (1, D, rows, cols)
    for (int r = 0; r < rows; ++r)
      for (int c = 0; c < cols; ++c) {
        float* cell = out.cell(r, c);
        double n2 = 0;
        for (int d = 0; d < dim_; ++d) {
          cell[d] = src[(std::size_t(d) * rows + r) * cols + c];
          n2 += double(cell[d]) * cell[d];
        }
        const float inv = n2 > 0 ? float(1.0 / std::sqrt(n2)) : 0.f;
        for (int d = 0; d < dim_; ++d) cell[d] *= inv;
      }
  }

 private:
  torch::Tensor run(const torch::Tensor& x) {
    torch::NoGradGuard no_grad;
    try {
      // The same code path on every device: the input moved to it, the output back to the CPU.
      auto out = module_.forward({x.to(device_)});
      if (!out.isTensor()) throw InputError(file_, "image encoder does not return a tensor");
      auto t = out.toTensor();
      if (t.scalar_type() != torch::kFloat) throw InputError(file_, "image encoder does not return float32");
      return t.to(torch::kCPU).contiguous();
    } catch (const InputError&) {
      throw;
    } catch (const std::exception& e) {  // c10::Error, or torch::jit::JITException from the interpreter
      throw InputError(file_, std::string("image encoder failed on a (1,3,H,W) float input: ") + lastLine(e.what()));
    }
  }
  ClipConfig cfg_;
  fs::path file_;
  torch::Device device_;
  torch::jit::Module module_;
  int dim_ = 0;
  cv::Mat resized_, rgb_;
  torch::Tensor input_;  // kept between frames
};

class ClipTextEncoder final : public TextEncoder {
 public:
  explicit ClipTextEncoder(const ClipConfig& cfg)
      : file_(fs::path(cfg.models) / cfg.text_model), tokenizer_(fs::path(cfg.models) / cfg.vocab),
        device_(torch_util::deviceOf(cfg.device, "clip.device")) {
    torch_util::setThreadsOnce(cfg.threads, "clip.threads");
    module_ = loadModule(file_, device_);
    for (int k = 0; k < 2; ++k) {
      const auto out = run(torch::zeros({1, ClipTokenizer::kContextLength}, torch::kLong));
      if (out.dim() != 2 || out.size(0) != 1) throw InputError(file_, "text encoder must map (N,77) int64 to (N,D)");
      dim_ = int(out.size(1));
    }
  }
  int dim() const override { return dim_; }
  std::vector<float> embed(const std::string& text) override {
    if (auto it = cache_.find(text); it != cache_.end()) return it->second;
    const auto ids = tokenizer_.tokenize(text);
    auto x = torch::zeros({1, ClipTokenizer::kContextLength}, torch::kLong);
    for (std::size_t i = 0; i < ids.size(); ++i) x[0][int64_t(i)] = ids[i];
    const auto f = run(x);
    std::vector<float> e(f.data_ptr<float>(), f.data_ptr<float>() + dim_);
    double n2 = 0;
    for (float v : e) n2 += double(v) * v;
    if (n2 > 0)
      for (float& v : e) v = float(v / std::sqrt(n2));
    cache_.emplace(text, e);
    return e;
  }

 private:
  torch::Tensor run(const torch::Tensor& x) {
    torch::NoGradGuard no_grad;
    try {
      auto t = module_.forward({x.to(device_)}).toTensor();
      if (t.scalar_type() != torch::kFloat) throw InputError(file_, "text encoder does not return float32");
      return t.to(torch::kCPU).contiguous();
    } catch (const InputError&) {
      throw;
    } catch (const std::exception& e) {
      throw InputError(file_, std::string("text encoder failed on a (1,77) int64 input: ") + lastLine(e.what()));
    }
  }
  fs::path file_;
  ClipTokenizer tokenizer_;
  torch::Device device_;
  torch::jit::Module module_;
  int dim_ = 0;
  std::map<std::string, std::vector<float>> cache_;
};

}  // namespace

bool hasCuda() { return torch::cuda::is_available(); }

std::unique_ptr<ImageEncoder> makeClipImageEncoder(const ClipConfig& cfg) { return std::make_unique<ClipImageEncoder>(cfg); }
std::unique_ptr<TextEncoder> makeClipTextEncoder(const ClipConfig& cfg) { return std::make_unique<ClipTextEncoder>(cfg); }

void writeTinyClipModels(const std::filesystem::path& dir, int dim, std::uint64_t seed) {
  std::filesystem::create_directories(dir);
  torch::manual_seed(seed);
  {
    // Dense image encoder: 14x14 average pooling, a linear map of the 3 channels and a
    // little of each cell's position, per patch.
    torch::jit::Module m("TinyDenseClip");
    m.register_parameter("w", torch::randn({dim, 3}), false);
    m.register_parameter("b", torch::randn({dim}), false);
    m.define(R"(
def forward(self, x):
    p = torch.avg_pool2d(x, [14, 14])
    f = torch.matmul(p.permute(0, 2, 3, 1), self.w.t()) + self.b
    return f.permute(0, 3, 1, 2)
)");
    m.save((dir / "clip_image.pt").string());
  }
  {
    // Text encoder: the mean embedding of the non-padding tokens, projected.
    torch::jit::Module m("TinyClipText");
    m.register_parameter("emb", torch::randn({49408, dim}), false);
    m.register_parameter("proj", torch::randn({dim, dim}), false);
    m.define(R"(
def forward(self, tokens):
    e = torch.embedding(self.emb, tokens)
    mask = (tokens > 0).float().unsqueeze(2)
    s = (e * mask).sum(1) / mask.sum(1).clamp_min(1.0)
    return torch.matmul(s, self.proj)
)");
    m.save((dir / "clip_text.pt").string());
  }
}

}  // namespace fa::features
