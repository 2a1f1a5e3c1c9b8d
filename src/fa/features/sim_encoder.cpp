#include "fa/features/sim_encoder.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/features/sim_vocabulary.hpp"

namespace fa::features {

using namespace sim_detail;

namespace {

// Tags that keep the random streams of the different uses apart.
constexpr std::uint64_t kNoiseTag = 0x6e6f697365ull;     // "noise"
constexpr std::uint64_t kInstanceTag = 0x696e7374ull;    // "inst"
constexpr std::uint64_t kTemplateTag = 0x74706c74ull;    // "tplt"
constexpr std::uint64_t kConfusionTag = 0x636f6e66ull;   // "conf"
constexpr std::uint64_t kPoolTag = 0x706f6f6cull;        // "pool"

// The per-cell isotropic noise is the sum of kNoiseTerms randomly signed cyclic shifts of
// vectors drawn from a pool of kNoisePool fixed unit Gaussian vectors, times
// noise_sigma / sqrt(kNoiseTerms). The 64 x dim shifted vectors are nearly orthogonal (|cos|
// ~ 1 / sqrt(dim)) and each component is a sum of Gaussians, so for cosines it behaves like
// fresh Gaussian noise of norm noise_sigma, at kNoiseTerms x dim multiply-adds per cell
// instead of dim random draws (about ten times cheaper).
constexpr int kNoisePool = 64;
constexpr int kNoiseTerms = 4;

void validate(const SimEncoderConfig& c) {
  auto bad = [](const std::string& what) { throw std::invalid_argument("sim encoder: " + what); };
  if (c.dim <= 0) bad(fmt::format("dim must be positive, got {}", c.dim));
  if (c.patch_px <= 0) bad(fmt::format("patch_px must be positive, got {}", c.patch_px));
  if (c.input_height <= 0) bad(fmt::format("input_height must be positive, got {}", c.input_height));
  if (!(c.part_weight >= 0 && c.part_weight <= 1)) bad(fmt::format("part_weight must be in [0, 1], got {}", c.part_weight));
  if (!(c.noise_sigma >= 0)) bad(fmt::format("noise_sigma must be >= 0, got {}", c.noise_sigma));
  if (!(c.confusion_sigma >= 0)) bad(fmt::format("confusion_sigma must be >= 0, got {}", c.confusion_sigma));
  if (c.confusion_draws < 0) bad(fmt::format("confusion_draws must be >= 0, got {}", c.confusion_draws));
  if (!(c.instance_confusion >= 0)) bad(fmt::format("instance_confusion must be >= 0, got {}", c.instance_confusion));
  if (c.confusion_neighbours < 1) bad(fmt::format("confusion_neighbours must be >= 1, got {}", c.confusion_neighbours));
  if (!(c.template_sigma >= 0)) bad(fmt::format("template_sigma must be >= 0, got {}", c.template_sigma));
  if (!(c.context_weight >= 0)) bad(fmt::format("context_weight must be >= 0, got {}", c.context_weight));
}

int resizedSide(int side, int shorter, const SimEncoderConfig& cfg) {
  const double scaled = double(side) * cfg.input_height / shorter;
  return std::max(1, int(std::lround(scaled / cfg.patch_px)));
}

std::string join(const std::vector<std::string>& w, std::size_t begin, std::size_t end) {
  std::string s;
  for (std::size_t i = begin; i < end; ++i) {
    if (i > begin) s += ' ';
    s += w[i];
  }
  return s;
}

// Words of CLIP's prompt templates (the 80 ImageNet ones and the usual "a photo of a {}."):
// dropped from text that names nothing known, so "a blurry photo of a zebra" embeds "zebra".
bool isTemplateWord(const std::string& w) {
  static const std::set<std::string> s = {
      "a", "an", "the", "of", "my", "one", "this", "that", "there", "is", "it", "its", "in", "photo", "photos",
      "image", "images", "rendering", "rendition", "sketch", "drawing", "doodle", "tattoo", "graffiti", "art",
      "cartoon", "toy", "plushie", "origami", "plastic", "embroidered", "pixelated", "jpeg", "corrupted", "blurry",
      "bad", "good", "nice", "cool", "weird", "large", "big", "small", "bright", "dark", "clean", "dirty", "cropped",
      "close", "up", "black", "and", "white", "low", "resolution", "hard", "to", "see", "video", "game", "itap"};
  return s.count(w) > 0;
}

bool isArticle(const std::string& w) { return w == "a" || w == "an" || w == "the" || w == "my" || w == "one"; }

}  // namespace

PatchGrid simPatchGrid(const SimEncoderConfig& cfg, int image_width, int image_height) {
  if (image_width <= 0 || image_height <= 0 || cfg.patch_px <= 0 || cfg.input_height <= 0) return {};
  const int shorter = std::min(image_width, image_height);
  return {resizedSide(image_height, shorter, cfg), resizedSide(image_width, shorter, cfg)};
}

// ---- Image side --------------------------------------------------------------------------

SimImageEncoder::SimImageEncoder(const SimEncoderConfig& cfg, const dataset::GroundTruthTables& gt) : cfg_(cfg) {
  validate(cfg_);
  vocab_ = std::make_unique<SimVocabulary>(cfg_);
  const std::size_t D = std::size_t(cfg_.dim);
  background_ = vocab_->embedding("background");

  const std::size_t n_class = std::max<std::size_t>(1, gt.class_names.size());
  class_emb_.resize(n_class * D);
  for (std::size_t k = 0; k < n_class; ++k) {
    const bool named = k > 0 && k < gt.class_names.size() && !normaliseName(gt.class_names[k]).empty();
    const auto& e = named ? vocab_->embedding(gt.class_names[k]) : background_;
    std::copy(e.begin(), e.end(), class_emb_.begin() + std::ptrdiff_t(k * D));
  }

  instance_class_ = gt.instance_class;
  for (int& c : instance_class_)
    if (c < 0 || std::size_t(c) >= n_class || normaliseName(gt.className(c)).empty()) c = 0;  // void
  instance_class_.resize(std::max<std::size_t>(1, instance_class_.size()), 0);
  instance_class_[0] = 0;

  // Parts: "chair" + "seat" -> e("chair seat"); a part without a name is its class.
  const std::size_t n_part = std::max<std::size_t>(1, gt.part_names.size());
  part_emb_.assign(n_part * D, 0.0f);
  n_part_ = int(n_part);
  for (std::size_t p = 1; p < gt.part_names.size(); ++p) {
    const std::string name = simPartName(gt, p);
    const auto& e = name.empty() ? background_ : vocab_->embedding(name);
    std::copy(e.begin(), e.end(), part_emb_.begin() + std::ptrdiff_t(p * D));
  }

  // Context: room id -> e(room type); id 0 -> the scene's mean class embedding (what the
  // context is without room tables, and for instances that belong to no room).
  const std::size_t n_room = gt.hasRooms() ? gt.room_names.size() : 1;
  room_emb_.assign(n_room * D, 0.0f);
  for (std::size_t i = 1; i < instance_class_.size(); ++i)
    if (const int c = instance_class_[i]; c > 0)
      for (std::size_t d = 0; d < D; ++d) room_emb_[d] += class_emb_[std::size_t(c) * D + d];
  normalise(room_emb_.data(), cfg_.dim);
  for (std::size_t r = 1; r < n_room; ++r) {
    const std::string type = r < gt.room_types.size() ? normaliseName(gt.room_types[r]) : std::string();
    if (type.empty()) {
      std::copy(room_emb_.begin(), room_emb_.begin() + std::ptrdiff_t(D), room_emb_.begin() + std::ptrdiff_t(r * D));
    } else {
      const auto& e = vocab_->embedding(type);
      std::copy(e.begin(), e.end(), room_emb_.begin() + std::ptrdiff_t(r * D));
    }
  }
  instance_room_.assign(instance_class_.size(), 0);
  if (gt.hasRooms())
    for (std::size_t i = 0; i < instance_room_.size() && i < gt.instance_room.size(); ++i) {
      const int r = gt.instance_room[i];
      instance_room_[i] = r > 0 && std::size_t(r) < n_room ? r : 0;
    }
  room_count_.assign(n_room, 0);

  // The scene's classes and, for each, its most similar others (the confusers).
  for (const int c : instance_class_)
    if (c > 0) scene_classes_.push_back(c);
  std::sort(scene_classes_.begin(), scene_classes_.end());
  scene_classes_.erase(std::unique(scene_classes_.begin(), scene_classes_.end()), scene_classes_.end());
  class_neighbours_.resize(n_class);
  for (const int c : scene_classes_) {
    std::vector<std::pair<float, int>> sim;
    for (const int k : scene_classes_)
      if (k != c) {
        float d = 0;
        for (std::size_t j = 0; j < D; ++j) d += class_emb_[std::size_t(c) * D + j] * class_emb_[std::size_t(k) * D + j];
        sim.emplace_back(-d, k);  // most similar first; ties by class id keep it deterministic
      }
    std::sort(sim.begin(), sim.end());
    for (std::size_t j = 0; j < sim.size() && j < std::size_t(cfg_.confusion_neighbours); ++j)
      class_neighbours_[std::size_t(c)].push_back(sim[j].second);
  }

  // The isotropic noise's pool: unit Gaussian vectors (see kNoisePool).
  noise_pool_.assign(std::size_t(kNoisePool) * D, 0.0f);
  for (int j = 0; j < kNoisePool; ++j) {
    float* p = noise_pool_.data() + std::size_t(j) * D;
    addGaussian(hashCombine(hashCombine(cfg_.seed, kPoolTag), std::uint64_t(j)), 1.0f, cfg_.dim, p);
    normalise(p, cfg_.dim);
  }

  inst_sig_.assign(instance_class_.size() * D, 0.0f);
  inst_ready_.assign(instance_class_.size(), 0);
  mix_.assign(D, 0.0f);
}

SimImageEncoder::~SimImageEncoder() = default;

const float* SimImageEncoder::instanceSignal(int instance) {
  const std::size_t D = std::size_t(cfg_.dim), i = std::size_t(instance);
  float* s = inst_sig_.data() + i * D;
  if (!inst_ready_[i]) {
    const int c = instance_class_[i];
    const float* e = class_emb_.data() + std::size_t(c) * D;
    std::copy(e, e + D, s);
    const auto& nb = class_neighbours_[std::size_t(c)];
    if (cfg_.instance_confusion > 0 && !nb.empty()) {
      std::uint64_t state = hashCombine(hashCombine(cfg_.seed, kInstanceTag), std::uint64_t(instance));
      const int k = nb[std::size_t(splitmix64(state) % nb.size())];
      const float a = float(cfg_.instance_confusion) * std::fabs(gaussian(state));
      const float* ek = class_emb_.data() + std::size_t(k) * D;
      for (std::size_t d = 0; d < D; ++d) s[d] += a * ek[d];
      normalise(s, cfg_.dim);
    }
    inst_ready_[i] = 1;
  }
  return s;
}

void SimImageEncoder::prepareGrid(int width, int height) {
  if (width == width_ && height == height_) return;
  width_ = width, height_ = height;
  grid_ = simPatchGrid(cfg_, width, height);
  // PatchFeatures' cell rule: pixel u is in column floor(u * cols / width).
  col_begin_.assign(std::size_t(grid_.cols) + 1, width);
  for (int u = width - 1; u >= 0; --u) col_begin_[std::size_t(std::int64_t(u) * grid_.cols / width)] = u;
  // A column no pixel falls in (images narrower than the grid) starts where the next one does.
  for (int c = grid_.cols - 1; c >= 0; --c)
    col_begin_[std::size_t(c)] = std::min(col_begin_[std::size_t(c)], col_begin_[std::size_t(c) + 1]);
  row_cell_.resize(std::size_t(height));
  for (int v = 0; v < height; ++v) row_cell_[std::size_t(v)] = int(std::int64_t(v) * grid_.rows / height);
  cells_.resize(std::size_t(grid_.rows) * std::size_t(grid_.cols));
}

void SimImageEncoder::encode(const EncoderInput& in, PatchFeatures& out) {
  if (!in.labels)
    throw std::invalid_argument(
        "sim encoder: the input has no ground-truth labels (EncoderInput::labels is null); the sim encoder "
        "simulates CLIP from a dataset's labels, so use a dataset with ground truth (synthetic, replica-sem) "
        "or the 'none' encoder");
  const cv::Mat& inst = in.labels->instance;
  const cv::Mat& part = in.labels->part;
  if (inst.empty() || inst.type() != CV_32SC1)
    throw std::invalid_argument("sim encoder: the instance label image must be a non-empty CV_32SC1 image");
  if (!part.empty() && (part.type() != CV_32SC1 || part.size() != inst.size()))
    throw std::invalid_argument(fmt::format("sim encoder: the part label image must be CV_32SC1 of {}x{} like the "
                                            "instance image, got type {} of {}x{}",
                                            inst.cols, inst.rows, part.type(), part.cols, part.rows));
  if (in.colour && !in.colour->empty() && in.colour->size() != inst.size())
    throw std::invalid_argument(fmt::format("sim encoder: colour image {}x{} and labels {}x{} differ in size",
                                            in.colour->cols, in.colour->rows, inst.cols, inst.rows));

  const int W = inst.cols, H = inst.rows, D = cfg_.dim;
  prepareGrid(W, H);
  const int rows = grid_.rows, cols = grid_.cols;
  for (auto& c : cells_) c.clear();

  // One pass over the labels: per image row, per cell column, run-length count the
  // (instance, part) labels into the cell's short list. Void pixels become instance 0.
  const int n_inst = int(instance_class_.size()), n_part = n_part_;
  const bool has_part = !part.empty() && cfg_.part_weight > 0;
  for (int v = 0; v < H; ++v) {
    const int* ip = inst.ptr<int>(v);
    const int* pp = has_part ? part.ptr<int>(v) : nullptr;
    const std::size_t cell_row = std::size_t(row_cell_[std::size_t(v)]) * std::size_t(cols);
    for (int c = 0; c < cols; ++c) {
      auto& list = cells_[cell_row + std::size_t(c)];
      const int u1 = col_begin_[std::size_t(c) + 1];
      for (int u = col_begin_[std::size_t(c)]; u < u1;) {
        const int i_raw = ip[u], p_raw = pp ? pp[u] : 0;
        int j = u + 1;
        if (pp)
          while (j < u1 && ip[j] == i_raw && pp[j] == p_raw) ++j;
        else
          while (j < u1 && ip[j] == i_raw) ++j;
        const int i = i_raw > 0 && i_raw < n_inst && instance_class_[std::size_t(i_raw)] > 0 ? i_raw : 0;
        const int p = i > 0 && p_raw > 0 && p_raw < n_part ? p_raw : 0;
        const int n = j - u;
        u = j;
        auto it = std::find_if(list.rbegin(), list.rend(), [&](const Entry& e) { return e.instance == i && e.part == p; });
        if (it != list.rend())
          it->count += n;
        else
          list.push_back({i, p, n});
      }
    }
  }

  // The frame's dominant room: the context of cells whose own instances have none.
  std::fill(room_count_.begin(), room_count_.end(), 0);
  for (const auto& list : cells_)
    for (const auto& e : list)
      if (e.instance > 0) room_count_[std::size_t(instance_room_[std::size_t(e.instance)])] += e.count;
  int frame_room = 0;
  long frame_room_count = 0;
  for (std::size_t r = 1; r < room_count_.size(); ++r)
    if (room_count_[r] > frame_room_count) frame_room = int(r), frame_room_count = room_count_[r];

  out.rows = rows, out.cols = cols, out.dim = D;
  out.image_width = W, out.image_height = H;
  out.data.resize(std::size_t(rows) * std::size_t(cols) * std::size_t(D));
  const float pw = has_part ? float(cfg_.part_weight) : 0.0f;
  const float cw = float(cfg_.context_weight);
  const float noise_amp = float(cfg_.noise_sigma / std::sqrt(double(kNoiseTerms)));
  const auto noise_seed = hashCombine(hashCombine(cfg_.seed, kNoiseTag), std::uint64_t(in.frame_index));

  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c) {
      const auto& list = cells_[std::size_t(r) * std::size_t(cols) + std::size_t(c)];
      std::fill(mix_.begin(), mix_.end(), 0.0f);
      int dominant = 0;
      long dominant_count = 0;
      for (std::size_t k = 0; k < list.size(); ++k) {
        const Entry& e = list[k];
        const float w = float(e.count);
        if (e.instance == 0) {
          for (int d = 0; d < D; ++d) mix_[std::size_t(d)] += w * background_[std::size_t(d)];
          continue;
        }
        const float* s = instanceSignal(e.instance);
        if (e.part > 0 && pw > 0) {
          const float* p = part_emb_.data() + std::size_t(e.part) * std::size_t(D);
          const float ws = w * (1 - pw), wp = w * pw;
          for (int d = 0; d < D; ++d) mix_[std::size_t(d)] += ws * s[d] + wp * p[d];
        } else {
          for (int d = 0; d < D; ++d) mix_[std::size_t(d)] += w * s[d];
        }
        // Total pixels of this instance over its parts (lists are short).
        long total = 0;
        for (const auto& f : list)
          if (f.instance == e.instance) total += f.count;
        if (total > dominant_count || (total == dominant_count && e.instance < dominant))  // ties: lowest id
          dominant = e.instance, dominant_count = total;
      }
      normalise(mix_.data(), D);

      int room = dominant > 0 ? instance_room_[std::size_t(dominant)] : 0;
      if (room == 0) room = frame_room;
      const float* ctx = room_emb_.data() + std::size_t(room) * std::size_t(D);
      float* f = out.cell(r, c);
      const std::uint64_t cell_id = std::uint64_t(r) * std::uint64_t(cols) + std::uint64_t(c);
      for (int d = 0; d < D; ++d) f[d] = mix_[std::size_t(d)] + cw * ctx[d];
      if (cfg_.confusion_sigma > 0 && !scene_classes_.empty()) {
        std::uint64_t state = hashCombine(hashCombine(noise_seed, kConfusionTag), cell_id);
        for (int k = 0; k < cfg_.confusion_draws; ++k) {
          const int cls = scene_classes_[std::size_t(splitmix64(state) % scene_classes_.size())];
          const float g = float(cfg_.confusion_sigma) * gaussian(state);
          const float* ek = class_emb_.data() + std::size_t(cls) * std::size_t(D);
          for (int d = 0; d < D; ++d) f[d] += g * ek[d];
        }
      }
      if (noise_amp > 0) {
        std::uint64_t state = hashCombine(noise_seed, cell_id);
        for (int k = 0; k < kNoiseTerms; ++k) {
          const std::uint64_t bits = splitmix64(state);
          const float* p = noise_pool_.data() + std::size_t(bits % kNoisePool) * std::size_t(D);
          const int shift = int((bits >> 16) % std::uint64_t(D));
          const float a = (bits >> 63) ? -noise_amp : noise_amp;
          for (int d = 0; d < D - shift; ++d) f[d] += a * p[d + shift];
          for (int d = D - shift; d < D; ++d) f[d] += a * p[d + shift - D];
        }
      }
      normalise(f, D);
    }
}

// ---- Text side ---------------------------------------------------------------------------

SimTextEncoder::SimTextEncoder(const SimEncoderConfig& cfg, const dataset::GroundTruthTables* gt) : cfg_(cfg) {
  validate(cfg_);
  vocab_ = std::make_unique<SimVocabulary>(cfg_);
  if (gt)
    for (const auto& n : datasetSimNames(*gt)) vocab_->addKnownName(n);
}

SimTextEncoder::~SimTextEncoder() = default;

std::string SimTextEncoder::resolve(const std::string& text) const {
  const std::string norm = normaliseName(text);
  const auto words = splitWords(norm);
  // "a photo of a {}", "a sculpture of the {}": the name follows the template's "of <article>".
  std::size_t start = 0;
  for (std::size_t i = 0; i + 1 < words.size(); ++i)
    if (words[i] == "of" && isArticle(words[i + 1])) {
      start = i + 2;
      break;
    }
  const std::string region = join(words, start, words.size());
  std::string name = vocab_->findKnownName(region);
  if (name.empty() && start > 0) name = vocab_->findKnownName(norm);
  if (!name.empty()) return name;
  std::vector<std::string> rest;
  for (std::size_t i = start; i < words.size(); ++i)
    if (!isTemplateWord(words[i])) rest.push_back(words[i]);
  if (rest.empty()) return region.empty() ? norm : region;
  return join(rest, 0, rest.size());
}

std::vector<float> SimTextEncoder::embed(const std::string& text) {
  const std::string name = resolve(text);
  std::vector<float> out = vocab_->embedding(name);
  if (cfg_.template_sigma > 0) {
    // The template is the text with the name cut out: the same template shifts every name
    // the same way, as CLIP's prompt wording does.
    std::string key(1, ' '), needle(1, ' ');
    key.append(normaliseName(text)).push_back(' ');
    needle.append(name).push_back(' ');
    if (const auto at = key.find(needle); !name.empty() && at != std::string::npos)
      key.replace(at, needle.size(), " {} ");
    const auto seed = hashCombine(hashCombine(cfg_.vocabulary_seed, kTemplateTag), hashString(key));
    addGaussian(seed, float(cfg_.template_sigma / std::sqrt(double(cfg_.dim))), cfg_.dim, out.data());
    normalise(out.data(), cfg_.dim);
  }
  return out;
}

}  // namespace fa::features
