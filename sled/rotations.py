"""Rotation compositions of long stacks, bit-identical to scipy's and without its per-element cost.

scipy's `Rotation.__mul__` (Cython backend, scipy 1.15-1.17) allocates a small array per element
for the cross product, which makes composing the 10^5 rotations of a trajectory evaluation take
tens of milliseconds. `compose` computes the same quaternion product, operation for operation
(r_xyz = p_w q_xyz + q_w p_xyz + p_xyz x q_xyz, r_w = p_w q_w - p_x q_x - p_y q_y - p_z q_z) and
normalises it as `Rotation.from_quat` does, so the result is the same to the last bit
(tests/test_fast_paths.py). `RotationSpline` is scipy's C2 rotation spline with that
composition in its order-0 evaluation.
"""
from __future__ import annotations

import numpy as np
from numba import njit
from scipy.spatial.transform import Rotation
from scipy.spatial.transform import RotationSpline as _ScipyRotationSpline


@njit(cache=True)
def _compose_quat(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Scalar-last quaternion products p[i] q[i] of (N, 4) stacks (either may have one row)."""
    n = max(p.shape[0], q.shape[0])
    out = np.empty((n, 4))
    for i in range(n):
        a = p[0] if p.shape[0] == 1 else p[i]
        b = q[0] if q.shape[0] == 1 else q[i]
        c0 = a[1] * b[2] - a[2] * b[1]
        c1 = a[2] * b[0] - a[0] * b[2]
        c2 = a[0] * b[1] - a[1] * b[0]
        out[i, 0] = a[3] * b[0] + b[3] * a[0] + c0
        out[i, 1] = a[3] * b[1] + b[3] * a[1] + c1
        out[i, 2] = a[3] * b[2] + b[3] * a[2] + c2
        out[i, 3] = a[3] * b[3] - a[0] * b[0] - a[1] * b[1] - a[2] * b[2]
    return out


def compose(p: Rotation, q: Rotation) -> Rotation:
    """p * q for stacks of rotations (equal lengths, or one of them single or of length 1)."""
    qp = np.atleast_2d(p.as_quat())
    qq = np.atleast_2d(q.as_quat())
    if qp.ndim != 2 or qq.ndim != 2 or (len(qp) != len(qq) and 1 not in (len(qp), len(qq))):
        return p * q
    out = Rotation.from_quat(_compose_quat(np.ascontiguousarray(qp), np.ascontiguousarray(qq)))
    return out[0] if p.single and q.single else out


class RotationSpline(_ScipyRotationSpline):
    """scipy.spatial.transform.RotationSpline whose order-0 evaluation composes with `compose`."""

    def __call__(self, times, order=0):
        if order != 0:
            return super().__call__(times, order)
        times = np.asarray(times, dtype=float)
        if times.ndim > 1:
            raise ValueError("`times` must be at most 1-dimensional.")
        single = times.ndim == 0
        times = np.atleast_1d(times)
        rotvecs = self.interpolator(times)
        index = np.searchsorted(self.times, times, side="right") - 1
        index = np.clip(index, 0, len(self.times) - 2)
        result = compose(self.rotations[index], Rotation.from_rotvec(rotvecs))
        return result[0] if single else result
