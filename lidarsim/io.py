"""File I/O of the LIDAR: the run directory's tables and LAS 1.4 export (laspy)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from hdtsim.core.frames import Pose
from hdtsim.core.lidar_schema import (LIDAR_FILE, LIDAR_PARTS_TRUTH_FILE, LIDAR_RETURNS_TRUTH_FILE, LIDAR_SCHEMA,
                               LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA, LIDAR_PARTS_TRUTH_SCHEMA,
                               LIDAR_RETURNS_TRUTH_SCHEMA)
from hdtsim.core.rundir import RunDir, atomic_path
from hdtsim.core.schemas import read_table, write_table


def _empty(schema) -> dict[str, np.ndarray]:
    return {c.name: np.zeros(0, dtype=c.dtype if c.dtype != "str" else object) for c in schema.columns}


def write_lidar_record(run: RunDir, rec, metadata: dict[str, str] | None = None) -> list[str]:
    """sensors/lidar.parquet and truth/lidar_{truth,returns_truth,truth_parts}.parquet."""
    run.create()
    out = []
    for rel, schema, data in ((LIDAR_FILE, LIDAR_SCHEMA, rec.returns), (LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA, rec.truth),
                              (LIDAR_RETURNS_TRUTH_FILE, LIDAR_RETURNS_TRUTH_SCHEMA, rec.returns_truth),
                              (LIDAR_PARTS_TRUTH_FILE, LIDAR_PARTS_TRUTH_SCHEMA, rec.parts_truth)):
        write_table(run.root / rel, schema, data or _empty(schema), extra_metadata=metadata)
        out.append(rel)
    return out


def read_lidar(run_or_path) -> dict[str, np.ndarray]:
    p = Path(run_or_path)
    if p.is_dir():
        p = p / LIDAR_FILE
    return read_table(p, LIDAR_SCHEMA)


PoseFn = Callable[[np.ndarray], Pose]


def write_las(path: Path | str, returns: dict[str, np.ndarray], *, frame: int | None = None,
              pose_fn: PoseFn | None = None, scale_m: float = 0.001) -> Path:
    """LAS 1.4, point format 6, of one frame (or the whole record). Coordinates are the recorded
    points in the LIDAR frame, or, given `pose_fn(t) -> Pose R_mrf_lidar / t_mrf_lidar` (for example
    a trajectory: `lambda t: sled.alignment.sensor_pose(traj, alignment, "lidar", t)`), motion-
    corrected into the MRF pulse by pulse. gps_time = t (test time), intensity = received peak power
    scaled to 16 bits (1 DN = 1 nW, saturating), point_source_id = frame, scan_angle = azimuth."""
    import laspy

    m = np.ones(len(returns["t"]), bool) if frame is None else returns["frame"] == frame
    p = np.column_stack([returns["x_l_m"][m], returns["y_l_m"][m], returns["z_l_m"][m]])
    t = returns["t"][m]
    if pose_fn is not None and len(t):
        pose = pose_fn(t)
        p = pose.rotation.apply(p) + pose.translation_m
    hdr = laspy.LasHeader(point_format=6, version="1.4")
    hdr.scales = np.array([scale_m] * 3)
    hdr.offsets = np.floor(p.min(axis=0)) if len(p) else np.zeros(3)
    las = laspy.LasData(hdr)
    las.x, las.y, las.z = p[:, 0], p[:, 1], p[:, 2]
    las.gps_time = t
    las.intensity = np.clip(np.round(returns["intensity"][m] * 1e9), 0, 65535).astype(np.uint16)
    las.return_number = np.clip(returns["return_number"][m], 1, 15).astype(np.uint8)
    las.number_of_returns = np.clip(returns["number_of_returns"][m], 1, 15).astype(np.uint8)
    las.point_source_id = (returns["frame"][m] % 65536).astype(np.uint16)
    las.scan_angle = np.clip(np.round(np.rad2deg(returns["az_enc_rad"][m]) / 0.006), -30000, 30000).astype(np.int16)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        las.write(f)
    return Path(path)
