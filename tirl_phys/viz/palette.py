"""Robot colours shared by the MuJoCo scene, the video and the rerun recording."""

from __future__ import annotations

import numpy as np

#: RGBA per robot index (cycled): the MuJoCo scene paints bodies and goal markers with it, and the video and
#: the rerun recording draw with it, so all three agree.  Defined here (no mujoco import) for all of them.
ROBOT_COLORS = np.array(
    [
        [0.90, 0.20, 0.20, 1.0],
        [0.20, 0.50, 0.90, 1.0],
        [0.20, 0.75, 0.30, 1.0],
        [0.95, 0.65, 0.10, 1.0],
        [0.60, 0.30, 0.80, 1.0],
        [0.10, 0.75, 0.75, 1.0],
        [0.85, 0.40, 0.65, 1.0],
        [0.55, 0.55, 0.20, 1.0],
        [0.95, 0.45, 0.30, 1.0],
        [0.30, 0.30, 0.65, 1.0],
        [0.50, 0.80, 0.55, 1.0],
        [0.65, 0.45, 0.25, 1.0],
    ]
)


def robot_colors(n: int) -> np.ndarray:
    """RGBA float[n, 4] in [0, 1] for robots 0..n-1 (cycled)."""
    return ROBOT_COLORS[np.arange(n) % len(ROBOT_COLORS)]
