#include "fa/features/sim_vocabulary.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <set>
#include <stdexcept>

namespace fa::features {
namespace sim_detail {

std::uint64_t hashString(std::string_view s) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char ch : s) h = (h ^ ch) * 0x100000001b3ull;
  return h;
}

void addGaussian(std::uint64_t seed, float scale, int n, float* out) {
  // Sum of four U(0,1) has mean 2 and variance 1/3: (sum - 2) * sqrt(3) has unit variance.
  // Exact Gaussian tails do not matter for noise that is normalised away; speed does.
  constexpr float kInv = 1.0f / 65536.0f;
  const float k = scale * std::sqrt(3.0f);
  std::uint64_t state = seed;
  for (int i = 0; i < n; ++i) {
    const std::uint64_t r = splitmix64(state);
    const float s = float(r & 0xffff) + float((r >> 16) & 0xffff) + float((r >> 32) & 0xffff) + float(r >> 48);
    out[i] += k * (s * kInv + 2.0f * kInv - 2.0f);  // +2/65536 centres the 16-bit uniforms
  }
}

float gaussian(std::uint64_t& state) {
  const double u1 = (double(splitmix64(state) >> 11) + 1.0) * 0x1.0p-53;  // (0, 1]
  const double u2 = double(splitmix64(state) >> 11) * 0x1.0p-53;
  return float(std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * M_PI * u2));
}

std::vector<std::string> splitWords(std::string_view s) {
  std::vector<std::string> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && s[i] == ' ') ++i;
    const std::size_t j = s.find(' ', i);
    const std::size_t end = j == std::string_view::npos ? s.size() : j;
    if (end > i) out.emplace_back(s.substr(i, end - i));
    i = end;
  }
  return out;
}

void normalise(float* v, int n) {
  // Eight partial sums: one running sum is a serial chain of dependent adds that the
  // compiler must keep in order (no -ffast-math); this runs twice per cell and frame.
  float acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  int i = 0;
  for (; i + 8 <= n; i += 8)
    for (int k = 0; k < 8; ++k) acc[k] += v[i + k] * v[i + k];
  for (; i < n; ++i) acc[0] += v[i] * v[i];
  const double s = double(acc[0] + acc[4]) + double(acc[1] + acc[5]) + double(acc[2] + acc[6]) + double(acc[3] + acc[7]);
  if (s <= 0) return;
  const float k = float(1.0 / std::sqrt(s));
  for (int j = 0; j < n; ++j) v[j] *= k;
}

}  // namespace sim_detail

namespace {

using namespace sim_detail;

// ---- The hand-written tables (normalised names) -------------------------------------------
// Categories: members of one category share a direction, which is what makes CLIP confuse a
// chair with an armchair more than with a fridge.
struct Group {
  const char* name;
  std::vector<const char*> members;
};

const std::vector<Group>& categories() {
  static const std::vector<Group> t = {
      {"furniture", {"chair", "office chair", "table", "desk", "sofa", "armchair", "coffee table", "bed", "nightstand",
                     "wardrobe", "cabinet", "shelf", "bench", "stool", "base cabinet", "wall cabinet", "tv stand",
                     "beanbag", "kitchen counter", "rack", "plant stand"}},
      {"seating", {"chair", "office chair", "sofa", "armchair", "bench", "stool", "beanbag"}},
      {"table surface", {"table", "desk", "coffee table", "nightstand", "kitchen counter", "tv stand"}},
      {"storage", {"cabinet", "wardrobe", "shelf", "nightstand", "base cabinet", "wall cabinet", "rack", "box",
                   "basket", "desk organizer", "utensil holder"}},
      {"kitchen appliance", {"fridge", "oven", "microwave", "cooktop", "major appliance", "small appliance"}},
      {"kitchenware", {"pot", "pan", "plate", "bowl", "cup", "bottle", "knife block", "kitchen utensil",
                       "utensil holder", "chopping board", "coaster"}},
      {"bathroom fixture", {"sink", "toilet", "bathtub", "shower stall", "faucet", "mirror", "towel"}},
      {"toiletries", {"toothbrush", "hair dryer", "paper towel", "tissue paper", "towel"}},
      {"safety equipment", {"fire extinguisher", "exit sign", "fire alarm", "smoke detector", "defibrillator",
                            "first aid kit"}},
      {"electronics", {"monitor", "keyboard", "laptop", "tv", "desktop computer", "mouse", "phone", "tablet", "camera",
                       "remote control", "microwave"}},
      {"decor", {"picture", "plant", "lamp", "rug", "clock", "vase", "sculpture", "candle", "curtain", "blinds",
                 "pillow", "cushion", "table runner", "plant stand", "logo", "mat"}},
      {"textile", {"towel", "blanket", "comforter", "cloth", "clothing", "set of clothing", "scarf", "pillow", "cushion",
                   "curtain", "rug", "mat", "table runner"}},
      {"personal item", {"backpack", "handbag", "bag", "umbrella", "shoe", "scarf", "clothing", "set of clothing"}},
      {"structure", {"wall", "floor", "ceiling", "door", "window", "beam", "pillar", "stair", "handrail"}},
      {"building service", {"radiator", "vent", "pipe", "switch", "wall plug", "panel", "smoke detector"}},
      {"office item", {"whiteboard", "desk organizer", "book", "trash can", "exercise ball"}},
      {"room", {"office", "kitchen", "bathroom", "bedroom", "living room", "corridor"}},
  };
  return t;
}

// Room types and the objects typical of them: an object shares its room's direction, so a
// fridge correlates with "kitchen" (and a patch of a fridge says a little "kitchen").
const std::vector<Group>& roomTypes() {
  static const std::vector<Group> t = {
      {"kitchen", {"fridge", "oven", "microwave", "sink", "kitchen counter", "cooktop", "pot", "pan", "plate", "bowl",
                   "cup", "knife block", "kitchen utensil", "utensil holder", "chopping board", "major appliance",
                   "small appliance"}},
      {"bathroom", {"toilet", "bathtub", "sink", "mirror", "towel", "shower stall", "toothbrush", "hair dryer",
                    "tissue paper", "paper towel", "faucet"}},
      {"bedroom", {"bed", "nightstand", "wardrobe", "pillow", "blanket", "comforter"}},
      {"office", {"desk", "monitor", "office chair", "keyboard", "laptop", "whiteboard", "desktop computer", "mouse",
                  "desk organizer"}},
      {"living room", {"sofa", "armchair", "coffee table", "tv", "tv stand", "rug", "cushion", "remote control",
                       "beanbag"}},
      {"corridor", {"exit sign", "fire extinguisher", "fire alarm", "defibrillator", "first aid kit", "bench"}},
  };
  return t;
}

// Aliases -> canonical names (near-synonyms, and Replica's spellings of our classes).
const std::vector<std::pair<const char*, const char*>>& aliases() {
  static const std::vector<std::pair<const char*, const char*>> t = {
      {"refrigerator", "fridge"},      {"couch", "sofa"},
      {"television", "tv"},            {"tv screen", "tv"},
      {"trash bin", "trash can"},      {"garbage can", "trash can"},
      {"bin", "trash can"},            {"waste bin", "trash can"},
      {"dustbin", "trash can"},        {"indoor plant", "plant"},
      {"potted plant", "plant"},       {"computer keyboard", "keyboard"},
      {"computer monitor", "monitor"}, {"hallway", "corridor"},
      {"hall", "corridor"},            {"exit", "exit sign"},
      {"extinguisher", "fire extinguisher"}, {"aed", "defibrillator"},
      {"first aid", "first aid kit"},  {"countertop", "kitchen counter"},
      {"counter", "kitchen counter"},  {"cupboard", "cabinet"},
      {"bookshelf", "shelf"},          {"bookcase", "shelf"},
      {"painting", "picture"},         {"carpet", "rug"},
      {"washbasin", "sink"},           {"bath", "bathtub"},
      {"closet", "wardrobe"},          {"bedside table", "nightstand"},
      {"microwave oven", "microwave"}, {"restroom", "bathroom"},
      {"lounge", "living room"},
  };
  return t;
}

// The classes of our synthetic catalogue (src/fa/sim/catalogue.cpp, building.cpp) and of
// Replica (info_semantic.json), as the datasets spell them.
const std::vector<const char*>& datasetClasses() {
  static const std::vector<const char*> t = {
      // synthetic
      "wall", "floor", "ceiling", "window", "door", "chair", "office chair", "table", "desk", "sofa", "armchair",
      "coffee table", "bed", "nightstand", "wardrobe", "cabinet", "shelf", "sink", "toilet", "bathtub", "mirror",
      "towel", "fridge", "oven", "microwave", "kitchen counter", "monitor", "keyboard", "laptop", "plant", "lamp",
      "trash can", "whiteboard", "picture", "clock", "rug", "tv", "fire extinguisher", "exit sign", "first-aid kit",
      "fire alarm", "defibrillator", "radiator", "bench", "smoke detector",
      // Replica
      "backpack", "base-cabinet", "basket", "bathtub", "beam", "beanbag", "bed", "bench", "bike", "bin", "blanket",
      "blinds", "book", "bottle", "box", "bowl", "camera", "cabinet", "candle", "chair", "chopping-board", "clock",
      "cloth", "clothing", "coaster", "comforter", "computer-keyboard", "cup", "cushion", "curtain", "ceiling",
      "cooktop", "countertop", "desk", "desk-organizer", "desktop-computer", "door", "exercise-ball", "faucet", "floor",
      "handbag", "hair-dryer", "handrail", "indoor-plant", "knife-block", "kitchen-utensil", "lamp", "laptop",
      "major-appliance", "mat", "microwave", "monitor", "mouse", "nightstand", "pan", "panel", "paper-towel", "phone",
      "picture", "pillar", "pillow", "pipe", "plant-stand", "plate", "pot", "rack", "refrigerator", "remote-control",
      "scarf", "sculpture", "shelf", "shoe", "shower-stall", "sink", "small-appliance", "sofa", "stair", "stool",
      "switch", "table", "table-runner", "tablet", "tissue-paper", "toilet", "toothbrush", "towel", "tv-screen",
      "tv-stand", "umbrella", "utensil-holder", "vase", "vent", "wall", "wall-cabinet", "wall-plug", "wardrobe",
      "window", "rug", "logo", "bag", "set-of-clothing",
  };
  return t;
}

// Words that carry no meaning of their own in a name ("set of clothing").
bool isStopword(std::string_view w) {
  static const std::set<std::string_view> s = {"a", "an", "the", "of", "and", "with", "for", "in", "on", "to", "my"};
  return s.count(w) > 0;
}

// Unit Gaussian direction of a tag; Box-Muller here (once per name, exactness is free).
void addDirection(std::uint64_t vocab_seed, const std::string& tag, float weight, int dim, float* out,
                  std::vector<float>& scratch) {
  scratch.assign(std::size_t(dim), 0.0f);
  std::uint64_t state = hashCombine(hashString(tag), vocab_seed);
  for (int i = 0; i < dim; i += 2) {
    const double u1 = (double(splitmix64(state) >> 11) + 1.0) * 0x1.0p-53;  // (0, 1]
    const double u2 = double(splitmix64(state) >> 11) * 0x1.0p-53;
    const double r = std::sqrt(-2.0 * std::log(u1));
    scratch[std::size_t(i)] = float(r * std::cos(2 * M_PI * u2));
    if (i + 1 < dim) scratch[std::size_t(i) + 1] = float(r * std::sin(2 * M_PI * u2));
  }
  normalise(scratch.data(), dim);
  for (int i = 0; i < dim; ++i) out[i] += weight * scratch[std::size_t(i)];
}

// Adds weight * normalise(sum of the directions of `tags`) to out.
void addMeanDirection(std::uint64_t vocab_seed, const std::vector<std::pair<std::string, float>>& tags, float weight,
                      int dim, float* out, std::vector<float>& scratch) {
  if (tags.empty() || weight == 0) return;
  std::vector<float> sum(std::size_t(dim), 0.0f);
  for (const auto& [tag, w] : tags) addDirection(vocab_seed, tag, w, dim, sum.data(), scratch);
  normalise(sum.data(), dim);
  for (int i = 0; i < dim; ++i) out[i] += weight * sum[std::size_t(i)];
}

const std::unordered_map<std::string, std::string>& aliasMap() {
  static const std::unordered_map<std::string, std::string> m = [] {
    std::unordered_map<std::string, std::string> r;
    for (const auto& [a, c] : aliases()) r.emplace(a, c);
    return r;
  }();
  return m;
}

}  // namespace

std::string normaliseName(std::string_view text) {
  std::string out;
  out.reserve(text.size());
  bool space = true;  // suppresses leading and repeated spaces
  for (unsigned char ch : text) {
    if (std::isalnum(ch)) {
      out.push_back(char(std::tolower(ch)));
      space = false;
    } else if (!space) {
      out.push_back(' ');
      space = true;
    }
  }
  if (!out.empty() && out.back() == ' ') out.pop_back();
  return out;
}

std::vector<std::string> builtinSimNames() {
  std::set<std::string> s;
  for (const char* c : datasetClasses()) s.insert(normaliseName(c));
  for (const auto& g : categories())
    for (const char* m : g.members) s.insert(m);
  for (const auto& g : roomTypes()) s.insert(g.name);
  for (const auto& [a, c] : aliases()) s.insert(a), s.insert(c);
  return {s.begin(), s.end()};
}

std::string simPartName(const dataset::GroundTruthTables& gt, std::size_t part) {
  if (part == 0 || part >= gt.part_names.size()) return {};
  const int c = part < gt.part_class.size() ? gt.part_class[part] : 0;
  const std::string cls = normaliseName(gt.className(c)), name = normaliseName(gt.part_names[part]);
  return cls.empty() ? name : name.empty() ? cls : cls + " " + name;
}

std::vector<std::string> datasetSimNames(const dataset::GroundTruthTables& gt) {
  std::vector<std::string> out;
  auto add = [&](std::string n) {
    if (!n.empty()) out.push_back(std::move(n));
  };
  for (const auto& n : gt.class_names) add(normaliseName(n));
  for (const auto& n : gt.room_types) add(normaliseName(n));
  for (std::size_t p = 1; p < gt.part_names.size(); ++p) add(simPartName(gt, p));
  return out;
}

SimVocabulary::SimVocabulary(const SimEncoderConfig& cfg) : dim_(cfg.dim), cfg_(cfg) {
  if (cfg.dim <= 0) throw std::invalid_argument("sim vocabulary: dim must be positive, got " + std::to_string(cfg.dim));
  for (const auto& n : builtinSimNames()) addKnownName(n);
}

void SimVocabulary::addKnownName(std::string_view name) {
  const std::string n = normaliseName(name);
  if (n.empty()) return;
  const int words = int(splitWords(n).size());
  known_[n] = words;
  max_known_words_ = std::max(max_known_words_, words);
}

std::string SimVocabulary::canonical(std::string_view normalised_name) const {
  const auto it = aliasMap().find(std::string(normalised_name));
  return it == aliasMap().end() ? std::string(normalised_name) : it->second;
}

std::string SimVocabulary::findKnownName(std::string_view normalised_text) const {
  const auto words = splitWords(normalised_text);
  std::string best;
  int best_words = 0;
  for (std::size_t i = 0; i < words.size(); ++i) {
    std::string span;
    for (std::size_t k = 0; k < std::size_t(max_known_words_) && i + k < words.size(); ++k) {
      if (k) span += ' ';
      span += words[i + k];
      // >= keeps the rightmost of equally long matches: in CLIP's templates the class name
      // comes last ("a sculpture of a chair").
      if (int(k) + 1 >= best_words && known_.count(span)) best = span, best_words = int(k) + 1;
    }
  }
  return best;
}

const std::vector<float>& SimVocabulary::embedding(std::string_view name) {
  std::string n = normaliseName(name);
  auto it = cache_.find(n);
  if (it != cache_.end()) return it->second;
  std::vector<float> v;
  build(n, v);
  return cache_.emplace(std::move(n), std::move(v)).first->second;
}

void SimVocabulary::build(const std::string& name, std::vector<float>& out) const {
  const int D = dim_;
  const std::uint64_t vs = cfg_.vocabulary_seed;
  out.assign(std::size_t(D), 0.0f);
  std::vector<float> scratch;
  const std::string canon = canonical(name);

  // Own direction (of the canonical name: aliases are near-synonyms).
  addDirection(vs, "own:" + canon, float(cfg_.name_own_weight), D, out.data(), scratch);

  // Words, head noun (last word) strongest.
  std::vector<std::pair<std::string, float>> words;
  const auto ws = splitWords(name);
  int last = -1;
  for (int i = 0; i < int(ws.size()); ++i)
    if (!isStopword(ws[std::size_t(i)])) last = i;
  for (int i = 0; i < int(ws.size()); ++i)
    if (!isStopword(ws[std::size_t(i)]))
      words.emplace_back("word:" + ws[std::size_t(i)], i == last ? 1.0f : float(cfg_.name_modifier_weight));
  addMeanDirection(vs, words, float(cfg_.name_word_weight), D, out.data(), scratch);

  // Categories and typical rooms of the canonical name.
  std::vector<std::pair<std::string, float>> cats, rooms;
  for (const auto& g : categories())
    for (const char* m : g.members)
      if (canon == m) cats.emplace_back(std::string("cat:") + g.name, 1.0f);
  for (const auto& g : roomTypes())
    for (const char* m : g.members)
      if (canon == m) rooms.emplace_back(std::string("room:") + g.name, 1.0f);
  addMeanDirection(vs, cats, float(cfg_.name_category_weight), D, out.data(), scratch);
  addMeanDirection(vs, rooms, float(cfg_.name_room_weight), D, out.data(), scratch);
  for (const auto& g : roomTypes())
    if (canon == g.name) addDirection(vs, std::string("room:") + g.name, float(cfg_.name_room_type_weight), D, out.data(), scratch);

  addDirection(vs, "common", float(cfg_.name_common_weight), D, out.data(), scratch);
  normalise(out.data(), D);
}

}  // namespace fa::features
