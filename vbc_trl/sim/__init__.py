"""The world, without TorchRL and without a controller: the camera and its intrinsics, the
ceiling target, the PyBullet scene and its render window, features (analytic, or OpenCV
contours on rendered images), motion models, dynamics (limits, latency, noise, slip),
per-robot random streams, scenarios, whether a start sees the target, and
``ServoSimulator``, B robots stepped by commanded twists (``make_sim``). Only the rendered
path imports PyBullet and OpenCV."""
