"""Schemas of the pipeline's products (RUN/products/) and their readers: the contract between the
pipeline, which writes them (pipeline/io.py), and validation, which grades them, so neither
imports the other.

products/traj_<name>.parquet   PRODUCT_TRAJECTORY: t_s, x/y/z_m (t_mrf_bench), qx..qw (R_mrf_bench), v
products/points_<name>.parquet PRODUCT_POINTS: pulse, t_s, frame, x/y/z_mrf_m
products/attitude_frames.parquet  PRODUCT_ATTITUDE_FRAMES: per digicam frame, time, solution, diagnostics
products/registration_<name>.parquet  PRODUCT_REGISTRATION: per LIDAR frame of a LIDAR-aided trajectory
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.schemas import Column, TableSchema, read_table
from hdtsim.core.trajectory import EstimatedTrajectory

PRODUCT_TRAJECTORY = TableSchema(
    "product_trajectory",
    (Column("t_s", "float64", "s", "test time"),
     Column("x_m", "float64", "m", "t_mrf_bench x"), Column("y_m", "float64", "m", "t_mrf_bench y"),
     Column("z_m", "float64", "m", "t_mrf_bench z"),
     Column("qx", "float64", "1", "R_mrf_bench quaternion (scalar last)"),
     Column("qy", "float64", "1", "R_mrf_bench quaternion y"),
     Column("qz", "float64", "1", "R_mrf_bench quaternion z"), Column("qw", "float64", "1", "R_mrf_bench quaternion w (scalar)"),
     Column("vx_m_s", "float64", "m/s", "bench velocity in the MRF (spline derivative)"),
     Column("vy_m_s", "float64", "m/s", "bench velocity y (MRF)"), Column("vz_m_s", "float64", "m/s", "bench velocity z (MRF)")),
    "An estimated bench trajectory (pipeline product)")

PRODUCT_POINTS = TableSchema(
    "product_points",
    (Column("pulse", "int64", "1", "pulse of the sample (sensors/lidar.parquet)"),
     Column("t_s", "float64", "s", "fire time (test time)"), Column("frame", "int32", "1", "LIDAR frame number"),
     Column("x_mrf_m", "float64", "m", "motion-corrected sample x"), Column("y_mrf_m", "float64", "m", "motion-corrected sample y"),
     Column("z_mrf_m", "float64", "m", "motion-corrected sample z")),
    "Motion-corrected LIDAR samples in the MRF (pipeline product)")


PRODUCT_ATTITUDE_FRAMES = TableSchema(
    "product_attitude_frames",
    (Column("frame_index", "int64", "1", "digicam frame number (frames.parquet)"),
     Column("t_s", "float64", "s", "frame time: t_LED + dt + (k - k_LED) / fps, dt the estimated sub-frame "
            "offset (metadata frame_time_offset_s; 0 under the paper's rule; NaN before the LED frame)"),
     Column("solved", "bool", "", "attitude solved (else NaN quaternion; see reason)"),
     Column("qx", "float64", "1", "R_mrf_bench quaternion (scalar last) from this frame"),
     Column("qy", "float64", "1", "R_mrf_bench quaternion y"), Column("qz", "float64", "1", "R_mrf_bench quaternion z"),
     Column("qw", "float64", "1", "R_mrf_bench quaternion w (scalar)"),
     Column("cam_x_m", "float64", "m", "camera position t_mrf_cam used (from the LDM)"),
     Column("cam_y_m", "float64", "m", "camera position y"), Column("cam_z_m", "float64", "m", "camera position z"),
     Column("rms_px", "float64", "px", "residual RMS of the final fit"),
     Column("n_centroids", "int32", "1", "light centroids extracted"),
     Column("n_lights", "int32", "1", "centroids matched to surveyed lights and used"),
     Column("loops", "int32", "1", "correspondence / LM loops"),
     Column("nfev", "int32", "1", "least-squares function evaluations"),
     Column("led", "bool", "", "the LED is recorded in this frame"),
     Column("reason", "str", "", "why a frame is unsolved (empty when solved)")),
    "Truth attitude per digicam frame (pipeline product)")


_DIRS = ("tx", "ty", "tz", "rx", "ry", "rz")
PRODUCT_REGISTRATION = TableSchema(
    "product_registration",
    (Column("frame", "int32", "1", "LIDAR frame number"),
     Column("t_s", "float64", "s", "the frame's last fire time (the update follows at the next filter epoch)"),
     Column("n_returns", "int64", "1", "returns of the frame"),
     Column("n_pairs", "int64", "1", "point-to-plane pairs of the last ICP iteration"),
     Column("rms_m", "float64", "m", "RMS point-to-plane residual of the pairs"),
     Column("sigma_m", "float64", "m", "residual sigma used for the information matrix"),
     Column("iterations", "int32", "1", "ICP iterations"),
     Column("converged", "bool", "", "the ICP converged"),
     Column("n_observed", "int32", "1", "eigen-directions of the information matrix fed (of 6)"),
     Column("fed", "bool", "", "the frame updated the filter"),
     Column("chi2_per_dof", "float64", "1", "normalised innovation squared per fed direction"),
     *(Column(f"eig{i + 1}_per_m2", "float64", "1/m^2",
              "information eigenvalue, ascending (x = [dt, L dtheta], L the cloud's RMS radius)") for i in range(6)),
     *(Column(f"weak_{d}", "float64", "1", "weakest eigen-direction (unit, scaled parameters)") for d in _DIRS),
     *(Column(f"obs_{d}", "float64", "1", "norm of the axis' projection on the observed subspace (1: observed)")
       for d in _DIRS),
     *(Column(f"d{a}_m", "float64", "m", f"registration correction, translation {a} (MRF)") for a in "xyz"),
     *(Column(f"dr{a}_mrad", "float64", "mrad", f"registration correction, rotation vector {a} (MRF, about the "
              "centroid)") for a in "xyz"),
     Column("reason", "str", "", "why a frame did not update the filter (empty when it did)")),
    "Per LIDAR frame: the registration of a LIDAR-aided trajectory and its observability (pipeline product)")


def read_trajectory(path: Path | str) -> EstimatedTrajectory:
    d = read_table(path, PRODUCT_TRAJECTORY)
    return EstimatedTrajectory(d["t_s"], np.column_stack([d["x_m"], d["y_m"], d["z_m"]]),
                               Rotation.from_quat(np.column_stack([d["qx"], d["qy"], d["qz"], d["qw"]])),
                               name=Path(path).stem.removeprefix("traj_"))
