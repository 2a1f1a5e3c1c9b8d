# fa sim --config config/sim-realsense.yaml: a RealSense D435-like robot camera.
sim:
  width: 848             # px
  height: 480            # px
  hfov_deg: 87           # deg, D435 depth field of view
  depth_noise: realsense # sigma = z^2 subpixel / (f B)
  sensor_focal: 430      # px, D435 at 848x480
  realsense_baseline: 0.05  # m
  depth_max: 6.0         # m
  baseline: 0.05         # m, left-right infrared pair
