#pragma once
// Ground-truth labelled points for the 3-D semantic evaluation (eval-protocol.md, "Ground
// truth"): the labelled surface points our simulator writes, and for Replica the instance
// images back-projected with depth and poses and voxelised by majority vote. Also the
// majority voxelisation of any labelled point set (the rayfronts protocol scores GT voxels
// at the map resolution).
//
// Voxel convention (the map's): voxel (i, j, k) = floor(point / voxel_size) covers
// [i, i + 1) * voxel_size along each axis; its centre is (i + 0.5) * voxel_size.
#include <cstddef>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "fa/dataset/dataset.hpp"
#include "fa/dataset/ground_truth.hpp"
#include "fa/eval/semantic_eval.hpp"

namespace fa::eval {

/// Reads a labelled point PLY: binary_little_endian 1.0, one "vertex" element with float or
/// double x, y, z and an integer "class" property (an "instance" property is read when
/// present; other properties are skipped). This is gt_points.ply as fa sim writes it
/// (x y z float, instance class part room int32). Class ids index `class_names`. Throws
/// fa::InputError(file, problem) when the file is missing, not such a PLY, truncated, or a
/// class id is outside the table.
LabelledPoints readLabelledPointsPly(const std::filesystem::path& file, std::vector<std::string> class_names);

/// The ground truth of one of our synthetic scenes (fa sim's replica layout, or its ASL
/// export with mav0/fa_labels/): `scene_dir`/gt_points.ply with the class names of the
/// scene's tables (openDataset + openGroundTruth). Throws fa::InputError.
LabelledPoints syntheticGroundTruth(const std::filesystem::path& scene_dir);

/// Classes that vote only as a last resort (see voxeliseMajority); nullopt = plain majority.
using AbstainingClasses = std::optional<std::vector<std::string>>;

struct BackProjectOptions {
  double voxel_size = 0.05;      ///< m, the voxel of the majority vote
  AbstainingClasses abstaining;  ///< see voxeliseMajority
  std::size_t frame_stride = 1;  ///< use frames 0, s, 2s, ...
  int pixel_stride = 1;          ///< use every n-th pixel along rows and columns
  double max_depth = 0;          ///< m; 0 = no cap
  std::size_t max_frames = 0;    ///< 0 = all (after the stride)
};

/// Back-projects the per-pixel instance ids of every used frame with its depth and pose
/// (point_W = T_WC * backProject(u, v, depth)), maps instance -> class with the tables, and
/// voxelises by majority vote (voxeliseMajority's rule; pixels of unlabelled instances vote
/// for class 0). Frames without a pose are skipped. Throws fa::InputError naming the file
/// on a bad frame, or when the label image and depth sizes differ.
LabelledPoints backProjectGroundTruth(const dataset::Dataset& ds, const dataset::GroundTruth& gt,
                                      const BackProjectOptions& opt = {});
/// The same for a dataset folder (replica-sem with info_semantic.json, or synthetic); throws
/// fa::InputError when the folder has no per-pixel ground truth.
LabelledPoints backProjectGroundTruth(const std::filesystem::path& dataset_dir, const BackProjectOptions& opt = {});

/// One point per occupied voxel at its centre, labelled with the most frequent class of the
/// points inside; ties go to the lower class id.
///   abstaining = nullopt (the default; the findanything GT): every point votes, class 0
///     included, so a voxel mostly seen as unlabelled stays unlabelled.
///   abstaining = a list of names (the rayfronts GT: rayFrontsIgnoredClasses()): class 0,
///     unnamed classes and the listed ones win a voxel only when it has no vote of any other
///     class. This is what RayFronts' own GT lifting amounts to: it averages one-hot labels
///     with the ignored classes folded into index 0 and takes the arg-max over the other
///     classes, index 0 only when they are all absent.
/// Output order: voxels sorted by (z, y, x) index, so that the result is deterministic.
/// Instances are dropped. Throws std::invalid_argument for voxel_size <= 0 or a point more
/// than 2^20 voxels from the origin.
LabelledPoints voxeliseMajority(const LabelledPoints& points, double voxel_size,
                                const AbstainingClasses& abstaining = std::nullopt);

}  // namespace fa::eval
