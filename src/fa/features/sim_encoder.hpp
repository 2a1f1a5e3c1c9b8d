#pragma once
// SIMULATION backend of step 5 (docs/sim-backends.md, "sim encoder"): "sim" image and text
// encoders that imitate dense CLIP (ViT-L/14 @ 336 px made dense the MaskCLIP way,
// ../shared/docs/models.md) from ground-truth labels, so the fusion, query and exploration
// stages can be built and tested without a GPU or network weights. No pixel colour is read.
//
// Model (every parameter is a field of SimEncoderConfig):
//  * Names: every class, part ("chair seat"), room type and free text has a fixed unit
//    embedding in R^dim (SimVocabulary, sim_vocabulary.hpp): an own direction that
//    dominates, plus directions shared by names with common words, categories (a
//    hand-written table: seating, kitchen appliances, bathroom fixtures, safety items, ...)
//    and typical room types, plus one direction common to all names. With the defaults,
//    unrelated names have cosine ~0.1-0.2, related ones ~0.4-0.8 (docs/sim-backends.md).
//  * Grid: the image is (virtually) resized, aspect kept, so its shorter side is
//    input_height px, each side rounded to a multiple of patch_px; one cell per patch.
//    640x480 -> 448x336 -> 32x24 cells; 1200x680 -> 588x336 -> 42x24 (simPatchGrid).
//  * Cell feature: with the pixels of cell (r, c) as PatchFeatures defines them,
//      m   = normalise( sum over labels l in the cell of  n_l * s_l )         (area-weighted)
//      s_l = (1 - part_weight) * s_i + part_weight * e("class part")  for a pixel of instance i
//            with a part (s_i alone without one); e("background") for a pixel with no
//            instance or a void class;
//      s_i = normalise( e(class_i) + a_i * e(confuser_i) ): each instance is fixedly confused
//            with one of the confusion_neighbours classes of the scene most similar to its
//            own (a_i = instance_confusion * |N(0,1)|, both seeded by (seed, instance)):
//            CLIP's systematic, view-independent errors, which fusion cannot average away;
//      f   = normalise( m + context_weight * e(room type)
//                       + sum_{k < confusion_draws} g_k * e(random scene class)   g_k ~ N(0, confusion_sigma^2)
//                       + isotropic Gaussian noise of norm ~noise_sigma ),
//            e(room type) of the room of the cell's dominant instance (most pixels, lowest
//            id on ties; else the frame's dominant room, else, without room tables, the mean
//            embedding of the scene's classes): CLIP's patch tokens carry the image context. The two noise terms are
//            seeded by (seed, frame_index, cell): view-dependent and reproducible. Isotropic
//            noise alone barely moves an arg-max in 768-d (its projection on a class is
//            ~noise_sigma / 28); the confusion draws are what flips cells between the
//            scene's classes the way real patch features do.
//  * Text: lower-cased, punctuation dropped; the words after a template's "of a/an/the/my"
//    (when present) are searched for the longest known name ("a photo of a fire
//    extinguisher." -> "fire extinguisher"; "a sculpture of a chair." -> "chair"); the
//    result is e(name) + a perturbation of norm template_sigma seeded by the template (the
//    text with the name replaced by "{}"), normalised. Text with no known name is embedded
//    as a name of its own non-template words (unknown names still work).
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fa/features/encoder.hpp"

namespace fa::features {

struct SimEncoderConfig {
  int dim = 768;                  ///< floats per feature (CLIP ViT-L/14: 768)
  int patch_px = 14;              ///< px of the resized input per patch
  int input_height = 336;         ///< px, the shorter image side after the aspect-preserving resize
  std::uint64_t seed = 0;         ///< seeds the view noise and the instance offsets
  double noise_sigma = 0.5;       ///< norm of the per-view, per-cell isotropic Gaussian noise (signal norm 1)
  double confusion_sigma = 0.4;   ///< std of the per-view, per-cell weight of each confusion class
  int confusion_draws = 2;        ///< scene classes drawn per cell and view for the confusion noise
  double instance_confusion = 0.6;  ///< scale of the fixed per-instance confuser weight (|N(0,1)| times this)
  int confusion_neighbours = 5;   ///< an instance's confuser is one of this many most similar scene classes
  double context_weight = 0.3;    ///< weight of the room-type (scene) embedding mixed into every cell
  double part_weight = 0.3;       ///< share of the part embedding ("chair seat") in a pixel with a part, [0, 1]
  double template_sigma = 0.1;    ///< norm of the text side's prompt-template perturbation
  std::uint64_t vocabulary_seed = 0;  ///< seeds the name embeddings (the same for text and image)
  double name_own_weight = 1.0;       ///< weight of a name's own direction
  double name_word_weight = 0.75;     ///< weight of the word directions
  double name_modifier_weight = 0.6;  ///< weight of a modifier word relative to the head (last) word
  double name_category_weight = 0.95; ///< weight of the category directions
  double name_room_weight = 0.7;      ///< weight of the typical-room directions of an object
  double name_room_type_weight = 1.0; ///< weight of a room type's own room direction
  double name_common_weight = 0.7;    ///< weight of the direction shared by every name

  template <class V>
  void visit(V&& v) {
    v("dim", dim, "", "feature dimension");
    v("patch_px", patch_px, "px", "patch size of the resized input");
    v("input_height", input_height, "px", "shorter image side after the aspect-preserving resize");
    v("seed", seed, "", "seed of the view noise and instance offsets");
    v("noise_sigma", noise_sigma, "", "norm of the per-view, per-cell noise (signal norm 1)");
    v("confusion_sigma", confusion_sigma, "", "std of the per-view weight of each confusion class");
    v("confusion_draws", confusion_draws, "classes", "scene classes drawn per cell and view for confusion");
    v("instance_confusion", instance_confusion, "", "scale of the fixed per-instance confuser weight");
    v("confusion_neighbours", confusion_neighbours, "classes", "most similar classes an instance's confuser comes from");
    v("context_weight", context_weight, "", "weight of the room-type context in every cell");
    v("part_weight", part_weight, "", "share of the part embedding in a pixel with a part, 0..1");
    v("template_sigma", template_sigma, "", "norm of the text prompt-template perturbation");
    v("vocabulary_seed", vocabulary_seed, "", "seed of the name embeddings");
    v("name_own_weight", name_own_weight, "", "weight of a name's own direction");
    v("name_word_weight", name_word_weight, "", "weight of the shared word directions");
    v("name_modifier_weight", name_modifier_weight, "", "modifier word weight relative to the head word");
    v("name_category_weight", name_category_weight, "", "weight of the shared category directions");
    v("name_room_weight", name_room_weight, "", "weight of an object's typical-room directions");
    v("name_room_type_weight", name_room_type_weight, "", "weight of a room type's own room direction");
    v("name_common_weight", name_common_weight, "", "weight of the direction every name shares");
  }
};

/// Patch grid of an image (see the header comment): shorter side -> input_height, each
/// resized side = max(1, round(side * input_height / shorter / patch_px)) * patch_px.
struct PatchGrid {
  int rows = 0, cols = 0;
};
PatchGrid simPatchGrid(const SimEncoderConfig& cfg, int image_width, int image_height);

class SimVocabulary;

/// The sim image encoder. Reads only in.labels (throws std::invalid_argument without them).
/// Not thread-safe: it keeps per-frame buffers and caches; use one per thread.
class SimImageEncoder final : public ImageEncoder {
 public:
  /// Copies what it needs from `gt`. Throws std::invalid_argument on a bad config.
  SimImageEncoder(const SimEncoderConfig& cfg, const dataset::GroundTruthTables& gt);
  ~SimImageEncoder() override;

  std::string name() const override { return "sim"; }
  int dim() const override { return cfg_.dim; }
  bool needsGroundTruth() const override { return true; }
  /// Encodes the frame's labels (in.labels->instance CV_32SC1, optional part CV_32SC1 of the
  /// same size; in.colour, when given, must have that size too) into `out`, reusing its buffer.
  void encode(const EncoderInput& in, PatchFeatures& out) override;

 private:
  struct Entry {
    int instance, part, count;
  };
  void prepareGrid(int width, int height);
  const float* instanceSignal(int instance);

  SimEncoderConfig cfg_;
  std::unique_ptr<SimVocabulary> vocab_;
  std::vector<int> instance_class_, instance_room_;  ///< instance id -> class id / room id
  int n_part_ = 1;
  std::vector<float> class_emb_;  ///< class id -> e(class name); unused ids -> e("background")
  std::vector<float> part_emb_;   ///< part id -> e("class part")
  std::vector<float> room_emb_;   ///< room id -> e(room type); id 0 -> scene context
  std::vector<float> background_;
  std::vector<int> scene_classes_;                 ///< classes of the instances, sorted, unique
  std::vector<std::vector<int>> class_neighbours_; ///< class id -> most similar other scene classes
  std::vector<float> noise_pool_;  ///< kNoisePool unit Gaussian vectors (sim_encoder.cpp)
  std::vector<float> inst_sig_;   ///< instance id -> s_i, filled lazily
  std::vector<std::uint8_t> inst_ready_;
  // Per-frame buffers, kept across frames.
  int width_ = 0, height_ = 0;
  PatchGrid grid_;
  std::vector<int> col_begin_;  ///< cols + 1 pixel column bounds of the cell columns
  std::vector<int> row_cell_;   ///< pixel row -> cell row
  std::vector<std::vector<Entry>> cells_;
  std::vector<long> room_count_;
  std::vector<float> mix_;
};

/// The sim text encoder: the same embedding space as SimImageEncoder with the same config.
/// Not thread-safe (it caches embeddings).
class SimTextEncoder final : public TextEncoder {
 public:
  /// `gt` (optional) adds the dataset's class, part ("class part") and room-type names to
  /// the names text is matched against; the built-in vocabulary is always known.
  explicit SimTextEncoder(const SimEncoderConfig& cfg, const dataset::GroundTruthTables* gt = nullptr);
  ~SimTextEncoder() override;

  int dim() const override { return cfg_.dim; }
  std::vector<float> embed(const std::string& text) override;
  /// The name a text resolves to ("a photo of a fire extinguisher." -> "fire extinguisher");
  /// for text with no known name, its non-template words.
  std::string resolve(const std::string& text) const;

 private:
  SimEncoderConfig cfg_;
  std::unique_ptr<SimVocabulary> vocab_;
};

}  // namespace fa::features
