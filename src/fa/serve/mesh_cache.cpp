#include "fa/serve/mesh_cache.hpp"

#include <chrono>

namespace fa::serve {

void MeshCache::onSnapshot(const std::shared_ptr<const pipeline::MapSnapshot>& s) {
  if (!s || !s->submaps) return;
  std::lock_guard lock(pending_mutex_);
  if (pending_snap_ && s->version == pending_last_version_) return;  // seen
  if (pending_snap_ && s->version == pending_last_version_ + 1 && !pending_full_) {
    for (const auto id : s->changes.added) pending_whole_.insert(id);
    for (const auto& [id, blocks] : s->changes.blocks) {
      auto& set = pending_blocks_[id];
      for (const auto& b : blocks) set.insert({b.x(), b.y(), b.z()});
    }
  } else if (pending_snap_ && s->version != pending_last_version_ + 1) {
    pending_full_ = true;  // a snapshot was missed: its changes are unknown
  }
  pending_last_version_ = s->version;
  pending_snap_ = s;
}

namespace {
bool sameMesh(const map::Mesh& a, const map::Mesh& b) {
  return a.vertices_K == b.vertices_K && a.triangles == b.triangles && a.colours == b.colours && a.segments == b.segments;
}
}  // namespace

void MeshCache::remesh(const submap::Submap& s, const std::vector<Eigen::Vector3i>& blocks) {
  auto meshes = map::extractBlockMeshes(s.map, blocks);
  for (std::size_t i = 0; i < blocks.size(); ++i) {
    const BlockKey key{s.id, blocks[i]};
    if (meshes[i].triangles.empty()) {
      if (parts_.erase(key)) removed_.emplace_back(revision_, key);
    } else if (const auto it = parts_.find(key); it == parts_.end()) {
      parts_.emplace(key, BlockMesh{revision_, std::move(meshes[i])});
    } else if (!sameMesh(it->second.mesh, meshes[i])) {
      it->second = BlockMesh{revision_, std::move(meshes[i])};
    }
  }
  last_remeshed_ += blocks.size();
}

std::shared_ptr<const pipeline::MapSnapshot> MeshCache::refresh() {
  std::shared_ptr<const pipeline::MapSnapshot> snap;
  bool full = false;
  std::map<std::size_t, std::set<std::array<int, 3>>> blocks;
  std::set<std::size_t> whole;
  {
    std::lock_guard lock(pending_mutex_);
    snap = pending_snap_;
    full = pending_full_;
    blocks.swap(pending_blocks_);
    whole.swap(pending_whole_);
    pending_full_ = false;
  }
  std::lock_guard lock(mutex_);
  if (!snap || (snap == snap_ && !full && blocks.empty() && whole.empty())) return snap_;
  const auto t0 = std::chrono::steady_clock::now();
  ++revision_;
  last_remeshed_ = 0;
  const auto& sm = *snap->submaps;
  auto allBlocks = [](const submap::Submap& s) {
    std::vector<Eigen::Vector3i> out;
    s.map.forEachBlock([&](const map::BlockView& b) { out.push_back(b.coord); });
    return out;
  };
  if (full) {
    for (const auto& [key, part] : parts_) removed_.emplace_back(revision_, key);
    parts_.clear();
    for (std::size_t i = 0; i < sm.size(); ++i) remesh(sm.submap(i), allBlocks(sm.submap(i)));
  } else {
    for (const auto id : whole)
      if (id < sm.size()) remesh(sm.submap(id), allBlocks(sm.submap(id)));
    for (const auto& [id, set] : blocks) {
      if (id >= sm.size() || whole.count(id)) continue;
      // A block's part reads its neighbours' voxels: theirs may have changed too.
      std::set<std::array<int, 3>> around;
      for (const auto& b : set)
        for (int dz = -1; dz <= 1; ++dz)
          for (int dy = -1; dy <= 1; ++dy)
            for (int dx = -1; dx <= 1; ++dx) around.insert({b[0] + dx, b[1] + dy, b[2] + dz});
      std::vector<Eigen::Vector3i> list;
      list.reserve(around.size());
      for (const auto& b : around) list.emplace_back(b[0], b[1], b[2]);
      remesh(sm.submap(id), list);
    }
  }
  // Removals are kept for clients catching up; past a bound the oldest go (such a client resyncs).
  if (removed_.size() > 200000) {
    removed_floor_ = removed_[removed_.size() / 2].first;
    removed_.erase(removed_.begin(), removed_.begin() + std::ptrdiff_t(removed_.size() / 2));
  }
  snap_ = snap;
  last_ms_ = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return snap_;
}

std::vector<SubmapMesh> MeshCache::submapMeshes() const {
  std::lock_guard lock(mutex_);
  std::vector<SubmapMesh> out;
  if (!snap_) return out;
  const auto& sm = *snap_->submaps;
  std::map<std::size_t, std::size_t> index;
  for (const auto& [key, part] : parts_) {
    auto [it, fresh] = index.emplace(key.submap, out.size());
    if (fresh) {
      out.emplace_back();
      out.back().submap = key.submap;
      out.back().T_WK = key.submap < sm.size() ? sm.submap(key.submap).T_WK : Transform::Identity();
    }
    auto& m = out[it->second].mesh;
    const int base = int(m.vertices_K.size());
    m.vertices_K.insert(m.vertices_K.end(), part.mesh.vertices_K.begin(), part.mesh.vertices_K.end());
    m.colours.insert(m.colours.end(), part.mesh.colours.begin(), part.mesh.colours.end());
    m.segments.insert(m.segments.end(), part.mesh.segments.begin(), part.mesh.segments.end());
    for (const auto& t : part.mesh.triangles) m.triangles.push_back(t + Eigen::Vector3i::Constant(base));
  }
  return out;
}

std::string MeshCache::encoded() {
  const auto snap = refresh();
  if (!snap) return {};
  {
    std::lock_guard lock(mutex_);
    if (encoded_revision_ == revision_ && encoded_version_ == snap->version) return encoded_;
  }
  const auto meshes = submapMeshes();
  std::vector<const SubmapMesh*> ptrs;
  for (const auto& m : meshes) ptrs.push_back(&m);
  std::string bytes = encodeMeshes(snap->version, ptrs);
  std::lock_guard lock(mutex_);
  encoded_revision_ = revision_;
  encoded_version_ = snap->version;
  encoded_ = bytes;
  return bytes;
}

std::string MeshCache::encodedSince(std::uint64_t revision) {
  if (background_) want();
  else if (!refresh()) return {};
  std::lock_guard lock(mutex_);
  if (!snap_) return {};
  std::vector<std::pair<BlockKey, const BlockMesh*>> changed;
  std::vector<BlockKey> removed;
  const bool full = revision == 0 || revision > revision_ || !changedSince(revision, changed, removed);
  // Every late joiner asks for the same whole mesh: encoded once per revision.
  if (full && full_revision_ == revision_ && full_version_ == snap_->version) return full_;
  if (full) changedSince(0, changed, removed), removed.clear();
  std::vector<std::pair<std::size_t, Transform>> poses;
  const auto& sm = *snap_->submaps;
  for (std::size_t i = 0; i < sm.size(); ++i) poses.emplace_back(i, sm.submap(i).T_WK);
  std::vector<std::pair<std::size_t, Eigen::Vector3i>> gone;
  for (const auto& k : removed) gone.emplace_back(k.submap, k.block);
  std::vector<std::tuple<std::size_t, Eigen::Vector3i, const map::Mesh*>> parts;
  parts.reserve(changed.size());
  for (const auto& [k, part] : changed) parts.emplace_back(k.submap, k.block, &part->mesh);
  std::string bytes = encodeBlockUpdate(snap_->version, revision_, full, poses, gone, parts);
  if (full) full_ = bytes, full_revision_ = revision_, full_version_ = snap_->version;
  return bytes;
}

bool MeshCache::changedSince(std::uint64_t revision, std::vector<std::pair<BlockKey, const BlockMesh*>>& changed,
                             std::vector<BlockKey>& removed) const {
  changed.clear(), removed.clear();
  const bool complete = revision >= removed_floor_;
  for (const auto& [key, part] : parts_)
    if (part.revision > revision || !complete) changed.emplace_back(key, &part);
  if (complete)
    for (const auto& [rev, key] : removed_)
      if (rev > revision && !parts_.count(key)) removed.push_back(key);
  return complete;
}

}  // namespace fa::serve
