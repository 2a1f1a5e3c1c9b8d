#pragma once
// The operator service's API, apart from any network code: a request (method, path, query
// string, body) in, a reply (status, content type, body) out, every error a 4xx with a JSON
// body {"error": ...}. The HTTP server (http_server.hpp) and the tests call handle() alike.
//
// The map is read from snapshots (pipeline/map_snapshot.hpp): the live mapper's latest, or a
// saved map folder wrapped in one. A snapshot is immutable, so any number of requests read it
// at once while the mapper goes on; nothing a request does changes the map.
//
//   POST /api/query {"text": "...", "top": 5}  ranking, NMS and fields of fa query --json,
//        plus "activation" (per submap: segment ids and cosines, to colour the mesh),
//        "match" (false when the best cosine is under serve.no_match_below: "top" is then
//        empty) and the time split (encode_ms: the text encoder; rank_ms: similarity, ranking
//        and NMS).
//   GET  /api/segments/{id}   the segment in every submap that holds it (W).
//   GET  /api/status          frames, submaps, segments, memory, snapshot version, pose.
//   GET  /api/mesh            binary, per submap (its pose and its mesh in K): mesh_codec.hpp.
//   POST /api/mission/query {"text": "..."}  explore under this query from now on (202);
//   POST /api/mission/stop    hover where it is (202);
//   POST /api/mission/return  fly back to the launch point along known free space (202).
//        The mission's commands answer 404 when no mission is running (fa explore --serve),
//        the query text is checked as for /api/query; the mission's events (found, ...) go
//        to the Foxglove channel /mission/events and GET /api/status.
#include <chrono>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/features/encoder.hpp"
#include "fa/pipeline/map_snapshot.hpp"
#include "fa/query/query.hpp"
#include "fa/serve/mesh_cache.hpp"
#include "fa/serve/serve_config.hpp"

namespace fa::serve {

struct Request {
  std::string method;  ///< GET, POST, ...
  std::string path;    ///< without the query string, percent-decoded
  std::string body;
};

struct Reply {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  static Reply json(int status, const nlohmann::json& j) { return {status, "application/json", j.dump()}; }
  static Reply error(int status, const std::string& message) { return json(status, {{"error", message}}); }
};

/// A running mission's commands (pipeline::MissionControl behind them), called from request
/// threads; each only queues the command.
struct MissionCommands {
  std::function<void(std::string text)> query;
  std::function<void()> stop, return_home;
};

/// Where the map comes from: the newest snapshot (nullptr while there is none).
using SnapshotFn = std::function<std::shared_ptr<const pipeline::MapSnapshot>()>;

/// A saved map as a snapshot (version 1, no change list).
std::shared_ptr<const pipeline::MapSnapshot> snapshotOf(submap::SubmapManager submaps, const Vec3& up_W = Vec3::UnitZ());

/// True for well-formed UTF-8 (no overlongs, no surrogates, nothing past U+10FFFF).
bool validUtf8(const std::string& s);

class MapService {
 public:
  /// `text` embeds queries (calls are serialised: one encoder, any thread); `templates` are
  /// the prompt templates (fa query's imagenet set by default). `mesh`: the block meshes the
  /// mapper feeds with every snapshot (live); without one, the service keeps its own, fed
  /// with latest() at each mesh request (a gap re-meshes everything).
  MapService(ServeConfig cfg, SnapshotFn latest, std::unique_ptr<features::TextEncoder> text,
             std::vector<std::string> templates, query::QueryConfig query = {}, std::shared_ptr<MeshCache> mesh = {});
  MeshCache& meshCache() const { return *mesh_; }

  /// Any thread, any number at once.
  Reply handle(const Request& r) const;

  /// What GET /api/status adds (the mission's query and goal when exploring); any thread.
  void setStatusExtra(std::function<nlohmann::json()> f) { status_extra_ = std::move(f); }
  /// What GET /api/status shows as "ws": the WebSocket side's counters (FoxgloveBridge::stats).
  void setStreamStats(std::function<nlohmann::json()> f) { stream_stats_ = std::move(f); }
  /// The running mission's commands (fa explore --serve); set before serving.
  void setMission(MissionCommands m) { mission_ = std::move(m); }
  /// Told every answered query (the Foxglove bridge draws its objects); set before serving.
  void setQueryListener(std::function<void(const nlohmann::json&)> f) { query_listener_ = std::move(f); }

  /// The query's reply as JSON (what POST /api/query answers with status 200); throws
  /// std::invalid_argument with the message of a 400.
  nlohmann::json query(const std::string& text, int top) const;

  const ServeConfig& config() const { return cfg_; }

 private:
  Reply postQuery(const std::string& body) const;
  Reply getSegment(const std::string& id) const;
  Reply getStatus() const;
  Reply getMesh() const;
  Reply getMeshBlocks(const std::string& revision) const;
  Reply postMission(const std::string& action, const std::string& body) const;
  /// The text of a query: throws std::invalid_argument with the message of a 400.
  void checkText(const std::string& text) const;

  ServeConfig cfg_;
  SnapshotFn latest_;
  std::unique_ptr<features::TextEncoder> text_;
  std::vector<std::string> templates_;
  query::QueryConfig qcfg_;
  mutable std::mutex text_mutex_;
  std::shared_ptr<MeshCache> mesh_;
  std::function<nlohmann::json()> status_extra_, stream_stats_;
  std::function<void(const nlohmann::json&)> query_listener_;
  MissionCommands mission_;
  std::chrono::steady_clock::time_point started_ = std::chrono::steady_clock::now();
};

}  // namespace fa::serve
