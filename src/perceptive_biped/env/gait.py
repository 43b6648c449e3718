"""Gait clocks of the clock-based gait reward (Siekmann et al., as the reference builds them)."""

from __future__ import annotations

import numpy as np

CLOCK_SMOOTHING_SIGMA = 0.8
"""Gaussian smoothing of the stance/swing square wave, in samples (reference value)."""


def circular_gaussian_smooth(values: np.ndarray, sigma: float, truncate: float = 4.0) -> np.ndarray:
    """Gaussian-filter a periodic 1-D signal (SciPy's ``gaussian_filter1d`` with ``mode='wrap'``)."""
    radius = int(truncate * sigma + 0.5)
    offsets = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (offsets / sigma) ** 2)
    kernel /= kernel.sum()
    return sum(w * np.roll(values, -k) for k, w in zip(offsets, kernel))


def stance_steps(period_steps: int, stance_ratio: float) -> int:
    """Policy steps of each foot's stance per gait period: round(stance_ratio · period_steps)."""
    return int(round(stance_ratio * period_steps))


def foot_force_clock(period_steps: int, stance_ratio: float) -> np.ndarray:
    """Foot-force clocks k_frc (2, period): ≈0 in stance, ≈−1 in swing; left foot first.

    The right foot's clock is the left's shifted by half a period.
    """
    stance = stance_steps(period_steps, stance_ratio)
    base = np.concatenate([np.zeros(stance), -np.ones(period_steps - stance)])
    left = circular_gaussian_smooth(base, CLOCK_SMOOTHING_SIGMA)
    return np.stack([left, np.roll(left, period_steps // 2)])


def foot_velocity_clock(period_steps: int, stance_ratio: float) -> np.ndarray:
    """Foot-velocity clocks k_vel = −(k_frc + 1) (2, period): ≈−1 in stance, ≈0 in swing."""
    return -(foot_force_clock(period_steps, stance_ratio) + 1.0)


def clock_observation(phase_step: np.ndarray, period_steps: int) -> np.ndarray:
    """Clock input (…, 2): sin(2πφ), sin(2π(φ + 0.5)) with φ = (t mod T)/T."""
    phase = np.mod(phase_step, period_steps) / period_steps
    return np.stack([np.sin(2 * np.pi * phase), np.sin(2 * np.pi * (phase + 0.5))], axis=-1)
