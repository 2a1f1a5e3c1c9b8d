#pragma once
// Tunables of the submap manager (system.md step 2), with default and unit. The defaults are
// the reference's indoor values (reference-notes.md, "Submaps and SLAM (OKVIS2-X)"):
// overlap 0.2, 10 keyframes, 20 frames, every 8th pixel sampled for the overlap.

namespace fa::submap {

struct SubmapConfig {
  /// false = monolithic: the first submap receives every frame (the reference's ablation,
  /// keyframe threshold 100000 and ratio 0). The same code path runs with the new-submap
  /// rule switched off.
  bool enabled = true;
  /// A new submap may start when the fraction of the frame's sampled measurements that land
  /// in observed space of the active submap drops below this, in [0, 1].
  double overlap_ratio = 0.2;
  /// A new submap may start when more than this many keyframes (besides the anchor) have
  /// been seen while the active submap was active.
  int max_keyframes = 10;
  /// A new submap starts only once the active one has integrated more than this many frames
  /// (the reference compares with >).
  int min_frames = 20;
  /// The overlap samples every overlap_stride-th pixel along both image axes.
  int overlap_stride = 8;

  template <class V>
  void visit(V&& v) {
    v("enabled", enabled, "", "split the map into submaps (false = monolithic: one submap receives every frame)");
    v("overlap_ratio", overlap_ratio, "", "new submap when the frame's overlap with the active submap is below this");
    v("max_keyframes", max_keyframes, "keyframes", "new submap when more keyframes than this were seen while active");
    v("min_frames", min_frames, "frames", "no new submap until the active one has integrated more frames than this");
    v("overlap_stride", overlap_stride, "px", "overlap samples every n-th pixel along both axes");
  }
  /// Throws std::invalid_argument naming the field (submap.*) for a value out of range.
  void validate() const;
};

}  // namespace fa::submap
