"""Truth position from the laser distance meter (paper: "Truth Position Generation").

The surveyed track markers define a piecewise-linear track; the sled survey at rest gives the
retro-reflector's offset from it, so the retro-reflector follows a piecewise-linear curve (each
vertex offset by the same amount in the track's local frame). Each LDM range r is a sphere
|p - c| = r about the LDM's range centre c; its intersection with that curve is the
retro-reflector position. On the approach side of the curve (before the point nearest c) the
distance to c decreases monotonically with arc length, so every range has one intersection,
found by a binary search over the vertices and the quadratic of its segment:

    |a + s d - c|^2 = r^2,  s in [0, 1]   (a: segment start, d: segment vector)

Each sensor's position is then p_s = p_retro + R_mrf_bench (t_bench_s - t_bench_retro).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import MRF_UP


@dataclass(frozen=True)
class Polyline:
    vertices_m: np.ndarray  # (K, 3)

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices_m, float)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 2:
            raise ValueError("a polyline needs at least 2 vertices of 3 coordinates")
        object.__setattr__(self, "vertices_m", v)

    @property
    def arc_m(self) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.vertices_m, axis=0), axis=1))])

    def closest_point(self, p: np.ndarray) -> tuple[np.ndarray, float, int]:
        """Closest point on the curve to p, its arc length and its segment index."""
        a, b = self.vertices_m[:-1], self.vertices_m[1:]
        d = b - a
        s = np.clip(np.einsum("ij,ij->i", p - a, d) / np.einsum("ij,ij->i", d, d), 0.0, 1.0)
        q = a + s[:, None] * d
        k = int(np.argmin(np.linalg.norm(q - p, axis=1)))
        return q[k], float(self.arc_m[k] + s[k] * np.linalg.norm(d[k])), k

    def tangents(self) -> np.ndarray:
        """Unit tangent at each vertex (mean of the adjacent segments)."""
        d = np.diff(self.vertices_m, axis=0)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        t = np.vstack([d[:1], d[:-1] + d[1:], d[-1:]])
        return t / np.linalg.norm(t, axis=1, keepdims=True)


def track_frames(track: Polyline, up: np.ndarray = MRF_UP) -> Rotation:
    """The track's local frame at each vertex: z along the tangent, y up (orthogonalised), x = y x z."""
    z = track.tangents()
    y = up[None, :] - z * (z @ up)[:, None]
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    x = np.cross(y, z)
    return Rotation.from_matrix(np.stack([x, y, z], axis=2))


def order_markers(markers_m: np.ndarray) -> np.ndarray:
    """Track markers ordered along the track (by their projection on the principal direction, +z first)."""
    m = np.asarray(markers_m, float)
    c = m - m.mean(axis=0)
    direction = np.linalg.svd(c, full_matrices=False)[2][0]
    if direction[2] < 0:
        direction = -direction
    return m[np.argsort(c @ direction)]


def retro_curve(track_markers_m: np.ndarray, retro_rest_mrf_m: np.ndarray) -> Polyline:
    """The curve the retro-reflector follows: the track polyline with every vertex offset by the
    retro-reflector's offset from the track at rest, expressed in the track's local frame."""
    track = Polyline(order_markers(track_markers_m))
    frames = track_frames(track)
    q, _, k = track.closest_point(np.asarray(retro_rest_mrf_m, float))
    # the local frame at the rest point: that of the segment's start vertex (segments are short)
    offset_local = frames[k].inv().apply(np.asarray(retro_rest_mrf_m, float) - q)
    return Polyline(track.vertices_m + frames.apply(np.tile(offset_local, (len(track.vertices_m), 1))))


@dataclass(frozen=True)
class LdmFix:
    t: np.ndarray  # (N,) s
    retro_mrf_m: np.ndarray  # (N, 3), NaN where invalid
    arc_m: np.ndarray  # (N,) arc length along the retro curve
    valid: np.ndarray  # (N,) bool


def intersect_range_curve(curve: Polyline, centre_m: np.ndarray, range_m: np.ndarray,
                          t: np.ndarray | None = None, min_range_m: float = 0.0,
                          max_range_m: float = np.inf) -> LdmFix:
    """The point on the approach side of `curve` at distance `range_m` from `centre_m` (vectorised)."""
    c = np.asarray(centre_m, float)
    r = np.asarray(range_m, float)
    V = curve.vertices_m
    _, _, k_near = curve.closest_point(c)
    # approach branch: vertices 0..k_near plus the closest point itself
    q_near, _, _ = curve.closest_point(c)
    Vb = np.vstack([V[:k_near + 1], q_near[None, :]])
    dist = np.linalg.norm(Vb - c, axis=1)
    if np.any(np.diff(dist) >= 0):
        raise ValueError("the distance to the LDM does not decrease monotonically along the approach "
                         "branch of the retro-reflector curve: the range-curve intersection is ambiguous")
    arc_b = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Vb, axis=0), axis=1))])
    valid = np.isfinite(r) & (r >= max(min_range_m, dist[-1])) & (r <= min(max_range_m, dist[0]))
    # segment j: dist[j] >= r >= dist[j+1]; dist is decreasing, search in the reversed array
    rev = dist[::-1]
    j = len(dist) - 1 - np.searchsorted(rev, np.where(valid, r, dist[-1]), side="left")
    j = np.clip(j, 0, len(Vb) - 2)
    a = Vb[j]
    d = Vb[j + 1] - a
    w = a - c
    A = np.einsum("ij,ij->i", d, d)
    B = 2.0 * np.einsum("ij,ij->i", d, w)
    C = np.einsum("ij,ij->i", w, w) - r ** 2
    disc = np.maximum(B * B - 4 * A * C, 0.0)
    sq = np.sqrt(disc)
    # the root in [0, 1]: on a segment whose far end is nearer c, the smaller root
    # (numerically stable form of (-B - sqrt(disc)) / 2A)
    s = np.where(B < 0, (2 * C) / (-B + sq), (-B - sq) / (2 * A))
    s = np.clip(s, 0.0, 1.0)
    p = a + s[:, None] * d
    p[~valid] = np.nan
    arc = arc_b[j] + s * np.sqrt(A)
    arc[~valid] = np.nan
    return LdmFix(np.arange(len(r), dtype=float) if t is None else np.asarray(t, float), p, arc, valid)


def sensor_positions(retro_mrf_m: np.ndarray, R_mrf_bench: Rotation, t_bench_retro_m: np.ndarray,
                     t_bench_sensor_m: np.ndarray) -> np.ndarray:
    """p_sensor = p_retro + R_mrf_bench (t_bench_sensor - t_bench_retro)."""
    lever = np.asarray(t_bench_sensor_m, float) - np.asarray(t_bench_retro_m, float)
    return np.asarray(retro_mrf_m, float) + R_mrf_bench.apply(lever)


def track_attitude_at_arc(curve: Polyline, arc_m: np.ndarray, up: np.ndarray = MRF_UP) -> Rotation:
    """The attitude a level sled on the rails has at arc length `arc_m` along `curve` (vectorised):
    z along the segment, y up (orthogonalised), x = y x z. NaN arcs give the first segment's frame."""
    arc = np.nan_to_num(np.asarray(arc_m, float), nan=0.0)
    seg = np.clip(np.searchsorted(curve.arc_m, arc, side="right") - 1, 0, len(curve.vertices_m) - 2)
    d = np.diff(curve.vertices_m, axis=0)
    z = d / np.linalg.norm(d, axis=1, keepdims=True)
    y = up[None, :] - z * (z @ up)[:, None]
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    x = np.cross(y, z)
    frames = np.stack([x, y, z], axis=2)
    return Rotation.from_matrix(frames[seg])
