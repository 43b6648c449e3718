"""Vectorised 2-D Perlin (gradient) noise on a grid, seeded by a NumPy generator.

Classic Perlin noise: a random unit gradient at every integer lattice point, dot products with
the offsets to the four surrounding lattice points, blended with the quintic fade
6t⁵ − 15t⁴ + 10t³. Values are 0 on lattice points and lie within ±√2/2. One call evaluates the
whole grid with NumPy (a 321 × 321 field takes about a millisecond), so no per-cell loop.
"""

from __future__ import annotations

import numpy as np


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def perlin_grid(rng: np.random.Generator, shape: tuple[int, int], cycles_per_cell: float) -> np.ndarray:
    """Perlin noise at the cells of a (rows, cols) grid with the given frequency [cycles/cell].

    The wavelength in metres is ``cell_m / cycles_per_cell`` (the reference's 0.02 at 5 cm cells is
    2.5 m). A random lattice offset decorrelates calls with the same generator state history.
    """
    if not cycles_per_cell > 0:
        raise ValueError(f"cycles_per_cell must be > 0, got {cycles_per_cell}")
    rows, cols = shape
    offset = rng.uniform(0.0, 1.0, size=2)
    y = np.arange(rows) * cycles_per_cell + offset[0]
    x = np.arange(cols) * cycles_per_cell + offset[1]
    lattice = (int(np.floor(y[-1])) + 2, int(np.floor(x[-1])) + 2)
    angle = rng.uniform(0.0, 2.0 * np.pi, size=lattice)
    grad_y, grad_x = np.sin(angle), np.cos(angle)

    y0 = np.floor(y).astype(int)[:, None]
    x0 = np.floor(x).astype(int)[None, :]
    fy = (y - np.floor(y))[:, None]
    fx = (x - np.floor(x))[None, :]

    def corner(dy: int, dx: int) -> np.ndarray:
        return grad_y[y0 + dy, x0 + dx] * (fy - dy) + grad_x[y0 + dy, x0 + dx] * (fx - dx)

    u, v = _fade(fx), _fade(fy)
    top = corner(0, 0) * (1 - u) + corner(0, 1) * u
    bottom = corner(1, 0) * (1 - u) + corner(1, 1) * u
    return top * (1 - v) + bottom * v
