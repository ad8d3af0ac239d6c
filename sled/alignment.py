"""The optical-bench alignment: the pose of every sensor in the bench frame B.

T_bench_s = (R_bench_s, t_bench_s) maps a point from sensor frame s into the bench frame. Frames:
  B        +z forward along the track, +y up, +x = y x z (left)
  lidar    boresight +z, +y up, +x left (R_bench_lidar = R_y(yaw) R_x(-pitch) R_z(roll))
  digicam  OpenCV: x right, y down, z forward (R_bench_cam = R_y(yaw) R_x(-pitch) R_z(roll) diag(-1,-1,1))
  imu      the LN-200 case axes (default aligned with B)
  retro    the retro-reflector's apex (a point: its orientation is the bench's)
  qflexN   single-axis accelerometers: +z is the sensitive axis
`exact_alignment` is what the simulator uses; `measured_alignment` is what the total-station survey
(positions) and the multiple-theodolite system (orientations) report, with their errors.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from hdtsim.core.frames import Pose
from hdtsim.sled.rotations import compose

CAMERA_FLIP = Rotation.from_matrix(np.diag([-1.0, -1.0, 1.0]))
FIXED_SENSORS = ("lidar", "digicam", "imu", "retro")


def mount_rotation(yaw_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> Rotation:
    """R_y(yaw) R_x(-pitch) R_z(roll): yaw about +y (up), pitch positive nose-up, roll about +z."""
    return (Rotation.from_rotvec([0.0, np.radians(yaw_deg), 0.0])
            * Rotation.from_rotvec([-np.radians(pitch_deg), 0.0, 0.0])
            * Rotation.from_rotvec([0.0, 0.0, np.radians(roll_deg)]))


def axis_frame(axis) -> Rotation:
    """A rotation whose +z column is the unit `axis` (x, y completed deterministically)."""
    z = np.asarray(axis, float)
    z = z / np.linalg.norm(z)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Rotation.from_matrix(np.column_stack([x, y, z]))


@dataclass(frozen=True, eq=False)
class BenchAlignment:
    T_bench_lidar: Pose
    T_bench_digicam: Pose
    T_bench_imu: Pose
    T_bench_retro: Pose
    accel_ids: tuple[str, ...]
    T_bench_accel: tuple[Pose, ...]

    def names(self) -> tuple[str, ...]:
        return FIXED_SENSORS + self.accel_ids

    def get(self, name: str) -> Pose:
        """T_bench_<name>; name is lidar, digicam, imu, retro, an accelerometer id, or bench."""
        if name == "bench":
            return Pose.identity()
        if name in FIXED_SENSORS:
            return getattr(self, f"T_bench_{name}")
        if name in self.accel_ids:
            return self.T_bench_accel[self.accel_ids.index(name)]
        raise KeyError(f"no sensor {name!r} on the bench (have {', '.join(self.names())})")

    def as_dict(self) -> dict[str, Pose]:
        return {n: self.get(n) for n in self.names()}

    @staticmethod
    def from_dict(poses: Mapping[str, Pose]) -> "BenchAlignment":
        missing = [n for n in FIXED_SENSORS if n not in poses]
        if missing:
            raise ValueError(f"alignment lacks sensors {missing}")
        ids = tuple(n for n in poses if n not in FIXED_SENSORS and n != "bench")
        return BenchAlignment(poses["lidar"], poses["digicam"], poses["imu"], poses["retro"],
                              ids, tuple(poses[n] for n in ids))

    def accel_axes_bench(self) -> np.ndarray:
        """(6, 3): the sensitive axis of every accelerometer in the bench frame."""
        return np.array([p.rotation.apply([0.0, 0.0, 1.0]) for p in self.T_bench_accel]).reshape(-1, 3)


def exact_alignment(cfg) -> BenchAlignment:
    """The true mounts from `sled.bench` (cfg: SledConfig or BenchConfig)."""
    bench = getattr(cfg, "bench", cfg)

    def mount(m) -> Pose:
        return Pose(mount_rotation(m.yaw_deg, m.pitch_deg, m.roll_deg), np.asarray(m.position_m, float))

    lidar = mount(bench.lidar)
    cam = mount(bench.digicam)
    cam = Pose(cam.rotation * CAMERA_FLIP, cam.translation_m)
    return BenchAlignment(
        T_bench_lidar=lidar, T_bench_digicam=cam, T_bench_imu=mount(bench.imu),
        T_bench_retro=Pose(Rotation.identity(), np.asarray(bench.retro_position_m, float)),
        accel_ids=tuple(a.id for a in bench.accelerometers),
        T_bench_accel=tuple(Pose(axis_frame(a.axis), np.asarray(a.position_m, float)) for a in bench.accelerometers),
    )


def measured_alignment(exact: BenchAlignment, cfg, rng: np.random.Generator) -> BenchAlignment:
    """The surveyed alignment: every position off by N(0, position_sigma) per axis, every orientation
    by a small rotation N(0, orientation_sigma) per axis (applied in the sensor frame); the
    retro-reflector is a surveyed point (position only). cfg: SledConfig or AlignmentErrorConfig;
    rng: the "sled.alignment" stream. Draw order: lidar, digicam, imu, retro, accelerometers."""
    err = getattr(cfg, "alignment_errors", cfg)
    sp = err.position_sigma_mm * 1e-3
    sr = err.orientation_sigma_mrad * 1e-3

    def perturb(p: Pose) -> Pose:
        dr = rng.normal(0.0, 1.0, 3) * sr
        dt = rng.normal(0.0, 1.0, 3) * sp
        return Pose(p.rotation * Rotation.from_rotvec(dr), np.asarray(p.translation_m, float) + dt)

    lidar = perturb(exact.T_bench_lidar)
    cam = perturb(exact.T_bench_digicam)
    imu = perturb(exact.T_bench_imu)
    retro = Pose(exact.T_bench_retro.rotation,
                 exact.T_bench_retro.translation_m + rng.normal(0.0, 1.0, 3) * err.retro_position_sigma_mm * 1e-3)
    accels = tuple(perturb(p) for p in exact.T_bench_accel)
    return BenchAlignment(lidar, cam, imu, retro, exact.accel_ids, accels)


def sensor_pose(traj, alignment: BenchAlignment, name: str, t) -> Pose:
    """The pose of sensor `name` in the MRF at times t: R_mrf_s = R_mrf_bench R_bench_s,
    t_mrf_s = t_mrf_bench + R_mrf_bench t_bench_s (a stack of N)."""
    T_bench_s = alignment.get(name)
    return traj.pose(t) @ T_bench_s


def bench_kinematics(traj, t) -> dict[str, np.ndarray | Rotation]:
    """The bench's own kinematics at times t, what `sensor_kinematics` needs of the trajectory:
    R_mrf_bench ("rotation"), w and dw/dt in B, position, velocity, acceleration (MRF) of its origin.
    Evaluated once for the sensors sampled at the same times (the six accelerometers)."""
    t = np.atleast_1d(np.asarray(t, float))
    return {"t": t, "rotation": traj.rotation(t), "angular_velocity_rad_s": traj.angular_velocity_rad_s(t),
            "angular_acceleration_rad_s2": traj.angular_acceleration_rad_s2(t), "position_m": traj.position_m(t),
            "velocity_m_s": traj.velocity_m_s(t), "acceleration_m_s2": traj.acceleration_m_s2(t)}


def sensor_kinematics(traj, T_bench_s: Pose, t, bench: dict | None = None) -> dict[str, np.ndarray | Rotation]:
    """Position, velocity, acceleration (MRF) of a sensor's origin, its attitude R_mrf_s, and its
    angular velocity and acceleration relative to the MRF in the sensor frame, at times t.
    `bench`: bench_kinematics(traj, t) when already evaluated at these times (the same values).

    With r = t_bench_s, w and a = dw/dt in B:  v_s = v + R (w x r),
    a_s = a + R (a x r + w x (w x r))."""
    b = bench_kinematics(traj, t) if bench is None else bench
    R = b["rotation"]
    w = b["angular_velocity_rad_s"]
    al = b["angular_acceleration_rad_s2"]
    r = np.tile(np.asarray(T_bench_s.translation_m, float), (len(w), 1))
    wxr = np.cross(w, r)
    pos = b["position_m"] + R.apply(r)
    vel = b["velocity_m_s"] + R.apply(wxr)
    acc = b["acceleration_m_s2"] + R.apply(np.cross(al, r) + np.cross(w, wxr))
    Rs_inv = T_bench_s.rotation.inv()
    return {
        "position_m": pos, "velocity_m_s": vel, "acceleration_m_s2": acc,
        "rotation": compose(R, T_bench_s.rotation),
        "angular_velocity_rad_s": Rs_inv.apply(w),
        "angular_acceleration_rad_s2": Rs_inv.apply(al),
    }
