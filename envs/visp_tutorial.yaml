# ViSP's image-based visual servoing tutorial (tutorial/visual-servo/ibvs/tutorial-ibvs-4pts*.cpp,
# doc tutorial-boost-vs): a free-flying camera servos onto four points of a 0.2 m square.
# ViSP publishes 191 iterations with the constant gain 0.5, 91 with vpAdaptiveGain(4, 0.4, 30)
# and 98 with that gain and continuous sequencing (mu = 4), interaction matrix CURRENT.
name: visp_tutorial
motion: free_camera
target:
  points_m: [[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]]
  marker_radius_m: 0.01   # the discs drawn at the points when rendered
goal:     # cdMo: the target's pose in the desired camera frame
  translation_m: [0.0, 0.0, 0.75]
  thetau_deg: [0.0, 0.0, 0.0]
start:    # cMo: the target's pose in the start camera frame
  translation_m: [0.15, -0.1, 1.0]
  thetau_deg: [10.0, -10.0, 50.0]
sim:      # this scenario's simulator defaults (SimConfig fields)
  control_period: 0.04        # s, robot.setSamplingTime(0.040)
  success_error: norm2        # task.getError().sumSquare() < 0.0001, normalised coordinates
  success_threshold: 1.0e-4
  success_hold_cycles: 1
  max_steps: 400
  dynamics: off               # vpSimulatorCamera: no latency, noise or acceleration limit
  width: 640
  height: 480
  fov_deg: 45.0
