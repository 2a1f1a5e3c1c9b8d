# Preset for Replica office0 with semantic ground truth (rgb/, depth/, instance/, traj.txt).
dataset:
  depth_scale: 1000       # [units/m] depth PNGs are in millimetres
  replica_sem_fx: 600     # [px] focal length x of the NICE-SLAM Replica camera (1200x680)
  replica_sem_fy: 600     # [px] focal length y
  replica_sem_cx: 599.5   # [px] principal point x (centred: (1200 - 1) / 2)
  replica_sem_cy: 339.5   # [px] principal point y (centred: (680 - 1) / 2)
  fps: 3                  # [Hz] every 10th frame of the 30 Hz NICE-SLAM sequence
  info_depth_samples: 20  # [frames] frames fa info samples for the depth range
