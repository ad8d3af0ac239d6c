"""The LIDAR's pose and beam axes per pulse (numba): the pose from the sled's rotation spline
(spline_pose, behind lidarsim.simulate.lidar_pose_fn(...).arrays) and each pulse's boresight and
transverse axes in the MRF, with the float32 per-pulse rays Mitsuba expands into sub-rays
(beam_axes_mrf, lidarsim.scan)."""
from __future__ import annotations

import math

import numpy as np

from hdtsim.lidarsim._numba import numba


@numba.njit(cache=True, inline="always")
def beam_axes_l(az, el):
    """Boresight b and the beam's transverse axes e_az, e_el in L (lidarsim.beam.subray_directions_l)."""
    sa, ca = math.sin(az), math.cos(az)
    se, ce = math.sin(el), math.cos(el)
    return sa * ce, se, ca * ce, ca, 0.0, -sa, -se * sa, ce, -se * ca


@numba.njit(cache=True, parallel=True)
def beam_axes_mrf(az, el, R, org, origin_render):
    """Per pulse the boresight and transverse axes rotated into the MRF, (P, 3) float64 each (a sub-
    ray's direction is normalise(b + u e_az + v e_el) with its transverse offset (u, v)), and the
    float32 per-pulse rays Mitsuba expands into sub-rays inside its kernel: (12, P) = origin (render
    frame), b, e_az, e_el."""
    P = len(az)
    B = np.empty((P, 3))
    A = np.empty((P, 3))
    E = np.empty((P, 3))
    f32 = np.empty((12, P), np.float32)
    for p in numba.prange(P):
        b0, b1, b2, a0, a1, a2, e0, e1, e2 = beam_axes_l(az[p], el[p])
        for c in range(3):
            B[p, c] = R[p, c, 0] * b0 + R[p, c, 1] * b1 + R[p, c, 2] * b2
            A[p, c] = R[p, c, 0] * a0 + R[p, c, 1] * a1 + R[p, c, 2] * a2
            E[p, c] = R[p, c, 0] * e0 + R[p, c, 1] * e1 + R[p, c, 2] * e2
            f32[c, p] = org[p, c] - origin_render[c]
            f32[3 + c, p] = B[p, c]
            f32[6 + c, p] = A[p, c]
            f32[9 + c, p] = E[p, c]
    return B, A, E, f32


@numba.njit(cache=True, parallel=True)
def spline_pose(t, idx, knots, coeff, quat_knots, pos, qs, ts):
    """The LIDAR pose at each time from the sled's rotation spline (scipy RotationSpline: a cubic in
    the rotation vector from knot idx, r(t) = ((c0 u + c1) u + c2) u + c3, u = t - knot; R_bench =
    R_knot exp(r), normalised as scipy does), composed with the LIDAR's mounting (qs, ts):
    R_mrf_l = R_mrf_bench R_bench_l, t_mrf_l = pos + R_mrf_bench ts. The same arithmetic as
    lidarsim.simulate.lidar_pose_fn's scipy path, per pulse (agreement ~1e-16).

    Returns (R (P, 3, 3), t (P, 3), quaternion (P, 4) scalar last) of R_mrf_l."""
    P = len(t)
    R = np.empty((P, 3, 3))
    org = np.empty((P, 3))
    quat = np.empty((P, 4))
    sx, sy, sz, sw = qs[0], qs[1], qs[2], qs[3]
    for p in numba.prange(P):
        i = idx[p]
        u = t[p] - knots[i]
        v0 = ((coeff[0, i, 0] * u + coeff[1, i, 0]) * u + coeff[2, i, 0]) * u + coeff[3, i, 0]
        v1 = ((coeff[0, i, 1] * u + coeff[1, i, 1]) * u + coeff[2, i, 1]) * u + coeff[3, i, 1]
        v2 = ((coeff[0, i, 2] * u + coeff[1, i, 2]) * u + coeff[2, i, 2]) * u + coeff[3, i, 2]
        ang = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)  # Rotation.from_rotvec
        if ang <= 1e-3:
            a2 = ang * ang
            sc = 0.5 - a2 / 48 + a2 * a2 / 3840
        else:
            sc = math.sin(ang / 2) / ang
        bx, by, bz, bw = v0 * sc, v1 * sc, v2 * sc, math.cos(ang / 2)
        ax, ay, az, aw = quat_knots[i, 0], quat_knots[i, 1], quat_knots[i, 2], quat_knots[i, 3]
        # R_knot * exp(r) (compose_quat), normalised
        x = aw * bx + bw * ax + (ay * bz - az * by)
        y = aw * by + bw * ay + (az * bx - ax * bz)
        z = aw * bz + bw * az + (ax * by - ay * bx)
        w = aw * bw - ax * bx - ay * by - az * bz
        nq = math.sqrt(x * x + y * y + z * z + w * w)
        x, y, z, w = x / nq, y / nq, z / nq, w / nq
        # R_mrf_bench as a matrix (Rotation.as_matrix), then t_mrf_l
        m00 = x * x - y * y - z * z + w * w
        m01 = 2 * (x * y - z * w)
        m02 = 2 * (x * z + y * w)
        m10 = 2 * (x * y + z * w)
        m11 = -x * x + y * y - z * z + w * w
        m12 = 2 * (y * z - x * w)
        m20 = 2 * (x * z - y * w)
        m21 = 2 * (y * z + x * w)
        m22 = -x * x - y * y + z * z + w * w
        org[p, 0] = pos[p, 0] + (m00 * ts[0] + m01 * ts[1] + m02 * ts[2])
        org[p, 1] = pos[p, 1] + (m10 * ts[0] + m11 * ts[1] + m12 * ts[2])
        org[p, 2] = pos[p, 2] + (m20 * ts[0] + m21 * ts[1] + m22 * ts[2])
        # q_bench * q_mount, normalised (Rotation.from_quat), and its matrix
        qx = w * sx + x * sw + y * sz - z * sy
        qy = w * sy - x * sz + y * sw + z * sx
        qz = w * sz + x * sy - y * sx + z * sw
        qw = w * sw - x * sx - y * sy - z * sz
        nq = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        qx, qy, qz, qw = qx / nq, qy / nq, qz / nq, qw / nq
        quat[p, 0], quat[p, 1], quat[p, 2], quat[p, 3] = qx, qy, qz, qw
        R[p, 0, 0] = qx * qx - qy * qy - qz * qz + qw * qw
        R[p, 0, 1] = 2 * (qx * qy - qz * qw)
        R[p, 0, 2] = 2 * (qx * qz + qy * qw)
        R[p, 1, 0] = 2 * (qx * qy + qz * qw)
        R[p, 1, 1] = -qx * qx + qy * qy - qz * qz + qw * qw
        R[p, 1, 2] = 2 * (qy * qz - qx * qw)
        R[p, 2, 0] = 2 * (qx * qz - qy * qw)
        R[p, 2, 1] = 2 * (qy * qz + qx * qw)
        R[p, 2, 2] = -qx * qx - qy * qy + qz * qz + qw * qw
    return R, org, quat
