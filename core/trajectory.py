"""An estimated or exact trajectory of the optical bench in the MRF, interpolated between its samples.

An `EstimatedTrajectory` holds samples of T_mrf_bench (t, position, attitude); between samples the
position is a cubic spline (or linear) and the attitude a slerp (or scipy's C2 RotationSpline).
Outside [t0, t1] it is undefined (NaN). Shared by the pipeline (which estimates trajectories and
motion-corrects with them) and validation (which reads the products and the exact trajectory), so
neither imports the other.

`place_samples` puts sensor-frame samples, each measured at its own time, into the MRF:

    s_mrf = R_mrf_bench(t) (R_bench_S s_S + t_bench_S) + t_mrf_bench(t)
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.interpolate import CubicSpline, interp1d
from scipy.spatial.transform import Rotation, RotationSpline, Slerp

from hdtsim.core.frames import Pose


@dataclass(frozen=True)
class EstimatedTrajectory:
    t: np.ndarray  # (N,) s, strictly increasing
    position_m: np.ndarray  # (N, 3) t_mrf_bench
    rotation: Rotation  # (N,) R_mrf_bench
    name: str = ""
    position_interp: str = "cubic"
    attitude_interp: str = "slerp"

    def __post_init__(self) -> None:
        t = np.asarray(self.t, float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("a trajectory needs at least 2 samples with strictly increasing times")
        p = np.asarray(self.position_m, float)
        if p.shape != (len(t), 3) or len(self.rotation) != len(t):
            raise ValueError("position and rotation must have one row per time")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position_m", p)

    @cached_property
    def _pos(self):
        if self.position_interp == "cubic" and len(self.t) >= 4:
            return CubicSpline(self.t, self.position_m, axis=0, bc_type="not-a-knot", extrapolate=False)
        return interp1d(self.t, self.position_m, axis=0, bounds_error=False, fill_value=np.nan)

    @cached_property
    def _rot(self):
        if self.attitude_interp == "spline" and len(self.t) >= 3:
            return RotationSpline(self.t, self.rotation)
        return Slerp(self.t, self.rotation)

    def inside(self, t) -> np.ndarray:
        t = np.asarray(t, float)
        return (t >= self.t[0]) & (t <= self.t[-1])

    def position_at(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = np.full((len(t), 3), np.nan)
        m = self.inside(t)
        if m.any():
            out[m] = self._pos(t[m])
        return out

    def rotation_at(self, t) -> Rotation:
        """R_mrf_bench at t (identity outside the span: check `inside`)."""
        t = np.atleast_1d(np.asarray(t, float))
        return self._rot(np.clip(t, self.t[0], self.t[-1]))

    def pose_at(self, t) -> Pose:
        return Pose(self.rotation_at(t), self.position_at(t))

    def velocity_at(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        if isinstance(self._pos, CubicSpline):
            out = np.full((len(t), 3), np.nan)
            m = self.inside(t)
            out[m] = self._pos(t[m], 1)
            return out
        return np.gradient(self.position_at(t), t, axis=0)

    def sensor(self, T_bench_sensor: Pose, t) -> Pose:
        """T_mrf_sensor(t) = T_mrf_bench(t) o T_bench_sensor."""
        return self.pose_at(t) @ T_bench_sensor

    def table(self) -> dict[str, np.ndarray]:
        q = self.rotation.as_quat()
        v = self.velocity_at(self.t)
        return {"t_s": self.t, "x_m": self.position_m[:, 0], "y_m": self.position_m[:, 1],
                "z_m": self.position_m[:, 2], "qx": q[:, 0], "qy": q[:, 1], "qz": q[:, 2], "qw": q[:, 3],
                "vx_m_s": v[:, 0], "vy_m_s": v[:, 1], "vz_m_s": v[:, 2]}


def place_samples(t: np.ndarray, points_sensor_m: np.ndarray, trajectory: EstimatedTrajectory,
                  T_bench_sensor: Pose, chunk: int = 500_000) -> np.ndarray:
    """(N, 3) sensor-frame samples at times t -> (N, 3) MRF points (vectorised, in chunks); NaN for
    samples outside the trajectory's time span."""
    t = np.asarray(t, float)
    P = np.asarray(points_sensor_m, float)
    out = np.full_like(P, np.nan)
    in_bench = T_bench_sensor.apply(P)
    for i in range(0, len(t), chunk):
        sl = slice(i, i + chunk)
        pose = trajectory.pose_at(t[sl])
        out[sl] = pose.rotation.apply(in_bench[sl]) + pose.translation_m
    out[~trajectory.inside(t)] = np.nan
    return out
