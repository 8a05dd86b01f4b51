"""The servo loop for the world outside TorchRL: the Gymnasium env ``vbc_trl/VisualServo-v0``
(``servo_env``, no torch), its registration with Gymnasium on ``import vbc_trl``
(``registration``), and the episodes of any policy in it as ``EpisodeRecord``s, scored by the
evaluation's metrics (``scoring``)."""
