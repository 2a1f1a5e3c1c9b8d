#pragma once
// The Foxglove WebSocket protocol (foxglove.websocket.v1) on the operator service's port, so
// an operator's existing viewer (Lichtblick, Foxglove) shows the map with no plugin:
//
//   /map/mesh       foxglove.SceneUpdate (protobuf): one entity per map block (never per
//                   submap), in the frame submap_<i>; a subscriber first gets every block,
//                   then only the blocks that changed and deletions of the ones that vanished.
//   /tf             foxglove.FrameTransforms: world -> submap_<i> (the anchors T_WK) and
//                   world -> camera (the newest T_WC).
//   /query/objects  foxglove.SceneUpdate: a box and a label per hit of the latest query.
//   /mission/events JSON (findanything/MissionEvent): every event of a running mission
//                   (found, query, stop, return, home, lost, relaunch...) sent to each
//                   subscriber the moment it happens; a new subscriber first gets the last 32.
//   service /query  findanything/Query, JSON {"text", "top"} -> the POST /api/query reply.
//
// Backpressure: a client's send queue is bounded (serve.ws_queue_limit bytes). Every period
// the pump sends each client what changed since what it was last sent: the latest state per
// key (block, transforms, objects), never a backlog; a client whose queue is over the bound is
// skipped (its skipped updates are counted and sent to it as a status message), so a stalled
// client holds neither memory nor the others nor the mapper. A block's entity is encoded once
// per change for all clients (stamped with the time it was first sent), and the pump thread
// runs serve.stream_nice below the mapper's priority.
#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "fa/serve/http_server.hpp"
#include "fa/serve/map_service.hpp"
#include "fa/serve/mesh_cache.hpp"

namespace fa::serve {

class FoxgloveBridge {
 public:
  FoxgloveBridge(const ServeConfig& cfg, MapService& service, SnapshotFn latest);
  ~FoxgloveBridge();
  /// The WebSocket side for HttpServer (path "/", subprotocol foxglove.websocket.v1).
  WsHandler handler();
  /// The pump thread (sends at serve.ws_period_s).
  void start();
  void stop();
  /// Clients, bytes sent, updates skipped for slow clients.
  nlohmann::json stats() const;
  /// A query was answered (POST /api/query or the service): its hits go to /query/objects.
  void onQuery(const nlohmann::json& reply);
  /// A mission event: to every subscriber of /mission/events now (any thread).
  void onEvent(const nlohmann::json& event);

 private:
  struct Client;
  void onOpen(std::shared_ptr<WsConnection> c);
  void onMessage(const std::shared_ptr<WsConnection>& c, const std::string& msg, bool binary);
  void onClose(const std::shared_ptr<WsConnection>& c);
  void pump();
  void sendTo(Client& c);

  ServeConfig cfg_;
  MapService& service_;
  SnapshotFn latest_;
  mutable std::mutex mutex_;
  std::map<std::uint64_t, std::shared_ptr<Client>> clients_;
  nlohmann::json last_query_;
  std::vector<nlohmann::json> events_;  // the last 32, for new subscribers
  // Each block's SceneEntity serialised once per change and shared by every client (and
  // every late joiner's snapshot): (the part's revision, its bytes). Under mutex_.
  std::map<BlockKey, std::pair<std::uint64_t, std::string>> entities_;
  std::uint64_t query_version_ = 0;
  std::atomic<bool> running_{false};
  std::thread thread_;
  std::atomic<std::uint64_t> bytes_sent_{0}, mesh_bytes_{0}, skipped_{0};
};

}  // namespace fa::serve
