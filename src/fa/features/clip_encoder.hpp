#pragma once
// The `clip` backend: a dense CLIP image encoder and the CLIP text encoder loaded from
// TorchScript files (contracts in ../shared/docs/models.md), run with libtorch. libtorch is
// kept behind this header: only clip_encoder.cpp includes it (one translation unit costs
// ~15 s and ~0.8 GB to compile).
//
// Image model: (1,3,H,W) float RGB normalised with CLIP's mean and std, H and W multiples of
// 14 (the shorter side resized to input_height, aspect kept) -> (1,D,H/14,W/14); D is read
// from the model. Text model: (N,77) int64 token ids (start 49406, end 49407, zero padded)
// -> (N,D). Outputs are L2-normalised here whatever the model does. Both are checked at load
// with a dummy input (shapes, dtype) and warmed up.
#include <filesystem>
#include <memory>
#include <string>

#include "fa/features/encoder.hpp"

namespace fa::features {

struct ClipConfig {
  std::string models = "models";              ///< folder with the model files (--models)
  std::string image_model = "clip_image.pt";  ///< dense image encoder, in the models folder
  std::string text_model = "clip_text.pt";    ///< text encoder, in the models folder
  std::string vocab = "bpe_simple_vocab_16e6.txt.gz";  ///< BPE merges, in the models folder
  int input_height = 336;  ///< px, the shorter image side after the aspect-preserving resize
  int patch_px = 14;       ///< px per patch of the resized input
  int threads = 1;         ///< libtorch intra-op threads
  std::string device = "cpu";  ///< cpu, cuda or cuda:N (CUDA needs a CUDA build of libtorch)

  template <class V>
  void visit(V&& v) {
    v("models", models, "", "folder of the TorchScript models and the BPE merges (fa models tiny DIR writes test ones)");
    v("image_model", image_model, "", "dense CLIP image encoder file, in the models folder");
    v("text_model", text_model, "", "CLIP text encoder file, in the models folder");
    v("vocab", vocab, "", "CLIP BPE merges file, in the models folder");
    v("input_height", input_height, "px", "shorter image side fed to the image encoder");
    v("patch_px", patch_px, "px", "patch size of the image encoder");
    v("threads", threads, "threads", "libtorch intra-op threads");
    v("device", device, "", "cpu, cuda or cuda:N (cuda needs a CUDA build of libtorch)");
  }
};

/// Loads the image encoder; throws fa::InputError naming the file when it is missing or does
/// not meet the contract.
std::unique_ptr<ImageEncoder> makeClipImageEncoder(const ClipConfig& cfg);
/// Loads the text encoder and the tokenizer; embeddings are cached per text.
std::unique_ptr<TextEncoder> makeClipTextEncoder(const ClipConfig& cfg);

/// Whether this libtorch can run models on a CUDA GPU here.
bool hasCuda();

/// Writes tiny random models that meet both contracts (dim-dimensional features) into dir,
/// as clip_image.pt and clip_text.pt, built with torch::jit::Module::define (no Python), and
/// copies nothing else: the BPE merges come from the user. Deterministic for a seed.
void writeTinyClipModels(const std::filesystem::path& dir, int dim = 32, std::uint64_t seed = 0);

}  // namespace fa::features
