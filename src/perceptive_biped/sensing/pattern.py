"""The reference's 318-point foot height-sample pattern: 16 rings, radii 0.08–0.98 m, no centre."""

from __future__ import annotations

import numpy as np

RING_RADII_M = (0.08, 0.12, 0.16, 0.21, 0.26, 0.31, 0.36, 0.42, 0.48, 0.54, 0.60, 0.67, 0.74, 0.82, 0.90, 0.98)
RING_POINTS = (8, 10, 12, 14, 16, 18, 20, 24, 20, 20, 20, 22, 24, 26, 30, 34)


def foot_pattern() -> np.ndarray:
    """Sample offsets (318, 2) [m] in the heading frame (x forward, y left), ring by ring outwards.

    Point p of a ring with n points lies at angle 2πp/n − 90° from forward: p = 0 points to the
    robot's right and p grows counter-clockwise (right → forward → left → back), as the reference.
    """
    points = []
    for radius, count in zip(RING_RADII_M, RING_POINTS):
        angle = 2 * np.pi * np.arange(count) / count - np.pi / 2
        points.append(np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1))
    return np.concatenate(points)
