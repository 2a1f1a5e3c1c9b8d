#pragma once
// The name-embedding model behind the sim encoders (docs/sim-backends.md, "sim encoder"):
// a fixed unit vector in R^dim for every name ("chair", "office chair", "kitchen",
// "chair seat", or any text), built so that related names are correlated the way CLIP's
// are. Deterministic: the same name, dim, vocabulary_seed and weights give the same vector
// on every machine and run.
//
//   e(name) = normalise( w_own    * O(canonical)       own direction, dominates
//                      + w_word   * W(words)           shared by names with common words
//                      + w_cat    * C(categories)      hand-written category table
//                      + w_room   * R(typical rooms)   objects typical of a room type
//                      + w_rtype  * R(itself)          room-type names only
//                      + w_common * G )                shared by every name (CLIP's baseline)
//
// Each of O, W, C, R, G is a unit vector; the base directions are Gaussian vectors seeded
// by a 64-bit hash of a tag ("own:chair", "word:chair", "cat:seating", "room:kitchen",
// "common") and the vocabulary seed, so in 768 dimensions they are nearly orthogonal
// (|cos| ~ 0.04). W is the normalised sum of the word directions, the last word (the head
// noun: "office chair" is a chair) with weight 1, the others with name_modifier_weight.
// Aliases ("refrigerator" -> "fridge", "couch" -> "sofa") take the own direction, categories
// and rooms of their canonical name and their own words, so they are near-synonyms.
// Unknown names get the same construction with no categories or rooms.
#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "fa/features/sim_encoder.hpp"

namespace fa::features {

/// Lower-case, every character that is not a letter or digit becomes a space, runs of
/// spaces collapse, ends trimmed: "A photo of a Fire-Extinguisher." -> "a photo of a fire
/// extinguisher", "base-cabinet" -> "base cabinet".
std::string normaliseName(std::string_view text);

/// The names the built-in tables know (normalised): the synthetic catalogue and structure
/// classes, Replica's 101 classes, the room types, and the aliases. Sorted, unique.
std::vector<std::string> builtinSimNames();

/// The name of part `part` of a dataset: "<class> <part>" normalised ("chair seat"); the class
/// or the part name alone when the other is missing; empty when both are.
std::string simPartName(const dataset::GroundTruthTables& gt, std::size_t part);

/// A dataset's own names (normalised, non-empty): class names, room types, part names.
std::vector<std::string> datasetSimNames(const dataset::GroundTruthTables& gt);

/// Name -> embedding, with a cache. Not thread-safe (the cache): one per thread or guard it.
class SimVocabulary {
 public:
  explicit SimVocabulary(const SimEncoderConfig& cfg);

  int dim() const { return dim_; }

  /// The unit embedding of `name` (normalised first), cached. The reference stays valid
  /// until the vocabulary is destroyed.
  const std::vector<float>& embedding(std::string_view name);

  /// Adds a name to those text matching looks for (class, part and room names of a dataset).
  void addKnownName(std::string_view name);
  bool isKnown(std::string_view normalised_name) const { return known_.count(std::string(normalised_name)) > 0; }

  /// The longest known name (most words; the rightmost among equals) occurring as whole
  /// words in `normalised_text`; empty when none does.
  std::string findKnownName(std::string_view normalised_text) const;

  /// Canonical name of an alias ("refrigerator" -> "fridge"), or the name itself.
  std::string canonical(std::string_view normalised_name) const;

 private:
  void build(const std::string& name, std::vector<float>& out) const;

  int dim_;
  SimEncoderConfig cfg_;
  std::unordered_map<std::string, int> known_;  ///< normalised name -> word count
  int max_known_words_ = 1;
  std::unordered_map<std::string, std::vector<float>> cache_;
};

namespace sim_detail {
/// splitmix64: the seeded hash every sim backend draws its randomness from.
inline std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}
/// Mixes `v` into hash `h` (order-dependent).
inline std::uint64_t hashCombine(std::uint64_t h, std::uint64_t v) {
  std::uint64_t s = h ^ (v + 0x9e3779b97f4a7c15ull + (h << 6) + (h >> 2));
  return splitmix64(s);
}
/// 64-bit FNV-1a of a string.
std::uint64_t hashString(std::string_view s);
/// `n` floats of an approximately standard normal variate (Irwin-Hall sum of four 16-bit
/// uniforms, scaled to unit variance; bounded at +-3.46), times `scale`, added to `out`.
/// Cheap: one splitmix64 per value, which is what keeps per-frame noise fast.
void addGaussian(std::uint64_t seed, float scale, int n, float* out);
/// One standard normal variate from the stream `state` (Box-Muller).
float gaussian(std::uint64_t& state);
/// The space-separated words of a string.
std::vector<std::string> splitWords(std::string_view s);
/// Scales `v` to unit L2 norm (left as is when it is zero).
void normalise(float* v, int n);
}  // namespace sim_detail

}  // namespace fa::features
