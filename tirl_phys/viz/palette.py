"""Robot colours shared by the video, the rerun recording and (when it defines them) the MuJoCo scene."""

from __future__ import annotations

import numpy as np

#: RGBA per robot index (cycled); used when the physics scene module has no palette of its own
PALETTE = np.array(
    [
        [0.90, 0.20, 0.20, 1.0],
        [0.20, 0.50, 0.90, 1.0],
        [0.20, 0.75, 0.30, 1.0],
        [0.95, 0.65, 0.10, 1.0],
        [0.60, 0.30, 0.80, 1.0],
        [0.10, 0.75, 0.75, 1.0],
        [0.85, 0.40, 0.65, 1.0],
        [0.55, 0.55, 0.20, 1.0],
    ]
)


def robot_colors(n: int) -> np.ndarray:
    """RGBA float[n, 4] in [0, 1]: the scene's ``ROBOT_COLORS`` (so drawings match the bodies), else PALETTE."""
    try:
        from ..physics.scene import ROBOT_COLORS  # imports mujoco; only reached where a trace exists anyway
    except ImportError:
        ROBOT_COLORS = PALETTE
    pal = np.asarray(ROBOT_COLORS, dtype=np.float64)
    if pal.ndim != 2 or pal.shape[1] not in (3, 4) or len(pal) == 0:
        pal = PALETTE
    if pal.max() > 1.0:  # 0-255 palettes
        pal = pal / 255.0
    if pal.shape[1] == 3:
        pal = np.concatenate([pal, np.ones((len(pal), 1))], axis=1)
    return pal[np.arange(n) % len(pal)]
