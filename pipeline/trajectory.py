"""Estimated trajectories of the optical bench in the MRF and their combination (paper: "the 6 DOF
truth trajectory ... is the combination of the 100 Hz position estimates from the LDM and the 30 Hz
attitude estimates from the digicam").

The interpolator `EstimatedTrajectory` (samples of T_mrf_bench; cubic/linear position, slerp/spline
attitude, NaN outside its span) is a shared type: it lives in core/trajectory.py (validation reads
the products with it too) and is re-exported here.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.trajectory import EstimatedTrajectory  # noqa: F401  (re-exported)


def combine(position_t: np.ndarray, position_m: np.ndarray, attitude_t: np.ndarray, attitude: Rotation,
            name: str = "", position_interp: str = "cubic", attitude_interp: str = "slerp") -> EstimatedTrajectory:
    """One continuous trajectory from position samples (e.g. 100 Hz LDM) and attitude samples
    (e.g. 30 Hz digicam, or the IMU's): the output is sampled at the position times that lie inside
    the attitude samples' span, with the attitude interpolated there. NaN samples are dropped."""
    pt = np.asarray(position_t, float)
    pp = np.asarray(position_m, float)
    okp = np.all(np.isfinite(pp), axis=1) & np.isfinite(pt)
    at = np.asarray(attitude_t, float)
    q = attitude.as_quat()
    oka = np.all(np.isfinite(q), axis=1) & np.isfinite(at)
    if oka.sum() < 2 or okp.sum() < 2:
        raise ValueError(f"cannot combine: {int(okp.sum())} valid positions, {int(oka.sum())} valid attitudes")
    at, R = at[oka], Rotation.from_quat(q[oka])
    order = np.argsort(at)
    at, R = at[order], R[order]
    keep = np.concatenate([[True], np.diff(at) > 0])
    att = EstimatedTrajectory(at[keep], np.zeros((keep.sum(), 3)), R[keep], attitude_interp=attitude_interp)
    pt, pp = pt[okp], pp[okp]
    inside = att.inside(pt)
    if inside.sum() < 2:
        raise ValueError("the position and attitude samples do not overlap in time")
    return EstimatedTrajectory(pt[inside], pp[inside], att.rotation_at(pt[inside]), name=name,
                               position_interp=position_interp, attitude_interp=attitude_interp)
