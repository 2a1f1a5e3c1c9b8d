# fa sim --config config/sim-noiseless.yaml: exact depth and no stereo, for geometry tests.
# (imu.csv is always noisy; the exact IMU signals follow from the trajectory.)
sim:
  depth_noise: none      # exact depth, clipped to [depth_min, depth_max]
  stereo: false          # skip the right image
