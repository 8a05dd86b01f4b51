"""The servo law of the paper's eq. 3, in ViSP's vocabulary: image features ``s`` (N points,
pixels), desired features ``s_star``, error ``e = s - s_star``, interaction matrix ``L``
(``vbc_trl.control.interaction``), the Jacobian mix ``x`` between the current matrix
(CURRENT, ``x = 1``, C-JM) and the desired one (DESIRED, ``x = 0``, D-JM), and the gain
``lambda`` (the paper's phi)::

    v = -lambda pinv(x L(s) + (1 - x) L(s_star)) e

``x = 0.5`` is ViSP's MEAN (A-JM): one pseudo-inverse of the averaged matrix. Pure numpy;
leading batch dimensions are allowed.
"""

from __future__ import annotations

import numpy as np

from ..sim.camera import CameraIntrinsics
from .interaction import interaction_matrix


def check_mix(x) -> np.ndarray:
    """Validate the Jacobian mix ``x``: finite and inside ``[0, 1]``."""
    x = np.asarray(x, dtype=np.float64)
    if np.any(~np.isfinite(x)) or np.any(x < 0.0) or np.any(x > 1.0):
        raise ValueError(f"x={x.tolist()!r} is not allowed: the Jacobian mix must lie in [0, 1]")
    return x


def check_gain(gain) -> np.ndarray:
    """Validate the servo gain: finite and ``>= 0``."""
    gain = np.asarray(gain, dtype=np.float64)
    if np.any(~np.isfinite(gain)) or np.any(gain < 0.0):
        raise ValueError(f"gain={gain.tolist()!r} is not allowed: the servo gain must be >= 0")
    return gain


def mixed_interaction_matrix(L: np.ndarray, L_star: np.ndarray, x) -> np.ndarray:
    """``x L + (1 - x) L_star`` for a mix ``x`` in ``[0, 1]`` (scalar or per batch element)."""
    x = check_mix(x)[..., None, None]
    return x * L + (1.0 - x) * L_star


def control_law(
    s: np.ndarray,
    s_star: np.ndarray,
    depth,
    camera: CameraIntrinsics,
    x,
    gain,
    depth_star=None,
) -> np.ndarray:
    """Body twist ``(vx, vy, wz)`` of the paper's eq. 3:
    ``-gain * pinv(x L(s) + (1 - x) L(s_star)) @ (s - s_star).ravel()``.

    ``depth_star`` is the depth used in ``L(s_star)``; it defaults to ``depth``. Leading batch
    dimensions are allowed, with ``x`` and ``gain`` scalars or one per batch element.
    """
    s = np.asarray(s, dtype=np.float64)
    s_star = np.asarray(s_star, dtype=np.float64)
    gain = check_gain(gain)
    s_star = np.broadcast_to(s_star, s.shape)
    L = interaction_matrix(s, depth, camera)
    L_star = interaction_matrix(s_star, depth if depth_star is None else depth_star, camera)
    J = mixed_interaction_matrix(L, L_star, x)
    e = (s - s_star).reshape(*s.shape[:-2], -1, 1)
    v = np.linalg.pinv(J) @ e
    return -gain[..., None] * v[..., 0]
