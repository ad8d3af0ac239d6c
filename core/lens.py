"""OpenCV's lens-distortion model (Brown-Conrady: radial k1, k2, k3 and tangential p1, p2), the one
formula that the digicam renderer (render.camera_model) and the pipeline's camera models
(pipeline.attitude, pipeline.calibration) share.

On undistorted normalised coordinates (x', y') = (X/Z, Y/Z), with r^2 = x'^2 + y'^2:
    radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
    x'' = x' radial + 2 p1 x' y' + p2 (r^2 + 2 x'^2)
    y'' = y' radial + p1 (r^2 + 2 y'^2) + 2 p2 x' y'
`dist` is always OpenCV's order (k1, k2, p1, p2, k3). Everything is vectorised (numpy arrays or
scalars, float64) and evaluates the terms in one fixed order, so every caller gets bit-identical
results.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["distort", "distort_jacobian", "undistort", "radial_slope"]


def distort(x: np.ndarray, y: np.ndarray, dist: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Distorted normalised coordinates (x'', y'') of undistorted (x', y')."""
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def distort_jacobian(x: np.ndarray, y: np.ndarray, dist: Sequence[float]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x'', y'') and the Jacobian d(x'', y'')/d(x', y') at (x', y'): (xd, yd, j11, j12, j21, j22) with
    j11 = dx''/dx', j12 = dx''/dy', j21 = dy''/dx' (= j12), j22 = dy''/dy'."""
    k1, k2, p1, p2, k3 = dist
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d radial / d r^2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    j11 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    j12 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    j22 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return xd, yd, j11, j12, j12, j22


def undistort(xd: np.ndarray, yd: np.ndarray, dist: Sequence[float], iterations: int = 8
              ) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted (x', y') of distorted normalised coordinates (x'', y''): Newton's method on
    `distort`, started at (x'', y''), a fixed number of iterations (no convergence test, so the
    result does not depend on the other points of the array)."""
    x, y = np.array(xd, float), np.array(yd, float)
    for _ in range(iterations):
        fxd, fyd, j11, j12, j21, j22 = distort_jacobian(x, y, dist)
        fx_ = fxd - xd
        fy_ = fyd - yd
        det = j11 * j22 - j12 * j21
        x = x - (j22 * fx_ - j12 * fy_) / det
        y = y - (j11 * fy_ - j21 * fx_) / det
    return x, y


def radial_slope(r, k1: float, k2: float, k3: float):
    """d(r radial)/dr = 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6: the radial stretch of the image at radius r
    (normalised); the distortion is invertible out to r while it stays positive."""
    return 1 + 3 * k1 * r ** 2 + 5 * k2 * r ** 4 + 7 * k3 * r ** 6
