#include "fa/serve/foxglove_bridge.hpp"

#include <unistd.h>

#include <chrono>
#include <cstring>
#include <functional>
#include <set>

#include <fmt/format.h>
#include <google/protobuf/descriptor.pb.h>

#include "foxglove/FrameTransforms.pb.h"
#include "foxglove/SceneUpdate.pb.h"

namespace fa::serve {

using json = nlohmann::json;

namespace {

constexpr std::uint32_t kMeshChannel = 1, kTfChannel = 2, kObjectsChannel = 3, kEventsChannel = 4, kQueryService = 1;

/// Base64 (RFC 4648) of the channels' schemas: the protocol wants the FileDescriptorSet as
/// base64 text; a few lines, no library in our set offers it outside Beast's detail namespace.
std::string base64(const std::string& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const std::uint32_t v = (std::uint8_t(in[i]) << 16) | (std::uint8_t(in[i + 1]) << 8) | std::uint8_t(in[i + 2]);
    out += k[v >> 18], out += k[(v >> 12) & 63], out += k[(v >> 6) & 63], out += k[v & 63];
  }
  if (i + 1 == in.size()) {
    const std::uint32_t v = std::uint8_t(in[i]) << 16;
    out += k[v >> 18], out += k[(v >> 12) & 63], out += "==";
  } else if (i + 2 == in.size()) {
    const std::uint32_t v = (std::uint8_t(in[i]) << 16) | (std::uint8_t(in[i + 1]) << 8);
    out += k[v >> 18], out += k[(v >> 12) & 63], out += k[(v >> 6) & 63], out += '=';
  }
  return out;
}

/// The message type's file and every file it imports, as the protocol's protobuf schema.
std::string schemaOf(const google::protobuf::Descriptor* d) {
  google::protobuf::FileDescriptorSet set;
  std::set<std::string> seen;
  std::function<void(const google::protobuf::FileDescriptor*)> add = [&](const google::protobuf::FileDescriptor* f) {
    if (!seen.insert(f->name()).second) return;
    for (int i = 0; i < f->dependency_count(); ++i) add(f->dependency(i));
    f->CopyTo(set.add_file());
  };
  add(d->file());
  return base64(set.SerializeAsString());
}

template <class T>
void putLE(std::string& out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out.append(b, sizeof(T));
}

/// Binary message data (opcode 0x01): subscription id, log time (ns), payload.
std::string messageData(std::uint32_t subscription, std::uint64_t t_ns, const std::string& payload) {
  std::string out;
  out.reserve(13 + payload.size());
  out.push_back(char(0x01));
  putLE(out, subscription);
  putLE(out, t_ns);
  out += payload;
  return out;
}

std::uint64_t nowNs() {
  return std::uint64_t(std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count());
}

void setTime(google::protobuf::Timestamp* t, std::uint64_t ns) {
  t->set_seconds(std::int64_t(ns / 1000000000ull));
  t->set_nanos(std::int32_t(ns % 1000000000ull));
}

void setPose(foxglove::Pose* p, const Transform& T) {
  const Eigen::Quaterniond q(T.linear());
  p->mutable_position()->set_x(T.translation().x()), p->mutable_position()->set_y(T.translation().y()),
      p->mutable_position()->set_z(T.translation().z());
  p->mutable_orientation()->set_x(q.x()), p->mutable_orientation()->set_y(q.y()), p->mutable_orientation()->set_z(q.z()),
      p->mutable_orientation()->set_w(q.w());
}

/// world -> child at time t_ns into a FrameTransforms message.
void addTransform(foxglove::FrameTransforms& ft, const std::string& child, const Transform& T, std::uint64_t t_ns) {
  auto* tr = ft.add_transforms();
  setTime(tr->mutable_timestamp(), t_ns);
  tr->set_parent_frame_id("world");
  tr->set_child_frame_id(child);
  const Eigen::Quaterniond q(T.linear());
  tr->mutable_translation()->set_x(T.translation().x()), tr->mutable_translation()->set_y(T.translation().y()),
      tr->mutable_translation()->set_z(T.translation().z());
  tr->mutable_rotation()->set_x(q.x()), tr->mutable_rotation()->set_y(q.y()), tr->mutable_rotation()->set_z(q.z()), tr->mutable_rotation()->set_w(q.w());
}

std::string entityId(const BlockKey& k) { return fmt::format("s{}/{}_{}_{}", k.submap, k.block.x(), k.block.y(), k.block.z()); }

void blockEntity(foxglove::SceneEntity* e, const BlockKey& k, const map::Mesh& m, std::uint64_t t_ns) {
  setTime(e->mutable_timestamp(), t_ns);
  e->set_frame_id(fmt::format("submap_{}", k.submap));
  e->set_id(entityId(k));
  e->set_frame_locked(true);
  auto* tri = e->add_triangles();
  tri->mutable_pose()->mutable_orientation()->set_w(1);
  tri->mutable_points()->Reserve(int(m.vertices_K.size()));
  tri->mutable_colors()->Reserve(int(m.vertices_K.size()));
  for (std::size_t i = 0; i < m.vertices_K.size(); ++i) {
    auto* p = tri->add_points();
    p->set_x(m.vertices_K[i].x()), p->set_y(m.vertices_K[i].y()), p->set_z(m.vertices_K[i].z());
    auto* c = tri->add_colors();
    const auto rgb = i < m.colours.size() ? m.colours[i] : std::array<std::uint8_t, 3>{200, 200, 200};
    c->set_r(rgb[0] / 255.0), c->set_g(rgb[1] / 255.0), c->set_b(rgb[2] / 255.0), c->set_a(1);
  }
  tri->mutable_indices()->Reserve(int(3 * m.triangles.size()));
  for (const auto& t : m.triangles) tri->add_indices(std::uint32_t(t[0])), tri->add_indices(std::uint32_t(t[1])), tri->add_indices(std::uint32_t(t[2]));
}

}  // namespace

struct FoxgloveBridge::Client {
  std::shared_ptr<WsConnection> conn;
  std::map<std::uint32_t, std::uint32_t> subscriptions;  // subscription id -> channel
  std::uint64_t mesh_revision = 0;   // the cache revision the client has every block of
  bool mesh_fresh = true;            // not yet sent its first snapshot (or told to drop all)
  std::uint64_t tf_version = 0, query_version = 0;
  std::uint64_t skipped = 0, skipped_reported = 0;
  std::optional<std::uint32_t> sub(std::uint32_t channel) const {
    for (const auto& [id, ch] : subscriptions)
      if (ch == channel) return id;
    return std::nullopt;
  }
};

FoxgloveBridge::FoxgloveBridge(const ServeConfig& cfg, MapService& service, SnapshotFn latest)
    : cfg_(cfg), service_(service), latest_(std::move(latest)) {}

FoxgloveBridge::~FoxgloveBridge() { stop(); }

WsHandler FoxgloveBridge::handler() {
  WsHandler h;
  h.path = "/";
  h.subprotocol = "foxglove.websocket.v1";
  h.open = [this](std::shared_ptr<WsConnection> c) { onOpen(std::move(c)); };
  h.message = [this](const std::shared_ptr<WsConnection>& c, const std::string& m, bool b) { onMessage(c, m, b); };
  h.closed = [this](const std::shared_ptr<WsConnection>& c) { onClose(c); };
  return h;
}

void FoxgloveBridge::onOpen(std::shared_ptr<WsConnection> c) {
  c->send(json{{"op", "serverInfo"}, {"name", "findanything"}, {"capabilities", {"services"}}, {"supportedEncodings", {"json"}},
               {"metadata", json::object()}, {"sessionId", fmt::format("{}", nowNs())}}
              .dump(),
          false);
  json channels = json::array();
  const std::string scene = schemaOf(foxglove::SceneUpdate::descriptor()), tf = schemaOf(foxglove::FrameTransforms::descriptor());
  auto channel = [&](std::uint32_t id, const char* topic, const char* name, const std::string& schema) {
    channels.push_back({{"id", id}, {"topic", topic}, {"encoding", "protobuf"}, {"schemaName", name}, {"schema", schema}, {"schemaEncoding", "protobuf"}});
  };
  channel(kMeshChannel, "/map/mesh", "foxglove.SceneUpdate", scene);
  channel(kTfChannel, "/tf", "foxglove.FrameTransforms", tf);
  channel(kObjectsChannel, "/query/objects", "foxglove.SceneUpdate", scene);
  const json event_schema = {{"type", "object"},
                             {"properties", {{"event", {{"type", "string"}}}, {"t_s", {{"type", "number"}}}, {"query", {{"type", "string"}}}}},
                             {"required", {"event", "t_s"}}};
  channels.push_back({{"id", kEventsChannel}, {"topic", "/mission/events"}, {"encoding", "json"}, {"schemaName", "findanything/MissionEvent"},
                      {"schema", event_schema.dump()}, {"schemaEncoding", "jsonschema"}});
  c->send(json{{"op", "advertise"}, {"channels", channels}}.dump(), false);
  const json req = {{"type", "object"}, {"properties", {{"text", {{"type", "string"}}}, {"top", {{"type", "integer"}}}}}, {"required", {"text"}}};
  c->send(json{{"op", "advertiseServices"},
               {"services",
                {{{"id", kQueryService},
                  {"name", "/query"},
                  {"type", "findanything/Query"},
                  {"requestSchema", req.dump()},
                  {"responseSchema", ""},
                  {"request", {{"encoding", "json"}, {"schemaName", "findanything/QueryRequest"}, {"schemaEncoding", "jsonschema"}, {"schema", req.dump()}}},
                  {"response", {{"encoding", "json"}, {"schemaName", "findanything/QueryReply"}, {"schemaEncoding", "jsonschema"}, {"schema", "{}"}}}}}}}
              .dump(),
          false);
  auto client = std::make_shared<Client>();
  client->conn = std::move(c);
  std::lock_guard lock(mutex_);
  clients_[client->conn->id()] = client;
}

void FoxgloveBridge::onClose(const std::shared_ptr<WsConnection>& c) {
  std::lock_guard lock(mutex_);
  clients_.erase(c->id());
}

void FoxgloveBridge::onMessage(const std::shared_ptr<WsConnection>& c, const std::string& msg, bool binary) {
  auto status = [&](int level, const std::string& m) { c->send(json{{"op", "status"}, {"level", level}, {"message", m}}.dump(), false); };
  if (binary) {
    // Service call request (0x02): service id, call id, encoding length, encoding, payload.
    if (msg.size() < 13 || std::uint8_t(msg[0]) != 0x02) return status(2, "unsupported binary message (client publishing is off)");
    std::uint32_t service = 0, call = 0, elen = 0;
    std::memcpy(&service, msg.data() + 1, 4), std::memcpy(&call, msg.data() + 5, 4), std::memcpy(&elen, msg.data() + 9, 4);
    if (13 + std::size_t(elen) > msg.size()) return status(2, "truncated service call");
    const std::string encoding = msg.substr(13, elen), payload = msg.substr(13 + elen);
    auto fail = [&](const std::string& why) {
      c->send(json{{"op", "serviceCallFailure"}, {"serviceId", service}, {"callId", call}, {"message", why}}.dump(), false);
    };
    if (service != kQueryService) return fail(fmt::format("no service {}", service));
    if (encoding != "json") return fail("encoding must be json");
    const Reply r = service_.handle({"POST", "/api/query", payload});
    if (r.status != 200) return fail(json::parse(r.body).value("error", r.body));
    std::string out;
    out.push_back(char(0x03));
    putLE(out, service), putLE(out, call), putLE(out, std::uint32_t(4));
    out += "json";
    out += r.body;
    c->send(std::move(out), true);
    return;
  }
  json j;
  try {
    j = json::parse(msg);
  } catch (const json::parse_error&) {
    return status(2, "malformed JSON");
  }
  const std::string op = j.value("op", "");
  std::lock_guard lock(mutex_);
  const auto it = clients_.find(c->id());
  if (it == clients_.end()) return;
  Client& cl = *it->second;
  if (op == "subscribe" && j.contains("subscriptions") && j["subscriptions"].is_array()) {
    for (const auto& s : j["subscriptions"]) {
      if (!s.contains("id") || !s.contains("channelId") || !s["id"].is_number_unsigned() || !s["channelId"].is_number_unsigned()) continue;
      const auto ch = s["channelId"].get<std::uint32_t>();
      if (ch < kMeshChannel || ch > kEventsChannel) {
        status(1, fmt::format("no channel {}", ch));
        continue;
      }
      cl.subscriptions[s["id"].get<std::uint32_t>()] = ch;
      if (ch == kMeshChannel) cl.mesh_fresh = true, cl.mesh_revision = 0;
      if (ch == kTfChannel) cl.tf_version = 0;
      if (ch == kObjectsChannel) cl.query_version = 0;
      if (ch == kEventsChannel)  // what happened before this subscriber came
        for (const auto& e : events_) cl.conn->send(messageData(s["id"].get<std::uint32_t>(), nowNs(), e.dump()), true);
    }
  } else if (op == "unsubscribe" && j.contains("subscriptionIds") && j["subscriptionIds"].is_array()) {
    for (const auto& id : j["subscriptionIds"])
      if (id.is_number_unsigned()) cl.subscriptions.erase(id.get<std::uint32_t>());
  } else {
    status(1, "unsupported op '" + op + "'");
  }
}

void FoxgloveBridge::onQuery(const json& reply) {
  std::lock_guard lock(mutex_);
  last_query_ = reply;
  ++query_version_;
}

void FoxgloveBridge::onEvent(const json& event) {
  // Events are few and small: sent at once, past the pump and its queue bound (a stalled
  // client's queue grows by a few hundred bytes per event, not by mesh updates).
  const std::string payload = event.dump();
  const std::uint64_t t = nowNs();
  std::lock_guard lock(mutex_);
  events_.push_back(event);
  if (events_.size() > 32) events_.erase(events_.begin());
  for (auto& [id, c] : clients_)
    if (const auto sub = c->sub(kEventsChannel)) {
      auto m = messageData(*sub, t, payload);
      bytes_sent_ += m.size();
      c->conn->send(std::move(m), true);
    }
}

void FoxgloveBridge::sendTo(Client& c) {
  // Called with mutex_ held and the cache refreshed.
  if (c.conn->queuedBytes() > cfg_.ws_queue_limit) {
    ++c.skipped, ++skipped_;
    return;
  }
  if (c.skipped != c.skipped_reported) {
    c.conn->send(json{{"op", "status"}, {"level", 1}, {"message", fmt::format("slow connection: {} updates coalesced", c.skipped)}, {"id", "dropped"}}.dump(), false);
    c.skipped_reported = c.skipped;
  }
  const auto snap = latest_();
  const std::uint64_t t = nowNs();
  auto& cache = service_.meshCache();
  if (const auto sub = c.sub(kMeshChannel); sub && snap) {
    std::lock_guard cl(cache.mutex());
    if (cache.revision() != c.mesh_revision || c.mesh_fresh) {
      std::vector<std::pair<BlockKey, const BlockMesh*>> changed;
      std::vector<BlockKey> removed;
      const bool complete = cache.changedSince(c.mesh_fresh ? 0 : c.mesh_revision, changed, removed);
      foxglove::SceneUpdate u;
      if (!complete && !c.mesh_fresh) {  // too far behind: drop everything, then send all
        auto* d = u.add_deletions();
        setTime(d->mutable_timestamp(), t);
        d->set_type(foxglove::SceneEntityDeletion::ALL);
      }
      for (const auto& k : removed) {
        auto* d = u.add_deletions();
        setTime(d->mutable_timestamp(), t);
        d->set_type(foxglove::SceneEntityDeletion::MATCHING_ID);
        d->set_id(entityId(k));
      }
      for (const auto& k : removed) entities_.erase(k);
      // The deletions as a SceneUpdate, then the entities appended as encoded field 2
      // (repeated fields of a protobuf message concatenate).
      std::string payload = u.SerializeAsString();
      auto flush = [&] {
        if (payload.empty()) return;
        mesh_bytes_ += payload.size();
        auto m = messageData(*sub, t, payload);
        bytes_sent_ += m.size();
        c.conn->send(std::move(m), true);
        payload.clear();
      };
      for (const auto& [k, part] : changed) {
        auto& e = entities_[k];
        if (e.second.empty() || e.first != part->revision) {
          foxglove::SceneEntity entity;
          blockEntity(&entity, k, part->mesh, t);
          e = {part->revision, entity.SerializeAsString()};
        }
        payload.push_back(char(0x12));  // field 2, length-delimited
        for (std::size_t n = e.second.size(); ; n >>= 7) {
          if (n < 0x80) { payload.push_back(char(n)); break; }
          payload.push_back(char((n & 0x7F) | 0x80));
        }
        payload += e.second;
        // Chunks of at most ~4 MB so one large message never starves the others.
        if (payload.size() > (4u << 20)) flush();
      }
      flush();
      c.mesh_revision = cache.revision();
      c.mesh_fresh = false;
    }
  }
  if (const auto sub = c.sub(kTfChannel); sub && snap && snap->version != c.tf_version) {
    foxglove::FrameTransforms ft;
    for (std::size_t i = 0; i < snap->submaps->size(); ++i) addTransform(ft, fmt::format("submap_{}", i), snap->submaps->submap(i).T_WK, t);
    if (snap->T_WC) addTransform(ft, "camera", *snap->T_WC, t);
    auto m = messageData(*sub, t, ft.SerializeAsString());
    bytes_sent_ += m.size();
    c.conn->send(std::move(m), true);
    c.tf_version = snap->version;
  }
  if (const auto sub = c.sub(kObjectsChannel); sub && query_version_ != c.query_version && !last_query_.is_null()) {
    foxglove::SceneUpdate u;
    auto* d = u.add_deletions();  // the previous query's objects go
    setTime(d->mutable_timestamp(), t);
    d->set_type(foxglove::SceneEntityDeletion::ALL);
    int k = 0;
    for (const auto& h : last_query_.value("top", json::array())) {
      if (!h.contains("bbox_min")) continue;
      auto* e = u.add_entities();
      setTime(e->mutable_timestamp(), t);
      e->set_frame_id("world");
      e->set_id(fmt::format("hit/{}", k));
      const Vec3 lo(h["bbox_min"][0], h["bbox_min"][1], h["bbox_min"][2]), hi(h["bbox_max"][0], h["bbox_max"][1], h["bbox_max"][2]);
      auto* cube = e->add_cubes();
      setPose(cube->mutable_pose(), makeTransform(Mat3::Identity(), 0.5 * (lo + hi)));
      cube->mutable_size()->set_x(hi.x() - lo.x()), cube->mutable_size()->set_y(hi.y() - lo.y()), cube->mutable_size()->set_z(hi.z() - lo.z());
      cube->mutable_color()->set_r(1), cube->mutable_color()->set_g(k == 0 ? 0.2 : 0.6), cube->mutable_color()->set_b(0.1), cube->mutable_color()->set_a(0.35);
      auto* text = e->add_texts();
      setPose(text->mutable_pose(), makeTransform(Mat3::Identity(), Vec3(0.5 * (lo.x() + hi.x()), 0.5 * (lo.y() + hi.y()), hi.z() + 0.15)));
      text->set_billboard(true);
      text->set_font_size(14);
      text->set_scale_invariant(true);
      text->mutable_color()->set_r(1), text->mutable_color()->set_g(1), text->mutable_color()->set_b(1), text->mutable_color()->set_a(1);
      text->set_text(fmt::format("{} {:.3f}", last_query_.value("text", ""), h.value("score", 0.0)));
      ++k;
    }
    auto m = messageData(*sub, t, u.SerializeAsString());
    bytes_sent_ += m.size();
    c.conn->send(std::move(m), true);
    c.query_version = query_version_;
  }
}

void FoxgloveBridge::pump() {
  niceThisThread(cfg_.stream_nice);  // below the mapper (serve.stream_nice)
  while (running_) {
    const auto t0 = std::chrono::steady_clock::now();
    bool any = false;
    {
      std::lock_guard lock(mutex_);
      for (const auto& [id, c] : clients_) any |= !c->subscriptions.empty();
    }
    // Meshing happens here, below the mapper's priority, for the protocol's subscribers and
    // (MeshCache::setBackground) for the viewers' HTTP block requests.
    const bool wanted = service_.meshCache().takeWanted();
    if (any || wanted) {
      if (const auto snap = latest_()) service_.meshCache().onSnapshot(snap);
      service_.meshCache().refresh();
    }
    if (any) {
      std::lock_guard lock(mutex_);
      for (auto& [id, c] : clients_) sendTo(*c);
    }
    std::this_thread::sleep_until(t0 + std::chrono::microseconds(std::int64_t(cfg_.ws_period_s * 1e6)));
  }
}

void FoxgloveBridge::start() {
  if (running_.exchange(true)) return;
  service_.meshCache().setBackground(true);
  thread_ = std::thread([this] { pump(); });
}

void FoxgloveBridge::stop() {
  if (!running_.exchange(false)) return;
  if (thread_.joinable()) thread_.join();
  service_.meshCache().setBackground(false);
}

json FoxgloveBridge::stats() const {
  std::lock_guard lock(mutex_);
  json clients = json::array();
  for (const auto& [id, c] : clients_)
    clients.push_back({{"id", id}, {"subscriptions", c->subscriptions.size()}, {"queued_bytes", c->conn->queuedBytes()}, {"skipped", c->skipped}});
  return {{"clients", clients}, {"bytes_sent", bytes_sent_.load()}, {"mesh_bytes", mesh_bytes_.load()}, {"skipped", skipped_.load()}};
}

}  // namespace fa::serve
