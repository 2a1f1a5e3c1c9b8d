#include "fa/serve/map_service.hpp"

#include <algorithm>
#include <charconv>
#include <chrono>
#include <map>
#include <optional>
#include <stdexcept>

#include <fmt/format.h>

#include "fa/core/progress.hpp"
#include "fa/eval/semantic_eval.hpp"
#include "fa/serve/mesh_codec.hpp"

namespace fa::serve {

using json = nlohmann::json;

void ServeConfig::validate() const {
  auto bad = [](const char* f, const std::string& why) { throw std::invalid_argument(fmt::format("serve.{}: {}", f, why)); };
  const auto colon = listen.rfind(':');
  if (colon == std::string::npos || colon == 0) bad("listen", "expected ADDR:PORT, e.g. 127.0.0.1:8080, got '" + listen + "'");
  int port = -1;
  const auto* b = listen.data() + colon + 1;
  const auto [p, ec] = std::from_chars(b, listen.data() + listen.size(), port);
  if (ec != std::errc() || p != listen.data() + listen.size() || port < 0 || port > 65535) bad("listen", "port must be 0-65535 in '" + listen + "'");
  if (body_limit < 64) bad("body_limit", "must be at least 64 bytes");
  if (ws_message_limit < 64) bad("ws_message_limit", "must be at least 64 bytes");
  if (!(timeout_s > 0)) bad("timeout_s", "must be positive");
  if (threads < 1 || threads > 64) bad("threads", "must be 1-64");
  if (stream_nice < 0 || stream_nice > 19) bad("stream_nice", "must be 0-19");
  if (io_nice < 0 || io_nice > 19) bad("io_nice", "must be 0-19");
  if (tls_cert.empty() != tls_key.empty()) bad(tls_cert.empty() ? "tls_cert" : "tls_key", "TLS needs both serve.tls_cert and serve.tls_key");
  if (text_max_bytes < 1) bad("text_max_bytes", "must be positive");
  if (top_max < 1) bad("top_max", "must be positive");
  if (!token.empty() && token.size() < 8) bad("token", "must be at least 8 characters");
}

std::shared_ptr<const pipeline::MapSnapshot> snapshotOf(submap::SubmapManager submaps, const Vec3& up_W) {
  auto s = std::make_shared<pipeline::MapSnapshot>();
  s->version = 1;
  s->up_W = up_W;
  s->frames = 0;
  for (std::size_t i = 0; i < submaps.size(); ++i) s->frames += submaps.submap(i).frames;
  s->submaps = std::make_shared<const submap::SubmapManager>(std::move(submaps));
  return s;
}

bool validUtf8(const std::string& s) {
  const auto* p = reinterpret_cast<const unsigned char*>(s.data());
  const std::size_t n = s.size();
  for (std::size_t i = 0; i < n;) {
    const unsigned c = p[i];
    std::size_t len = 0;
    std::uint32_t cp = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xE0) == 0xC0) {
      len = 2, cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3, cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4, cp = c & 0x07;
    } else {
      return false;
    }
    if (i + len > n) return false;
    for (std::size_t k = 1; k < len; ++k) {
      if ((p[i + k] & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (p[i + k] & 0x3F);
    }
    static constexpr std::uint32_t kMin[5] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMin[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return false;
    i += len;
  }
  return true;
}

MapService::MapService(ServeConfig cfg, SnapshotFn latest, std::unique_ptr<features::TextEncoder> text,
                       std::vector<std::string> templates, query::QueryConfig query, std::shared_ptr<MeshCache> mesh)
    : cfg_(std::move(cfg)), latest_(std::move(latest)), text_(std::move(text)),
      templates_(templates.empty() ? eval::imagenetTemplates() : std::move(templates)), qcfg_(query),
      mesh_(mesh ? std::move(mesh) : std::make_shared<MeshCache>()) {
  cfg_.validate();
  qcfg_.validate();
}

Reply MapService::handle(const Request& r) const {
  try {
    if (r.path == "/api/query") {
      if (r.method != "POST") return Reply::error(405, "use POST with {\"text\": ..., \"top\": ...}");
      return postQuery(r.body);
    }
    if (r.path == "/api/status") {
      if (r.method != "GET") return Reply::error(405, "use GET");
      return getStatus();
    }
    if (r.path == "/api/mesh") {
      if (r.method != "GET") return Reply::error(405, "use GET");
      return getMesh();
    }
    static const std::string blocks = "/api/mesh/blocks/";
    if (r.path.rfind(blocks, 0) == 0) {
      if (r.method != "GET") return Reply::error(405, "use GET");
      return getMeshBlocks(r.path.substr(blocks.size()));
    }
    static const std::string mission = "/api/mission/";
    if (r.path.rfind(mission, 0) == 0) {
      const std::string action = r.path.substr(mission.size());
      if (action != "query" && action != "stop" && action != "return") return Reply::error(404, "no such endpoint: " + r.path);
      if (r.method != "POST") return Reply::error(405, "use POST");
      return postMission(action, r.body);
    }
    static const std::string seg = "/api/segments/";
    if (r.path.rfind(seg, 0) == 0) {
      if (r.method != "GET") return Reply::error(405, "use GET");
      return getSegment(r.path.substr(seg.size()));
    }
    return Reply::error(404, "no such endpoint: " + r.path);
  } catch (const std::bad_alloc&) {
    return Reply::error(503, "out of memory");
  } catch (const std::exception& e) {
    return Reply::error(500, std::string("internal error: ") + e.what());
  }
}

void MapService::checkText(const std::string& text) const {
  if (text.empty()) throw std::invalid_argument("\"text\" is empty");
  if (text.size() > cfg_.text_max_bytes) throw std::invalid_argument(fmt::format("\"text\" is {} bytes, at most {}", text.size(), cfg_.text_max_bytes));
  if (!validUtf8(text)) throw std::invalid_argument("\"text\" is not valid UTF-8");
  if (std::all_of(text.begin(), text.end(), [](char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r'; }))
    throw std::invalid_argument("\"text\" is blank");
}

json MapService::query(const std::string& text, int top) const {
  checkText(text);
  if (top < 1 || top > cfg_.top_max) throw std::invalid_argument(fmt::format("\"top\" must be 1-{}, got {}", cfg_.top_max, top));
  const auto snap = latest_();
  if (!snap || !snap->submaps) throw std::runtime_error("no map yet");
  const auto& sm = *snap->submaps;
  if (sm.featureDim() == 0) throw std::invalid_argument("this map has no features (built with --encoder none): nothing to query");
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  std::vector<float> q;
  {
    std::lock_guard lock(text_mutex_);
    q = query::embedQuery(*text_, text, templates_);
  }
  const auto t1 = Clock::now();
  const auto act = query::activations(sm, q);
  const auto hits = query::searchSubmaps(sm, act, std::size_t(top), qcfg_);
  const auto t2 = Clock::now();
  json j;
  j["text"] = text;
  j["version"] = snap->version;
  j["submaps"] = sm.size();
  const float best = hits.empty() ? -1.f : hits.front().hit.score;
  j["best_score"] = hits.empty() ? json(nullptr) : json(best);
  j["match"] = !hits.empty() && best >= cfg_.no_match_below;
  j["no_match_below"] = cfg_.no_match_below;
  j["top"] = json::array();
  if (j["match"].get<bool>())
    for (const auto& h : hits) j["top"].push_back(query::hitJson(h, sm));
  // Per submap: the segments' ids and cosines (the viewer colours vertices by segment id).
  json a = json::array();
  for (std::size_t i = 0; i < sm.size(); ++i) {
    const auto& rows = sm.submap(i).segments.segments();
    std::vector<std::uint32_t> ids;
    std::vector<double> sc;
    ids.reserve(rows.size()), sc.reserve(rows.size());
    for (std::size_t r = 0; r < rows.size(); ++r)
      if (act[i][r] > -1) ids.push_back(rows[r].id), sc.push_back(std::round(double(act[i][r]) * 1e4) / 1e4);
    a.push_back({{"submap", i}, {"segments", ids}, {"scores", sc}});
  }
  j["activation"] = std::move(a);
  j["encode_ms"] = std::chrono::duration<double, std::milli>(t1 - t0).count();
  j["rank_ms"] = std::chrono::duration<double, std::milli>(t2 - t1).count();
  return j;
}

namespace {

/// A request body as JSON, or the 400 that refuses it (`expected` names what should be there).
std::optional<Reply> parseBody(const std::string& body, const char* expected, json& out) {
  if (body.empty()) return Reply::error(400, std::string("empty body: expected ") + expected);
  if (!validUtf8(body)) return Reply::error(400, "the request body is not valid UTF-8");
  try {
    out = json::parse(body);
  } catch (const json::parse_error& e) {
    return Reply::error(400, std::string("malformed JSON: ") + e.what());
  }
  return std::nullopt;
}

}  // namespace

Reply MapService::postQuery(const std::string& body) const {
  json req;
  if (auto bad = parseBody(body, "{\"text\": ..., \"top\": ...}", req)) return *bad;
  if (!req.is_object()) return Reply::error(400, "expected a JSON object {\"text\": ..., \"top\": ...}");
  if (!req.contains("text") || !req["text"].is_string()) return Reply::error(400, "\"text\" (a string) is required");
  int top = 5;
  if (req.contains("top")) {
    if (!req["top"].is_number_integer()) return Reply::error(400, "\"top\" must be an integer");
    const auto t = req["top"].get<std::int64_t>();
    if (t < 1 || t > cfg_.top_max) return Reply::error(400, fmt::format("\"top\" must be 1-{}, got {}", cfg_.top_max, t));
    top = int(t);
  }
  try {
    const json j = query(req["text"].get<std::string>(), top);
    if (query_listener_) query_listener_(j);
    return Reply::json(200, j);
  } catch (const std::invalid_argument& e) {
    return Reply::error(400, e.what());
  } catch (const std::runtime_error& e) {
    return Reply::error(503, e.what());
  }
}

Reply MapService::postMission(const std::string& action, const std::string& body) const {
  if (!mission_.query) return Reply::error(404, "no mission is running (the mission's commands need fa explore --serve)");
  if (action == "stop" || action == "return") {
    (action == "stop" ? mission_.stop : mission_.return_home)();
    return Reply::json(202, {{"accepted", action}});
  }
  json req;
  if (auto bad = parseBody(body, "{\"text\": ...}", req)) return *bad;
  if (!req.is_object() || !req.contains("text") || !req["text"].is_string()) return Reply::error(400, "expected {\"text\": \"...\"}");
  const std::string text = req["text"].get<std::string>();
  try {
    checkText(text);
  } catch (const std::invalid_argument& e) {
    return Reply::error(400, e.what());
  }
  mission_.query(text);
  return Reply::json(202, {{"accepted", "query"}, {"text", text}});
}

Reply MapService::getSegment(const std::string& id_text) const {
  std::uint32_t id = 0;
  const auto [p, ec] = std::from_chars(id_text.data(), id_text.data() + id_text.size(), id);
  if (id_text.empty() || ec != std::errc() || p != id_text.data() + id_text.size() || id == 0)
    return Reply::error(400, "segment id must be a positive integer, got '" + id_text + "'");
  const auto snap = latest_();
  if (!snap || !snap->submaps) return Reply::error(503, "no map yet");
  const auto& sm = *snap->submaps;
  json parts = json::array();
  for (std::size_t i = 0; i < sm.size(); ++i) {
    const auto& s = sm.submap(i);
    const int r = s.segments.row(id);
    if (r < 0) continue;
    const auto& info = s.segments.segments()[std::size_t(r)];
    const Vec3 c = s.T_WK * info.centroid_K;
    json part = {{"submap", i}, {"keyframe_id", s.keyframe_id}, {"voxels", info.voxels}, {"pixels", info.pixels},
                 {"centroid", {c.x(), c.y(), c.z()}}, {"first_frame", info.first_frame}, {"last_frame", info.last_frame}};
    if (!info.box_K.isEmpty()) {
      Eigen::AlignedBox3d b;
      for (int k = 0; k < 8; ++k) b.extend(s.T_WK * info.box_K.corner(Eigen::AlignedBox3d::CornerType(k)));
      part["bbox_min"] = {b.min().x(), b.min().y(), b.min().z()};
      part["bbox_max"] = {b.max().x(), b.max().y(), b.max().z()};
    }
    parts.push_back(std::move(part));
  }
  if (parts.empty()) return Reply::error(404, fmt::format("no segment {} in the map", id));
  return Reply::json(200, {{"segment", id}, {"version", snap->version}, {"parts", parts}});
}

Reply MapService::getStatus() const {
  const auto snap = latest_();
  json j;
  j["uptime_s"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
  j["rss_bytes"] = currentRssBytes();
  j["peak_rss_bytes"] = peakRssBytes();
  if (snap && snap->submaps) {
    const auto& sm = *snap->submaps;
    j["version"] = snap->version;
    j["frames"] = snap->frames;
    j["frames_late"] = snap->frames_late;
    j["timestamp"] = snap->timestamp;
    j["submaps"] = sm.size();
    j["segments"] = sm.segmentCount();
    j["map_bytes"] = sm.mapBytes();
    j["up_W"] = {snap->up_W.x(), snap->up_W.y(), snap->up_W.z()};
    if (snap->T_WC) {
      const auto& T = *snap->T_WC;
      const Eigen::Quaterniond q(T.linear());
      j["T_WC"] = {{"p", {T.translation().x(), T.translation().y(), T.translation().z()}}, {"q_xyzw", {q.x(), q.y(), q.z(), q.w()}}};
    }
  } else {
    j["version"] = 0;
  }
  if (status_extra_) j["mission"] = status_extra_();
  if (stream_stats_) j["ws"] = stream_stats_();
  return Reply::json(200, j);
}

Reply MapService::getMesh() const {
  const auto snap = latest_();
  if (!snap || !snap->submaps) return Reply::error(503, "no map yet");
  mesh_->onSnapshot(snap);  // a no-op for a snapshot the mapper already handed over
  return {200, "application/octet-stream", mesh_->encoded()};
}

Reply MapService::getMeshBlocks(const std::string& revision) const {
  std::uint64_t rev = 0;
  const auto [end, ec] = std::from_chars(revision.data(), revision.data() + revision.size(), rev);
  if (revision.empty() || ec != std::errc() || end != revision.data() + revision.size())
    return Reply::error(400, "the revision must be a number, got '" + revision + "'");
  const auto snap = latest_();
  if (!snap || !snap->submaps) return Reply::error(503, "no map yet");
  mesh_->onSnapshot(snap);
  std::string bytes = mesh_->encodedSince(rev);
  if (bytes.empty()) return Reply::error(503, "the mesh is not ready yet");
  return {200, "application/octet-stream", std::move(bytes)};
}

}  // namespace fa::serve
