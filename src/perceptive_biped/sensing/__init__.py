"""Foot height sensing: the reference's 318-point ring pattern around each foot.

Heights are terrain height minus pelvis height [m] (≈ −1 m on flat ground), sampled on MuJoCo's
own height-field triangles. The noise model (``noisy_heights``) comes with the sensing issue;
until then that group is zeros of the final shape.
"""

from perceptive_biped.sensing.pattern import RING_POINTS, RING_RADII_M, foot_pattern

HEIGHT_POINTS_PER_FOOT = sum(RING_POINTS)
"""Samples per foot in the reference's 16-ring pattern (318)."""

__all__ = ["HEIGHT_POINTS_PER_FOOT", "RING_POINTS", "RING_RADII_M", "foot_pattern"]
