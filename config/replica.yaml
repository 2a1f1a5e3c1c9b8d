# Preset for the NICE-SLAM Replica layout (applied by fa when the format is detected).
dataset:
  depth_scale: 0          # [units/m] 0 = use cam_params.json "scale" (6553.5 in the Replica download)
  fps: 30                 # [Hz] Replica renders have no timestamps; NICE-SLAM treats them as a 30 Hz sequence
  info_depth_samples: 20  # [frames] frames fa info samples for the depth range
