# The paper's section 4.3 run: one start, one goal (metres, degrees).
name: paper
goal: {x_m: 0.463, y_m: 0.593, yaw_deg: 37.8}
start: {x_m: 0.0289, y_m: 0.062, yaw_deg: 0.07}
target:
  # A 0.30 m square of four marker discs on the ceiling, centred between start and goal so
  # that both see all four with a wide margin (docs/geometry.md).
  centre_xy_m: [0.246, 0.3275]
  side_m: 0.30
  marker_radius_m: 0.05
  ceiling_height_m: 2.25
