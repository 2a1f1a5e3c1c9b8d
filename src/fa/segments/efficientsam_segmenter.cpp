// The second (and last) translation unit that includes libtorch (see efficientsam_segmenter.hpp).
#include "fa/segments/efficientsam_segmenter.hpp"

#include <ATen/Parallel.h>
#include <torch/script.h>

#include <mutex>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "fa/core/error.hpp"
#include "fa/core/torch_util.hpp"

namespace fa::segments {
namespace {

namespace fs = std::filesystem;

using torch_util::lastLine;
using torch_util::shapeOf;

class EfficientSamSegmenter final : public Segmenter {
 public:
  EfficientSamSegmenter(const EfficientSamConfig& cfg, int probe_w, int probe_h)
      : cfg_(cfg), file_(fs::path(cfg.models) / cfg.model), device_(torch_util::deviceOf(cfg.device, "efficientsam.device")) {
    cfg_.validate();
    torch_util::setThreadsOnce(cfg_.threads, "efficientsam.threads");
    module_ = torch_util::loadModule(file_, device_);
    for (const char* method : {"get_image_embeddings", "predict_masks"})
      if (!module_.find_method(method))
        throw InputError(file_, fmt::format("the model has no method {}() (see the EfficientSAM contract in the README)", method));
    // Contract check and warm-up on a grey frame (the first calls of a TorchScript module are slow).
    const cv::Mat probe(probe_h, probe_w, CV_8UC3, cv::Scalar(128, 128, 128));
    MaskSet masks;
    for (int k = 0; k < 2; ++k) segmentImage(probe, masks);
  }

  std::string name() const override { return "efficientsam"; }

  void segment(const SegmenterInput& in, MaskSet& out) override {
    if (!in.colour || in.colour->empty() || in.colour->type() != CV_8UC3)
      throw std::invalid_argument("efficientsam segmenter: needs a CV_8UC3 colour image");
    segmentImage(*in.colour, out);
  }

 private:
  void segmentImage(const cv::Mat& colour, MaskSet& out) {
    const cv::Mat* img = &colour;
    if (cfg_.half_resolution) {
      cv::resize(colour, half_, cv::Size(std::max(1, colour.cols / 2), std::max(1, colour.rows / 2)), 0, 0, cv::INTER_AREA);
      img = &half_;
    }
    const int w = img->cols, h = img->rows;
    cv::cvtColor(*img, rgb_, cv::COLOR_BGR2RGB);
    torch_util::toChw(rgb_, input_, [](std::uint8_t p, int) { return p * (1.f / 255.f); });
    // The same code path on every device: inputs moved to it, outputs back to the CPU.
    const torch::Tensor x = input_.to(device_);
    // The prompts depend on the image size only: built once per size.
    const int q = cfg_.grid * cfg_.grid;
    if (!points_.defined() || prompt_w_ != w || prompt_h_ != h) {
      const auto grid = promptGrid(cfg_.grid, w, h);
      points_ = torch::empty({1, q, 1, 2});
      float* p = points_.data_ptr<float>();
      for (int i = 0; i < q; ++i) p[2 * i] = grid[std::size_t(i)].x, p[2 * i + 1] = grid[std::size_t(i)].y;
      labels_ = torch::ones({1, q, 1}, torch::kLong);
      points_ = points_.to(device_), labels_ = labels_.to(device_);
      prompt_w_ = w, prompt_h_ = h;
    }
    const torch::Tensor &points = points_, &labels = labels_;
    torch::Tensor logits, iou;
    {
      torch::NoGradGuard no_grad;
      torch::Tensor emb;
      try {
        emb = module_.get_method("get_image_embeddings")({x}).toTensor();
      } catch (const std::exception& e) {
        throw InputError(file_, fmt::format("get_image_embeddings failed on a (1,3,{},{}) float image: {}", h, w, lastLine(e.what())));
      }
      if (emb.dim() != 4 || emb.size(0) != 1)
        throw InputError(file_, fmt::format("get_image_embeddings gives {}; the contract is (1,C,h,w)", shapeOf(emb)));
      c10::IValue res;
      try {
        res = module_.get_method("predict_masks")(
            {emb, points, labels, true, int64_t(h), int64_t(w), int64_t(cfg_.decode_size), int64_t(cfg_.decode_size)});
      } catch (const std::exception& e) {
        throw InputError(file_, fmt::format("predict_masks failed for {} point prompts: {}", q, lastLine(e.what())));
      }
      if (!res.isTuple() || res.toTuple()->elements().size() < 2)
        throw InputError(file_, "predict_masks must return (mask logits, predicted IoU)");
      logits = res.toTuple()->elements()[0].toTensor().to(torch::kCPU).contiguous();
      iou = res.toTuple()->elements()[1].toTensor().to(torch::kCPU).contiguous();
    }
    const int d = cfg_.decode_size;
    if (logits.dim() != 5 || logits.size(0) != 1 || logits.size(1) != q || logits.size(2) != 3 || logits.size(3) != d ||
        logits.size(4) != d)
      throw InputError(file_, fmt::format("predict_masks gives mask logits {}; the contract is (1,{},3,{},{})", shapeOf(logits), q, d, d));
    if (iou.dim() != 3 || iou.size(0) != 1 || iou.size(1) != q || iou.size(2) != 3)
      throw InputError(file_, fmt::format("predict_masks gives IoUs {}; the contract is (1,{},3)", shapeOf(iou), q));
    if (logits.scalar_type() != torch::kFloat || iou.scalar_type() != torch::kFloat)
      throw InputError(file_, "predict_masks must return float32 tensors");
    selectEverythingMasks(logits.data_ptr<float>(), iou.data_ptr<float>(), q, d, colour.cols, colour.rows, cfg_, out);
  }

  EfficientSamConfig cfg_;
  fs::path file_;
  torch::Device device_;
  torch::jit::Module module_;
  cv::Mat half_, rgb_;
  torch::Tensor input_, points_, labels_;  // kept between frames
  int prompt_w_ = 0, prompt_h_ = 0;
};

}  // namespace

std::unique_ptr<Segmenter> makeEfficientSamSegmenter(const EfficientSamConfig& cfg, int probe_width, int probe_height) {
  return std::make_unique<EfficientSamSegmenter>(cfg, probe_width, probe_height);
}

void writeTinyEfficientSamModel(const std::filesystem::path& dir, std::uint64_t seed) {
  std::filesystem::create_directories(dir);
  torch::manual_seed(seed);
  torch::jit::Module m("TinyEfficientSam");
  m.register_parameter("w", torch::randn({256, 3}), false);
  m.register_parameter("b", torch::randn({256}), false);
  m.register_parameter("radii", torch::tensor({0.05f, 0.12f, 0.25f}), false);
  m.register_parameter("iou_bias", torch::tensor({1.0f, 2.5f, 1.5f}), false);
  m.define(R"(
def get_image_embeddings(self, images):
    p = torch.adaptive_avg_pool2d(images, [64, 64])
    f = torch.matmul(p.permute(0, 2, 3, 1), self.w.t()) + self.b
    return f.permute(0, 3, 1, 2)

def predict_masks(self, emb, points, labels, multimask: bool, input_h: int, input_w: int, output_h: int, output_w: int):
    b = points.size(0)
    q = points.size(1)
    px = (points[:, :, 0, 0] / input_w).view(b, q, 1, 1, 1)
    py = (points[:, :, 0, 1] / input_h).view(b, q, 1, 1, 1)
    xs = ((torch.arange(output_w, device=points.device).float() + 0.5) / output_w).view(1, 1, 1, 1, output_w)
    ys = ((torch.arange(output_h, device=points.device).float() + 0.5) / output_h).view(1, 1, 1, output_h, 1)
    d = torch.sqrt((xs - px) * (xs - px) + (ys - py) * (ys - py))
    logits = (self.radii.view(1, 1, 3, 1, 1) - d) * 400.0
    iou = torch.sigmoid(self.iou_bias.view(1, 1, 3) + 0.0 * emb.mean()).expand(b, q, 3).contiguous()
    return logits, iou

def forward(self, images, points, labels):
    emb = self.get_image_embeddings(images)
    return self.predict_masks(emb, points, labels, True, images.size(2), images.size(3), 256, 256)
)");
  m.save((dir / "efficientsam.pt").string());
}

}  // namespace fa::segments
