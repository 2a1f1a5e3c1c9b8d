// fa query MAP "text": the segments that best match a natural-language query.
// fa eval MAP --gt DATASET: 3-D semantic accuracy under either published protocol.
#include <cmath>
#include <cstdio>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app.hpp"
#include "fa/core/error.hpp"
#include "fa/core/image_io.hpp"
#include "fa/eval/map_eval.hpp"
#include "fa/features/clip_tokenizer.hpp"
#include "fa/features/encoders.hpp"
#include "fa/segments/efficientsam_segmenter.hpp"
#include "fa/map/mesher.hpp"
#include "fa/query/query.hpp"
#include "fa/viz/mesh_render.hpp"

namespace fa::app {
namespace {

/// The clip settings for a map's text encoder: the map remembers the model folder that built
/// it (map.json "models"); an explicit --set clip.models wins.
features::ClipConfig mapClip(const Settings& s, const pipeline::LoadedMap& m) {
  features::ClipConfig c = s.semantic.clip;
  if (!m.models.empty() && c.models == features::ClipConfig{}.models) c.models = m.models;
  return c;
}

struct QueryOptions {
  ConfigOptions cfg;
  std::string map, text, png, ply, json_file, templates = "imagenet";
  std::size_t top = 5;
  bool json = false;
};

std::vector<std::string> queryTemplates(const std::string& which) {
  if (which == "imagenet") return eval::imagenetTemplates();
  if (which == "photo") return {eval::kFindAnythingPrompt};
  if (which == "none") return {"{}"};
  throw InputError("--templates " + which, "expected imagenet (CLIP's 80), photo (\"a photo of a {}.\") or none");
}

void runQuery(Settings& s, const QueryOptions& o) {
  resolveConfig(s, o.cfg, "");
  printConfig(s, o.cfg);
  s.query.validate();
  const auto m = pipeline::loadMapFolder(o.map);
  if (m.submaps.featureDim() == 0)
    throw InputError(o.map, "this map has no features (it was built with --encoder none): nothing to query");
  auto text = features::makeTextEncoder(m.encoder.empty() ? "sim" : m.encoder, s.semantic.sim_encoder, nullptr, mapClip(s, m));
  const auto q = query::embedQuery(*text, o.text, queryTemplates(o.templates));
  const auto act = query::activations(m.submaps, q);
  const auto hits = query::searchSubmaps(m.submaps, act, o.top, s.query);
  nlohmann::json j;
  j["text"] = o.text;
  j["map"] = o.map;
  j["templates"] = o.templates;
  j["submaps"] = m.submaps.size();
  j["top"] = nlohmann::json::array();
  for (const auto& h : hits) j["top"].push_back(query::hitJson(h, m.submaps));
  if (!o.png.empty() || !o.ply.empty()) {
    const auto mesh = query::activationMesh(m.submaps, act);
    if (!o.ply.empty()) map::writeMeshPly(mesh, o.ply);
    if (!o.png.empty()) viz::writeMeshOverviewPng(mesh, m.up_W, o.png);
  }
  if (!o.json_file.empty()) writeFileAtomic(o.json_file, j.dump(2) + "\n");
  if (o.json) {
    std::printf("%s\n", j.dump(2).c_str());
    return;
  }
  std::printf("query \"%s\": %zu of %zu segments in %zu submap(s) shown\n", o.text.c_str(), hits.size(), m.submaps.segmentCount(),
              m.submaps.size());
  std::printf("  rank  segment  submap   score  voxels  centroid in W (m)      merged\n");
  for (std::size_t k = 0; k < hits.size(); ++k) {
    const auto& h = hits[k];
    std::printf("  %4zu  %7u  %6zu  %6.3f  %6u  (%5.2f, %5.2f, %5.2f)  %zu\n", k + 1, h.hit.segment.id, h.submap, h.hit.score,
                h.hit.segment.voxels, h.centroid_W.x(), h.centroid_W.y(), h.centroid_W.z(), h.merged.size());
  }
  if (!o.png.empty()) std::printf("  activation picture: %s\n", o.png.c_str());
  if (!o.ply.empty()) std::printf("  activation mesh: %s\n", o.ply.c_str());
}

struct EvalOptions {
  ConfigOptions cfg;
  std::string map, gt, protocol = "findanything", json_file, prompt = eval::kFindAnythingPrompt;
};

void runEval(Settings& s, const EvalOptions& o) {
  resolveConfig(s, o.cfg, "");
  printConfig(s, o.cfg);
  if (o.protocol != "findanything" && o.protocol != "rayfronts")
    throw InputError("--protocol " + o.protocol, "expected findanything or rayfronts");
  const auto m = pipeline::loadMapFolder(o.map);
  if (m.submaps.featureDim() == 0) throw InputError(o.map, "this map has no features (built with --encoder none)");
  const auto gt = eval::datasetGroundTruth(o.gt, m.submaps.mapConfig().voxel_size);
  auto text = features::makeTextEncoder(m.encoder.empty() ? "sim" : m.encoder, s.semantic.sim_encoder, nullptr, mapClip(s, m));
  eval::MapEvalOptions opt;
  opt.protocol = o.protocol;
  opt.prompt = o.prompt;
  const auto ct = eval::classText(gt, *text, opt);
  // A SLAM map is aligned to the ground truth with the Sim(3) fitted when it was built.
  const Eigen::Matrix4d S_gt_W = m.S_gt_W.value_or(Eigen::Matrix4d::Identity());
  if (m.S_gt_W && !o.cfg.quiet) std::fprintf(stderr, "aligned to the ground truth with map.json's S_gt_W (scale %.4f)\n",
                                               std::cbrt(S_gt_W.topLeftCorner<3, 3>().determinant()));
  const auto ev = eval::evaluateSubmaps(m.submaps, S_gt_W, gt, ct, opt, o.gt);
  const auto& res = ev.result;
  std::printf("%s", fmt::format("protocol {}: mAcc {:.2f}, f-mIoU {:.2f}, mIoU {:.2f}, acc {:.2f} ({} {} counted; "
                                "{} predicted points, {} without a segment left out)\n",
                                res.protocol, res.mAcc, res.fmIoU, res.mIoU, res.acc, res.units,
                                o.protocol == "findanything" ? "mesh vertices" : "GT voxels", ev.predicted, ev.unlabelled)
                        .c_str());
  std::printf("%s\n", res.toMarkdownTable().c_str());
  if (!o.json_file.empty()) writeFileAtomic(o.json_file, ev.toJson().dump(2) + "\n");
}

}  // namespace

void registerQuery(CLI::App& app, Settings& s) {
  auto o = std::make_shared<QueryOptions>();
  auto* cmd = app.add_subcommand("query", "rank the segments of a saved map by similarity to a text query");
  cmd->add_option("map", o->map, "map folder written by fa map (or its map.famap)")->required();
  cmd->add_option("text", o->text, "the query, e.g. \"fire extinguisher\"")->required();
  cmd->add_option("--top", o->top, "number of segments to list")->capture_default_str();
  cmd->add_option("--templates", o->templates, "prompt templates: imagenet (CLIP's 80), photo or none")->capture_default_str();
  cmd->add_flag("--json", o->json, "print JSON instead of a table");
  cmd->add_option("--json-file", o->json_file, "also write the JSON to this file");
  cmd->add_option("--png", o->png, "write a picture of the map coloured by activation (heat map)");
  cmd->add_option("--ply", o->ply, "write the mesh coloured by activation");
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runQuery(s, *o); });
}

void registerTokenize(CLI::App& app) {
  struct Options {
    std::string vocab;
    std::vector<std::string> texts;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("tokenize", "CLIP token ids of texts, one line each (start and end tokens included)");
  cmd->add_option("--vocab", o->vocab, "CLIP's BPE merges file (bpe_simple_vocab_16e6.txt.gz)")->required();
  cmd->add_option("texts", o->texts, "texts to tokenize")->required();
  cmd->callback([o] {
    const features::ClipTokenizer tok(o->vocab);
    for (const auto& t : o->texts) {
      const auto ids = tok.tokenize(t);
      std::string line;
      for (std::size_t i = 0; i < ids.size(); ++i) line += (i ? " " : "") + std::to_string(ids[i]);
      std::printf("%s\n", line.c_str());
    }
  });
}

void registerModels(CLI::App& app) {
  struct Options {
    std::string dir, vocab;
    int dim = 32;
  };
  auto o = std::make_shared<Options>();
  auto* models = app.add_subcommand("models", "model files for the real backends");
  models->require_subcommand(1);
  auto* tiny = models->add_subcommand("tiny", "write tiny random models that meet the clip and efficientsam contracts (no weights needed)");
  tiny->add_option("dir", o->dir, "output folder")->required();
  tiny->add_option("--dim", o->dim, "feature dimension")->capture_default_str();
  tiny->add_option("--vocab", o->vocab, "CLIP's BPE merges file to copy beside them (the text encoder needs it)");
  tiny->callback([o] {
    features::writeTinyClipModels(o->dir, o->dim);
    segments::writeTinyEfficientSamModel(o->dir);
    if (!o->vocab.empty()) {
      if (!std::filesystem::exists(o->vocab)) throw InputError(o->vocab, "BPE merges file not found");
      std::filesystem::copy_file(o->vocab, std::filesystem::path(o->dir) / std::filesystem::path(o->vocab).filename(),
                                 std::filesystem::copy_options::overwrite_existing);
    }
    std::printf("wrote %s/clip_image.pt, clip_text.pt (dimension %d) and efficientsam.pt%s\n", o->dir.c_str(), o->dim,
                o->vocab.empty() ? "; copy bpe_simple_vocab_16e6.txt.gz there for the text encoder" : "");
  });
}

void registerEval(CLI::App& app, Settings& s) {
  auto o = std::make_shared<EvalOptions>();
  auto* cmd = app.add_subcommand("eval", "3-D semantic accuracy of a saved map against a dataset's ground truth");
  cmd->add_option("map", o->map, "map folder written by fa map")->required();
  cmd->add_option("--gt", o->gt, "dataset folder with ground truth (synthetic scene or replica-sem)")->required();
  cmd->add_option("--protocol", o->protocol, "findanything (FindAnything's released eval) or rayfronts")->capture_default_str();
  cmd->add_option("--prompt", o->prompt, "findanything protocol: the class prompt template")->capture_default_str();
  cmd->add_option("--json", o->json_file, "write the result (mAcc, fmIoU, mIoU, acc, protocol, per_class) to this file");
  addConfigOptions(cmd, o->cfg);
  cmd->callback([&s, o] { runEval(s, *o); });
}

}  // namespace fa::app
