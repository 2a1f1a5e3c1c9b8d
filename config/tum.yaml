# Preset for TUM RGB-D (rgb.txt/depth.txt/groundtruth.txt, or the rgb/ + depth/ keyframe variant).
dataset:
  depth_scale: 0            # [units/m] 0 = the yaml's DepthMapFactor, else TUM's 5000
  tum_max_time_diff: 0.02   # [s] rgb/depth/groundtruth association tolerance (TUM's associate.py default)
  tum_fx: 535.4             # [px] fallback focal length x (ROS default / freiburg3) when no TUM*.yaml
  tum_fy: 539.2             # [px] fallback focal length y
  tum_cx: 320.1             # [px] fallback principal point x
  tum_cy: 247.6             # [px] fallback principal point y
  info_depth_samples: 20    # [frames] frames fa info samples for the depth range
