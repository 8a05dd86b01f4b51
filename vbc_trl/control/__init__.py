"""The classical side, in numpy: interaction matrices, the servo law of eq. 3, the Jacobian
mix of eq. 16, the classical controllers; and the closed loop that a controller steps
(``ServoLoop``: simulator + servo law, eq. 15 observation and eq. 17 reward), with its numpy
rollouts to ``EpisodeRecord``. Nothing here imports torch."""
