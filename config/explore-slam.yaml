# fa explore --poses slam loads this before any --config file and --set (the SLAM in the loop).
submap:
  # A new submap after more than 30 keyframes. The reference's indoor value is 10 with
  # OKVIS2-X's keyframes; ours come about 3x as often on a MAV at 1.5 m/s (every ~2.6 frames
  # at 10 Hz), so 10 gave 2-3 s submaps, a hundred per 5-minute mission, and every planner
  # lookup read each overlapping one (planning median 120 ms against 44 ms with 30 on the
  # same flight start; README, "With the SLAM in the loop").
  max_keyframes: 30
