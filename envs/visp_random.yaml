# ViSP's four-point task from random starts: the tutorial's start moved by up to 0.2 m and
# rotated up to 60 degrees about a random axis (camera frame), with vpSimulatorCamera's speed
# limits (1 m/s, 90 deg/s), acceleration limits of 1 m/s^2 and 180 deg/s^2, one cycle of
# latency and 0.5 px of pixel noise.
name: visp_random
motion: free_camera
target:
  points_m: [[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]]
  marker_radius_m: 0.01
goal:
  translation_m: [0.0, 0.0, 0.75]
  thetau_deg: [0.0, 0.0, 0.0]
start:
  translation_m: [0.15, -0.1, 1.0]
  thetau_deg: [10.0, -10.0, 50.0]
  translation_spread_m: 0.2
  rotation_spread_deg: 60.0
sim:
  control_period: 0.04
  success_error: norm2
  success_threshold: 1.0e-4
  success_hold_cycles: 1
  max_steps: 500
  width: 640
  height: 480
  fov_deg: 45.0
  dynamics:
    max_linear_speed: 1.0
    max_angular_speed: 1.5707963267948966   # 90 deg/s
    max_linear_accel: 1.0
    max_angular_accel: 3.141592653589793    # 180 deg/s^2
    latency_cycles: 1
    pixel_noise_std: 0.5
    depth_noise_std: 0.0
    slip_std: 0.0
    extractor_noise_px: 0.05
