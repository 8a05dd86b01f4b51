# Training starts: uniform in a box around the paper's start, yaw up to +-45 degrees; a draw
# from which any marker is not visible with margin is redrawn.
name: random
goal: {x_m: 0.463, y_m: 0.593, yaw_deg: 37.8}
start:
  x_m: [-0.25, 0.45]
  y_m: [-0.20, 0.50]
  yaw_deg: [-45.0, 45.0]
target:
  centre_xy_m: [0.246, 0.3275]
  side_m: 0.30
  marker_radius_m: 0.05
  ceiling_height_m: 2.25
