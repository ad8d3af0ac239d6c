"""One LIDAR run: the scene model's LIDAR views -> scan over the sled's exact motion -> files.

The runner (campaign.runner) holds the run's scene model, exact trajectory and bench alignment and
hands them in; nothing here rebuilds the target or the trajectory. The LIDAR pose is
`sled.alignment.sensor_pose(traj, exact_alignment, "lidar", t)` per pulse.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from hdtsim.core.rundir import RunDir
from hdtsim.core.scene_model import SceneModel
from hdtsim.lidarsim.cast import SceneGeometry
from hdtsim.lidarsim.config import LidarConfig
from hdtsim.lidarsim.pattern import frame_period_s, pulse_schedule
from hdtsim.lidarsim.scan import LidarRecord, PoseFn, scans_of_target, simulate_scan


@dataclass(frozen=True, eq=False)
class LidarRun:
    record: LidarRecord
    geometry: SceneGeometry
    trajectory: Any
    alignment: Any
    pose_fn: PoseFn
    window_s: tuple[float, float]
    scans_of_target: int
    target_returns_by_frame: dict[int, int]
    seconds: dict[str, float]


_GEOMETRY_CACHE: dict[tuple, SceneGeometry] = {}
_GEOMETRY_CACHE_SIZE = 2


def scene_geometry(model: SceneModel, hemisphere_mode: str = "analytic") -> SceneGeometry:
    """The LIDAR's views of the scene model: the Mitsuba scene and its float64 refinement tables.
    Cached in the process by the target build's key (a model without one: by identity), so the
    cases of a campaign that share a target build the Mitsuba scene once per worker (a scene is
    read-only to the LIDAR)."""
    from hdtsim.render.scene import build_scene

    key = (model.key or id(model), hemisphere_mode)
    hit = _GEOMETRY_CACHE.get(key)
    if hit is not None and (model.key or hit.bundle.model is model):
        return hit
    geom = SceneGeometry.build(build_scene(model, hemisphere_mode=hemisphere_mode))
    while len(_GEOMETRY_CACHE) >= _GEOMETRY_CACHE_SIZE:
        _GEOMETRY_CACHE.pop(next(iter(_GEOMETRY_CACHE)))
    _GEOMETRY_CACHE[key] = geom
    return geom


def lidar_pose_fn(traj, alignment) -> PoseFn:
    """t -> the LIDAR pose in the MRF, = sled.alignment.sensor_pose(traj, alignment, "lidar", t)
    (R_mrf_l = R_mrf_bench R_bench_l, t_mrf_l = t_mrf_bench + R_mrf_bench t_bench_l), composed with
    quaternion and matrix arithmetic instead of scipy Rotation products (same values to ~1e-16)."""
    from scipy.spatial.transform import Rotation

    from hdtsim.core.frames import Pose

    T = alignment.get("lidar")
    qs = np.asarray(T.rotation.as_quat(), float).reshape(4)
    ts = np.asarray(T.translation_m, float).reshape(3)

    def fn(t):
        t = np.atleast_1d(np.asarray(t, float))
        Rb = traj.rotation(t)
        q = np.atleast_2d(Rb.as_quat())  # scalar last
        x1, y1, z1, w1 = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        x2, y2, z2, w2 = qs
        qq = np.column_stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                              w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                              w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
                              w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2])
        Mb = np.atleast_3d(Rb.as_matrix()).reshape(-1, 3, 3)
        return Pose(Rotation.from_quat(qq), traj.position_m(t) + Mb @ ts)

    spline = getattr(traj, "_rot", None)
    interp = getattr(spline, "interpolator", None)
    if interp is not None and getattr(spline, "times", None) is not None and np.shape(interp.c)[0] == 4:
        from hdtsim.lidarsim._pose import spline_pose

        knots = np.ascontiguousarray(spline.times, dtype=float)
        coeff = np.ascontiguousarray(interp.c, dtype=float)  # (4, knots - 1, 3), highest power first
        qk = np.ascontiguousarray(spline.rotations.as_quat(), dtype=float)

        def arrays(t):
            """(R_mrf_l (P, 3, 3), t_mrf_l (P, 3), quaternion (P, 4)): fn(t) evaluated per pulse by one
            compiled pass over the rotation spline (the same arithmetic, ~1e-16)."""
            t = np.atleast_1d(np.asarray(t, float))
            pos = np.ascontiguousarray(traj.position_m(t), dtype=float)  # checks the time range
            tc = np.clip(t, traj.t_start_s, traj.t_end_s)
            idx = np.clip(np.searchsorted(knots, tc, side="right") - 1, 0, len(knots) - 2)
            return spline_pose(tc, idx, knots, coeff, qk, pos, qs, ts)

        fn.arrays = arrays
    return fn


def scan_window(cfg: LidarConfig, traj) -> tuple[float, float]:
    ev = getattr(traj, "events", {}) or {}
    t0 = cfg.scan.start_s if cfg.scan.start_s is not None else ev.get("window_start", traj.t_start_s)
    t1 = cfg.scan.stop_s if cfg.scan.stop_s is not None else ev.get("window_end", traj.t_end_s)
    return float(max(t0, traj.t_start_s)), float(min(t1, traj.t_end_s))


class _TargetCounter:
    """What the manifest needs of the tables, kept while they stream by (simulate_scan's sink): the
    frames scanned and the returns from the target (any part but the ground) per frame."""

    def __init__(self, part_kind: dict[int, str], forward=None):
        self.part_kind, self.forward = part_kind, forward
        self.frames: set[int] = set()
        self.per_frame: dict[int, int] = {}
        self._kinds = np.zeros(0, dtype=object)

    def __call__(self, returns, truth, returns_truth, parts_truth) -> None:
        self.frames.update(np.unique(truth["frame"]).tolist())
        pid = returns_truth["part_id"]
        if len(pid):
            top = int(pid.max(initial=0)) + 1
            if top > len(self._kinds):
                self._kinds = np.array([self.part_kind.get(p, "none") for p in range(top)], dtype=object)
            on = (pid > 0) & (self._kinds[pid] != "ground")
            for f, n in zip(*np.unique(returns["frame"][on], return_counts=True)):
                self.per_frame[int(f)] = self.per_frame.get(int(f), 0) + int(n)
        if self.forward is not None:
            self.forward(returns, truth, returns_truth, parts_truth)

    def scans(self, min_returns: int) -> int:
        return sum(1 for n in self.per_frame.values() if n >= min_returns)


class FileRecord(LidarRecord):
    """A LidarRecord whose tables were streamed to a run directory: each table is read back from its
    file on first use (scan.LidarRecord's fields, same values)."""

    def __init__(self, run: RunDir, layout, stats: dict):
        self._run, self._cache = run, {}
        self.layout, self.stats = layout, stats

    def _table(self, name: str) -> dict[str, np.ndarray]:
        if name not in self._cache:
            from hdtsim.core.schemas import read_table
            from hdtsim.lidarsim.io import _table_files

            rel, schema = _table_files()[name]
            self._cache[name] = read_table(self._run.root / rel, schema)
        return self._cache[name]

    returns = property(lambda self: self._table("returns"))
    truth = property(lambda self: self._table("truth"))
    returns_truth = property(lambda self: self._table("returns_truth"))
    parts_truth = property(lambda self: self._table("parts_truth"))


def simulate_lidar(cfg: LidarConfig, geometry: SceneGeometry, traj, alignment, seed: int,
                   sink=None, ticks: Callable[[int, int], None] | None = None, waveform_sink=None) -> LidarRun:
    """The scan of the sled's window. Without `sink` the record holds the tables; with one, each
    batch's tables go to it as the scan runs (scan.simulate_scan) and the record's tables are empty
    (scans_of_target is counted on the way)."""
    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    w0, w1 = scan_window(cfg, traj)
    pulses = pulse_schedule(cfg.scan, w0, w1)  # each batch's pulses built when it is cast
    pose_fn = lidar_pose_fn(traj, alignment)
    counter = _TargetCounter(geometry.bundle.part_kind, sink)
    rec = simulate_scan(cfg, geometry, pulses, pose_fn, seed, sink=counter if sink is not None else None, ticks=ticks,
                        waveform_sink=waveform_sink)
    secs["scan"] = time.perf_counter() - t0
    if sink is None:
        n, per_frame = scans_of_target(rec, geometry.bundle.part_kind, cfg.target_min_returns)
        rec.stats["n_frames"] = int(len(np.unique(rec.truth["frame"]))) if rec.truth else 0
    else:
        n, per_frame = counter.scans(cfg.target_min_returns), dict(sorted(counter.per_frame.items()))
        rec.stats["n_frames"] = len(counter.frames)
    return LidarRun(rec, geometry, traj, alignment, pose_fn, (w0, w1), n, per_frame, secs)


def scan_into_run(cfg: LidarConfig, run: RunDir, model: SceneModel, traj, alignment,
                  seed: int, ticks: Callable[[int, int], None] | None = None) -> tuple[LidarRun, dict[str, Any]]:
    """Scan the scene model from the sled's exact trajectory and bench alignment (what the runner
    holds for the run), writing the tables while the scan runs (lidarsim.io.LidarTableWriter: one
    Parquet row group per io.ROW_GROUP_ROWS rows, memory bounded by the batch); returns the run
    (its record reads the tables back from the files on use) and the manifest's `lidar` entry. The
    caller writes the manifest last."""
    from hdtsim.lidarsim.io import LidarTableWriter

    secs: dict[str, float] = {}
    t0 = time.perf_counter()
    geometry = scene_geometry(model, cfg.hemisphere_mode)
    secs["scene"] = time.perf_counter() - t0
    writer = LidarTableWriter(run, metadata={"lidar_frame": "L: boresight +z, +y up, +x left", "seed": str(seed)},
                              waveforms=cfg if cfg.write_waveforms else None)
    try:
        lr = simulate_lidar(cfg, geometry, traj, alignment, seed, sink=writer, ticks=ticks,
                            waveform_sink=writer.waveforms if cfg.write_waveforms else None)
        secs.update(lr.seconds)
        t0 = time.perf_counter()
        files = writer.close()
    except BaseException as exc:
        writer.abort(exc)
        raise
    secs["write"] = time.perf_counter() - t0  # the last row groups and footers (the rest while scanning)
    st = lr.record.stats
    lr = LidarRun(FileRecord(run, lr.record.layout, st), lr.geometry, lr.trajectory, lr.alignment, lr.pose_fn,
                  lr.window_s, lr.scans_of_target, lr.target_returns_by_frame, lr.seconds)
    info = {
        "scans_of_target": lr.scans_of_target,
        "frames": st["n_frames"],
        "frame_period_s": frame_period_s(cfg.scan),
        "window_s": list(lr.window_s),
        "pulses": st["n_pulses"], "returns": st["n_returns"], "subrays": st["n_subrays"],
        "subrays_per_pulse": st["n_subrays_per_pulse"],
        "target_returns_by_frame": lr.target_returns_by_frame,
        "hemisphere_mode": cfg.hemisphere_mode,
        "beam_truncated_energy_fraction": 1.0 - lr.record.layout.enclosed_fraction,
        "files": files, "target_key": model.key,
        "timings_s": {k: round(v, 4) for k, v in {**secs, **{k: v for k, v in st.items() if k.endswith("_s")}}.items()},
    }
    return lr, info
