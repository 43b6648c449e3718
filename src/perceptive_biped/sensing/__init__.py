"""Foot height sensing (the 318-point ring pattern per foot) and its noise model.

Until the sensing issue lands, the ``heights`` and ``noisy_heights`` observation groups are
zeros of the final shape, so policies and adapters already see the real layout.
"""

HEIGHT_POINTS_PER_FOOT = 318
"""Samples per foot in the reference's 16-ring pattern (radii 0.08–0.98 m)."""

__all__ = ["HEIGHT_POINTS_PER_FOOT"]
