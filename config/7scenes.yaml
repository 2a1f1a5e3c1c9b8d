# Preset for Microsoft 7-Scenes / 3DMatch (frame-NNNNNN.{color.jpg,depth.png,pose.txt}).
dataset:
  depth_scale: 1000       # [units/m] Kinect depth PNGs are in millimetres (0 and 65535 = invalid)
  fps: 30                 # [Hz] Kinect v1 frame rate; the frames carry no timestamps
  info_depth_samples: 20  # [frames] frames fa info samples for the depth range
