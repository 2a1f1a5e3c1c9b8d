#pragma once
// The live map's mesh, block by block, for the operator service: the mapper hands every
// snapshot it publishes to onSnapshot() (cheap: its change list is merged, nothing is
// meshed); a reader calls refresh(), which re-meshes only the blocks that changed since the
// last refresh (and their neighbours: a block's part depends on them) from the newest
// snapshot. A snapshot the cache cannot follow (the first, a gap) re-meshes everything.
// Every block part carries the revision at which it last changed, so a client that has seen
// revision R needs only the parts newer than R and the removals since (changedSince).
#include <array>
#include <atomic>
#include <cstdint>
#include <string>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <vector>

#include "fa/map/mesher.hpp"
#include "fa/pipeline/map_snapshot.hpp"
#include "fa/serve/mesh_codec.hpp"

namespace fa::serve {

struct BlockKey {
  std::size_t submap = 0;
  Eigen::Vector3i block = Eigen::Vector3i::Zero();
  bool operator<(const BlockKey& o) const {
    if (submap != o.submap) return submap < o.submap;
    return std::lexicographical_compare(block.data(), block.data() + 3, o.block.data(), o.block.data() + 3);
  }
  bool operator==(const BlockKey& o) const { return submap == o.submap && block == o.block; }
};

struct BlockMesh {
  std::uint64_t revision = 0;  ///< the cache revision at which this part last changed
  map::Mesh mesh;              ///< in the submap's frame K
};

class MeshCache {
 public:
  /// Any thread (the mapper's, on publish): remembers the snapshot and merges what it changed.
  void onSnapshot(const std::shared_ptr<const pipeline::MapSnapshot>& s);
  /// Brings the parts up to the newest snapshot seen; returns it (nullptr before any).
  std::shared_ptr<const pipeline::MapSnapshot> refresh();

  /// After refresh(): every submap's parts merged into one mesh (in K), with the submap's pose.
  std::vector<SubmapMesh> submapMeshes() const;
  /// The encoded GET /api/mesh reply of the newest refresh (cached per revision).
  std::string encoded();
  /// The encoded GET /api/mesh/blocks/{revision} reply (mesh_codec.hpp, FABLKS01) after a
  /// refresh: every submap's pose, the blocks removed and the parts changed after `revision`;
  /// everything (flagged full) for revision 0, one this cache never had, or one too old.
  std::string encodedSince(std::uint64_t revision);
  /// Meshed elsewhere (a background thread calls refresh(); see want()): encodedSince
  /// answers from the parts as they are, without meshing on the caller's thread, and
  /// encodedSince returns "" before the first refresh.
  void setBackground(bool on) { background_ = on; }
  /// A reader asked for the mesh (background meshing: the meshing thread then refreshes even
  /// with no other subscriber). Returns and clears the request.
  void want() { wanted_ = true; }
  bool takeWanted() { return wanted_.exchange(false); }
  /// Parts changed after `revision` and keys removed after it (client catch-up); hold
  /// mutex() while using the parts. False when removals that old are no longer kept: then
  /// `changed` holds every part and the client must drop what it has first.
  bool changedSince(std::uint64_t revision, std::vector<std::pair<BlockKey, const BlockMesh*>>& changed,
                    std::vector<BlockKey>& removed) const;
  std::uint64_t revision() const { return revision_; }
  std::size_t parts() const { return parts_.size(); }
  /// Blocks re-meshed by the last refresh, and its time (ms).
  std::size_t lastRemeshed() const { return last_remeshed_; }
  double lastRefreshMs() const { return last_ms_; }
  /// The mutex refresh() holds while it changes the parts (readers of parts()/changedSince hold it).
  std::mutex& mutex() const { return mutex_; }

 private:
  void remesh(const submap::Submap& s, const std::vector<Eigen::Vector3i>& blocks);

  // Pending (onSnapshot -> refresh).
  std::mutex pending_mutex_;
  std::shared_ptr<const pipeline::MapSnapshot> pending_snap_;
  std::uint64_t pending_last_version_ = 0;  // version of the last snapshot merged
  bool pending_full_ = true;                // re-mesh everything (first snapshot, or a gap)
  std::map<std::size_t, std::set<std::array<int, 3>>> pending_blocks_;
  std::set<std::size_t> pending_whole_;     // submaps added: mesh all their blocks

  // The parts (refresh).
  mutable std::mutex mutex_;
  std::map<BlockKey, BlockMesh> parts_;
  std::vector<std::pair<std::uint64_t, BlockKey>> removed_;  // (revision, key)
  std::uint64_t removed_floor_ = 0;  // removals at or before this revision were dropped
  std::shared_ptr<const pipeline::MapSnapshot> snap_;
  std::uint64_t revision_ = 0;
  std::size_t last_remeshed_ = 0;
  double last_ms_ = 0;
  std::uint64_t encoded_revision_ = std::uint64_t(-1);
  std::string encoded_;
  std::uint64_t encoded_version_ = 0;
  std::atomic<bool> background_{false}, wanted_{false};
  std::string full_;  // encodedSince's whole mesh, at full_revision_
  std::uint64_t full_revision_ = std::uint64_t(-1), full_version_ = 0;
};

}  // namespace fa::serve
