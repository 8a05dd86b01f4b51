# A hard planar task: starts rotated up to +-120 degrees, the depth the controller gets off by up
# to +-30 % per episode, a 0.15 s actuator lag, two cycles of camera latency, and the base's
# speed and acceleration limits. The gain that converges fastest without losing the target
# depends on the start and on the depth error: a schedule can pay here.
name: hard
goal: {x_m: 0.463, y_m: 0.593, yaw_deg: 37.8}
start:
  x_m: [-0.25, 0.45]
  y_m: [-0.20, 0.50]
  yaw_deg: [-120.0, 120.0]
target:
  centre_xy_m: [0.246, 0.3275]
  side_m: 0.30
  marker_radius_m: 0.05
  ceiling_height_m: 2.25
sim:
  max_steps: 400
  dynamics:                  # DynamicsConfig fields; the others keep their defaults
    lag_s: 0.15
    latency_cycles: 2
    depth_error: 0.3
